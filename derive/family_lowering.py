"""Lowering of a family member's expressions (in the atoms of :func:`derive.family.to_moments`)
to CasADi SX by Gauss-Legendre quadrature.

The moments ``C_j, S_j`` are a dot product of the member's rule with ``s^j cos/sin(phi(s))``,
as in :class:`derive.lowering.Lowering` (whose rounding of the rule this reuses). A double
moment ``W = int_0^1 s^e X_i(s) Y_j(s) ds`` (the uniform mass's ``int J(s)^T J(s) ds``) is a
nested rule: ``outer_nodes`` nodes ``sigma_k`` in ``s`` for the mass distribution, and at each
the inner rule on ``[0, sigma_k]`` for ``X_i(sigma_k) = int_0^sigma_k r^i trig(phi(r)) dr``.
The inner integrals at every outer node are computed once and shared by all double moments.
The rules' errors over each member's box are measured in derive/family_quadrature.py.
"""

from __future__ import annotations

from collections.abc import Mapping

import casadi as ca
import numpy as np
import sympy as sp

from derive import family
from derive.lowering import Lowering, gauss_legendre


def _phase(q: list, at: np.ndarray) -> ca.SX:
    """``phi`` at the numeric points ``at``: ``sum_i theta_i at^(i+1)/(i+1)``."""
    out = q[0] * ca.DM(at)
    for i in range(1, len(q)):
        out = out + q[i] * ca.DM(at ** (i + 1) / (i + 1))
    return out


class FamilyLowering(Lowering):
    """Translate a member's reduced SymPy expressions to SX over a fixed environment."""

    def __init__(self, env: Mapping[sp.Symbol, ca.SX], mb: family.Member):
        self.env = dict(env)
        self.member = mb
        self.nodes = mb.nodes
        self._memo: dict[sp.Basic, ca.SX] = {}
        self._q = [self.env[t] for t in family.configuration(mb.order)]
        s_i, w_i = gauss_legendre(mb.nodes)
        phi = _phase(self._q, s_i)
        self._trig = {"cos": ca.cos(phi), "sin": ca.sin(phi)}
        self._s, self._w = s_i, w_i
        self._inner: dict[tuple[str, int], ca.SX] = {}

    def __call__(self, expr):
        if isinstance(expr, sp.MatrixBase):
            out = ca.SX(*expr.shape)
            for i in range(expr.rows):
                for j in range(expr.cols):
                    out[i, j] = self(expr[i, j])
            return out
        return self._lower(family.to_moments(sp.sympify(expr), self.member.order))

    def _lower_uncached(self, e: sp.Basic) -> ca.SX:
        if e.is_Symbol and e.name.startswith("W_"):
            _, power, x, y = family.moment_index(e)
            return self.double_moment(power, x, y)
        return super()._lower_uncached(e)

    # --- the nested rule of the uniform mass ---

    def _outer_rule(self) -> tuple[np.ndarray, np.ndarray]:
        if not self.member.outer_nodes:
            raise ValueError(f"{self.member.name} has no nested rule (its mass is at the tip)")
        return gauss_legendre(self.member.outer_nodes)

    def inner_integrals(self, trig: str, i: int) -> ca.SX:
        """``X_i(sigma_k) = int_0^sigma_k r^i trig(phi(r)) dr`` at every outer node (a column)."""
        if (trig, i) not in self._inner:
            if not self._inner:  # the trigonometric values at the nodes sigma_k x_m, once
                sigma, _ = self._outer_rule()
                x, w = gauss_legendre(self.nodes)
                self._grid = [(sk * x, sk * w) for sk in sigma]
                phases = [_phase(self._q, at) for at, _ in self._grid]
                self._grid_trig = {"cos": [ca.cos(ph) for ph in phases], "sin": [ca.sin(ph) for ph in phases]}
            col = [ca.dot(ca.DM(wk * at**i), self._grid_trig[trig][kk])
                   for kk, (at, wk) in enumerate(self._grid)]
            self._inner[(trig, i)] = ca.vertcat(*col)
        return self._inner[(trig, i)]

    def double_moment(self, power: int, x: tuple[str, int], y: tuple[str, int]) -> ca.SX:
        """``int_0^1 s^e X_i(s) Y_j(s) ds`` by the nested rule."""
        sigma, omega = self._outer_rule()
        return ca.dot(ca.DM(omega * sigma**power), self.inner_integrals(*x) * self.inner_integrals(*y))

    def backbone_point(self, at: float) -> ca.SX:
        """``(x(at), y(at)) / l``: the member's rule on ``[0, at]``."""
        nodes, weights = gauss_legendre(self.nodes, 0.0, at)
        phi = _phase(self._q, nodes)
        return ca.vertcat(ca.dot(ca.DM(weights), ca.sin(phi)), ca.dot(ca.DM(weights), ca.cos(phi)))
