"""Numerical evaluation of derived expressions, independent of the generated code.

Two evaluators of expressions written in backbone moments (:func:`kinematics.to_moments`):
``high_precision`` (mpmath quadrature at 30 digits, the reference the generated code is
checked against) and ``lambdify_numpy`` (NumPy, Gauss-Legendre with many nodes, for quick
physics checks such as energy conservation inside ``derive``'s own tests).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import mpmath
import numpy as np
import sympy as sp

from derive import kinematics
from derive.symbols import theta0, theta1


def high_precision(expr: sp.Expr | sp.Matrix, values: dict, dps: int = 30) -> sp.Matrix:
    """Evaluate ``expr`` (may contain backbone integrals) at ``values`` with mpmath."""
    expr = kinematics.to_moments(expr)
    expr = expr if isinstance(expr, sp.MatrixBase) else sp.Matrix([expr])
    atoms = kinematics.moments_in(expr)
    with mpmath.workdps(dps):
        th = (mpmath.mpf(values[theta0]), mpmath.mpf(values[theta1]))
        moment_values = kinematics.evaluate_moments(atoms, *th, dps=dps)
        subs = {key: sp.Float(mpmath.nstr(v, dps), dps) for key, v in values.items()}
        subs |= {a: sp.Float(mpmath.nstr(v, dps), dps) for a, v in moment_values.items()}
        return expr.xreplace(subs).evalf(dps)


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
