"""Numerical evaluation of derived expressions, independent of the generated code.

Two evaluators of expressions written in backbone moments (:func:`kinematics.to_moments`):
``high_precision`` (30-digit mpmath arithmetic and quadrature, the reference of the numeric
claims) and ``lambdify_numpy`` (NumPy, Gauss-Legendre with many nodes, for quick
physics checks such as energy conservation inside ``derive``'s own tests).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import mpmath
import numpy as np
import sympy as sp

from derive import kinematics
from derive.symbols import theta0, theta1


def high_precision(expr: sp.Expr | sp.Matrix, dps: int = 30) -> Callable[[dict], list]:
    """``expr`` (may contain backbone integrals) as a function of a point ``{symbol: value}``
    that returns its entries (row by row) as mpmath numbers: every operation in ``dps``-digit
    arithmetic, the backbone moments by :func:`kinematics.evaluate_moments` at that precision.
    The expression is turned into mpmath code once (``sympy.lambdify``), so many points cost
    little more than one; each value is taken at ``dps`` significant decimal digits."""
    expr = kinematics.to_moments(expr)
    expr = expr if isinstance(expr, sp.MatrixBase) else sp.Matrix([expr])
    atoms = kinematics.moments_in(expr)
    symbols = sorted(expr.free_symbols - set(atoms), key=str)
    f = sp.lambdify([*symbols, *atoms], list(expr), modules="mpmath")

    def evaluate(values: dict) -> list:
        with mpmath.workdps(dps):
            moments = kinematics.evaluate_moments(atoms, values[theta0], values[theta1], dps=dps)
            args = [mpmath.mpf(mpmath.nstr(mpmath.mpf(values[s]), dps)) for s in symbols]
            return list(f(*args, *[moments[a] for a in atoms]))

    return evaluate


def lambdify_numpy(expr: sp.Expr | sp.Matrix, args: Sequence[sp.Symbol],
                   nodes: int = 40) -> Callable[..., np.ndarray]:
    """A NumPy function of ``args`` (which must include ``theta0, theta1``)."""
    expr = kinematics.to_moments(expr)
    atoms = kinematics.moments_in(expr)
    f = sp.lambdify([*args, *atoms], expr, modules="numpy")
    x, wts = np.polynomial.legendre.leggauss(nodes)
    s_nodes, s_weights = (x + 1) / 2, wts / 2
    i0, i1 = list(args).index(theta0), list(args).index(theta1)

    def evaluate(*vals: float) -> np.ndarray:
        phi = vals[i0] * s_nodes + vals[i1] * s_nodes**2 / 2
        trig = {"cos": np.cos(phi), "sin": np.sin(phi)}
        mom = []
        for atom in atoms:
            kind, n = kinematics.moment_index(atom)
            mom.append(np.dot(s_weights, s_nodes**n * trig[kind]))
        return np.asarray(f(*vals, *mom), dtype=float)

    return evaluate
