"""Lowering of derived SymPy expressions to CasADi SX.

Every backbone integral becomes a Gauss-Legendre quadrature of its integrand. Expressions
are first rewritten in backbone moments (:func:`kinematics.to_moments`), so the quadrature
evaluates ``cos(phi(s_i))`` and ``sin(phi(s_i))`` once per node and every moment
``C_n``/``S_n`` is a dot product with the weights; any other integral (the backbone shape
at ``s < 1``) is lowered node by node. ``QUADRATURE_NODES`` comes from the convergence
study in ``tests/derive/test_quadrature.py`` (see the README).
"""

from __future__ import annotations

from collections.abc import Mapping
from functools import cache

import casadi as ca
import mpmath
import numpy as np
import sympy as sp

from derive import kinematics
from derive.symbols import theta0, theta1

# Chosen from the convergence study (derive/quadrature_study.py, tests/derive/test_quadrature.py):
# QUADRATURE_NODES reach round-off over the verified domain VERIFIED_BOX (the paper's runs and
# the default basin sweeps stay inside it); INNER_NODES over INNER_BOX, where the integrators
# switch to the cheaper rule (derive/codegen.py).
QUADRATURE_NODES = 72
VERIFIED_BOX = (24 * np.pi, 48 * np.pi)
INNER_NODES = 28
INNER_BOX = (5 * np.pi, 10 * np.pi)
# measured by the study (python -m derive.quadrature_study) and checked by tests/derive/test_quadrature.py
VERIFIED_MAX_ERROR = 5e-15
ERROR_OUTSIDE = "7e-15 at 1.1x the box, 4e-10 at 1.25x, 2e-4 at 1.5x (moments, at the corner)"


@cache
def _leggauss(n: int) -> tuple[np.ndarray, np.ndarray]:
    """The ``n``-point rule on ``[-1, 1]``, nodes ascending, each node and weight the double
    nearest its exact value: computed by mpmath at 40 digits and rounded once, so the generated
    code has the same digits on every machine. (NumPy's ``leggauss`` solves an eigenvalue
    problem through LAPACK, whose last digits depend on the CPU kernels OpenBLAS picks: an AVX-512
    and an AVX2 machine generated C that differed in 109,000 lines.) Computed once per ``n``: the
    lowering asks for the same rule thousands of times."""
    with mpmath.workdps(40):
        nodes, weights = mpmath.mp.gauss_quadrature(n, "legendre")
        pairs = sorted(zip(nodes, weights, strict=True))
        x = np.array([float(v) for v, _ in pairs])
        w = np.array([float(v) for _, v in pairs])
    x.flags.writeable = w.flags.writeable = False
    return x, w


def gauss_legendre(n: int, lo: float = 0.0, hi: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Nodes and weights of the ``n``-point Gauss-Legendre rule on ``[lo, hi]``."""
    x, w = _leggauss(n)
    return lo + (hi - lo) * (x + 1) / 2, (hi - lo) * w / 2


class Lowering:
    """Translate SymPy expressions to SX over a fixed symbol environment."""

    def __init__(self, env: Mapping[sp.Symbol, ca.SX], nodes: int = QUADRATURE_NODES):
        self.env = dict(env)
        self.nodes = nodes
        self._memo: dict[sp.Basic, ca.SX] = {}
        s_i, w_i = gauss_legendre(nodes)
        phi = self.env[theta0] * ca.DM(s_i) + self.env[theta1] * ca.DM(s_i**2 / 2)
        self._trig = {"cos": ca.cos(phi), "sin": ca.sin(phi)}
        self._s, self._w = s_i, w_i

    def moment(self, trig: str, n: int) -> ca.SX:
        """``int_0^1 s^n trig(phi) ds`` by Gauss-Legendre quadrature."""
        return ca.dot(ca.DM(self._w * self._s**n), self._trig[trig])

    def __call__(self, expr: sp.Expr | sp.MatrixBase) -> ca.SX:
        if isinstance(expr, sp.MatrixBase):
            rows, cols = expr.shape
            out = ca.SX(rows, cols)
            for i in range(rows):
                for j in range(cols):
                    out[i, j] = self(expr[i, j])
            return out
        return self._lower(kinematics.to_moments(sp.sympify(expr)) if expr.atoms(sp.Integral)
                           and _all_backbone(expr) else sp.sympify(expr))

    def _lower(self, e: sp.Basic) -> ca.SX:
        if e in self._memo:
            return self._memo[e]
        out = self._lower_uncached(e)
        self._memo[e] = out
        return out

    def _lower_uncached(self, e: sp.Basic) -> ca.SX:
        if e.is_Symbol:
            if e in self.env:
                return self.env[e]
            if e.name[:2] in ("C_", "S_"):
                return self.moment(*kinematics.moment_index(e))
            raise KeyError(f"no value for symbol {e} in the lowering environment")
        if e.is_Number:
            return ca.SX(float(e))
        if e.is_Add:
            return _sum(self._lower(a) for a in e.args)
        if e.is_Mul:
            return _product(self._lower(a) for a in e.args)
        if e.is_Pow:
            base, ex = e.args
            b = self._lower(base)
            if ex == 2:
                return b * b
            if ex == -1:
                return 1 / b
            if ex == sp.Rational(1, 2):
                return ca.sqrt(b)
            if ex.is_Integer and ex > 0:
                return ca.power(b, int(ex))
            if ex.is_Integer:
                return 1 / ca.power(b, int(-ex))
            return ca.power(b, self._lower(ex))
        if isinstance(e, sp.cos):
            return ca.cos(self._lower(e.args[0]))
        if isinstance(e, sp.sin):
            return ca.sin(self._lower(e.args[0]))
        if isinstance(e, sp.Integral):
            return self._quadrature(e)
        raise TypeError(f"cannot lower {type(e).__name__}: {e}")

    def _quadrature(self, integral: sp.Integral) -> ca.SX:
        """A general integral ``int_lo^hi f(r) dr`` with numeric limits, node by node."""
        (var, lo, hi), = integral.limits
        nodes, weights = gauss_legendre(self.nodes, float(lo), float(hi))
        f = integral.function
        total = ca.SX(0)
        for x_i, w_i in zip(nodes, weights, strict=True):
            sub = Lowering({**self.env, var: ca.SX(x_i)}, self.nodes)
            total += w_i * sub._lower(f)
        return total


def _all_backbone(expr: sp.Basic) -> bool:
    return all(i.limits[0][1:] == (0, 1) for i in expr.atoms(sp.Integral))


def _sum(items) -> ca.SX:
    items = list(items)
    out = items[0]
    for x in items[1:]:
        out = out + x
    return out


def _product(items) -> ca.SX:
    items = list(items)
    out = items[0]
    for x in items[1:]:
        out = out * x
    return out


