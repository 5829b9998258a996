"""Kinematics of the affine-curvature backbone (Sec. II-A; conventions of docs/model.md).

Curvature ``kappa(s) = theta0 + theta1 s``; the angle from the vertical is its integral
``phi(s) = theta0 s + theta1 s^2 / 2``. With ``y`` up and positive ``phi`` bending towards
``+x``::

    x(s) = l int_0^s sin(phi(r)) dr,      y(s) = l int_0^s cos(phi(r)) dr.

Every integral over the backbone stays a ``sympy.Integral`` (no Fresnel closed form, which
is singular at ``theta1 = 0``); SymPy differentiates it under the integral sign. For cheap
cancellation in proofs, :func:`to_moments` rewrites any expression in the *backbone
moments* ``C_n = int_0^1 s^n cos(phi) ds`` and ``S_n = int_0^1 s^n sin(phi) ds``, which are
the only integrals the model ever needs.
"""

from __future__ import annotations

from functools import cache

import mpmath
import sympy as sp

from derive.symbols import A, D, l, q, s, theta0, theta1

r = sp.Symbol("r", real=True)  # dummy integration variable for x(s), y(s)


def curvature_angle(at: sp.Expr = s) -> sp.Expr:
    """``phi(s) = theta0 s + theta1 s^2/2``, the angle of the backbone from the vertical."""
    return theta0 * at + theta1 * at**2 / 2


def backbone_point(at: sp.Expr) -> sp.Matrix:
    """Backbone position ``(x(at), y(at))`` as integrals over ``r in [0, at]``."""
    phi = curvature_angle(r)
    return l * sp.Matrix([sp.Integral(sp.sin(phi), (r, 0, at)), sp.Integral(sp.cos(phi), (r, 0, at))])


def section_point(at: sp.Expr, d: sp.Expr) -> sp.Matrix:
    """Point ``(x_sd, y_sd)`` across the thickness, ``d in [-1/2, 1/2]`` (docs/model.md)."""
    phi = curvature_angle(at)
    return backbone_point(at) + d * D * sp.Matrix([sp.cos(phi), -sp.sin(phi)])


def tip_position() -> sp.Matrix:
    """Tip ``(x_1, y_1)``, integrals over ``s in [0, 1]``."""
    phi = curvature_angle(s)
    return l * sp.Matrix([sp.Integral(sp.sin(phi), (s, 0, 1)), sp.Integral(sp.cos(phi), (s, 0, 1))])


def tip_height() -> sp.Expr:
    """``h(q) = y_1``, the tip height whose ``m g h`` is the potential of eq. (4)."""
    return tip_position()[1]


def tip_jacobian() -> sp.Matrix:
    """``J(q) = d(x_1, y_1)/dq``, differentiated under the integral sign."""
    return tip_position().jacobian(q)


def tip_angle_gradient() -> sp.Matrix:
    """``a = dphi(1)/dq = [1, 1/2]^T``: the same vector as ``A`` of eq. (5)."""
    a = sp.Matrix([curvature_angle(1)]).jacobian(q).T
    assert a == A
    return a


# --- backbone moments -------------------------------------------------------------------


@cache
def moment(trig: str, n: int) -> sp.Symbol:
    """The atom ``C_n`` (``trig='cos'``) or ``S_n`` (``'sin'``): ``int_0^1 s^n trig(phi) ds``."""
    if trig not in ("cos", "sin") or n < 0:
        raise ValueError(f"no backbone moment {trig!r}, {n}")
    return sp.Symbol(f"{'C' if trig == 'cos' else 'S'}_{n}", real=True)


def moment_integral(atom: sp.Symbol) -> sp.Integral:
    """The ``sympy.Integral`` that the moment symbol stands for."""
    trig, n = moment_index(atom)
    f = sp.cos if trig == "cos" else sp.sin
    return sp.Integral(s**n * f(curvature_angle(s)), (s, 0, 1))


def moment_index(atom: sp.Symbol) -> tuple[str, int]:
    """``('cos', n)`` for ``C_n``, ``('sin', n)`` for ``S_n``."""
    head, _, n = atom.name.partition("_")
    return ("cos" if head == "C" else "sin"), int(n)


def _integrand_to_moments(integrand: sp.Expr) -> sp.Expr:
    c, sn = sp.Dummy("c"), sp.Dummy("sn")
    phi = curvature_angle(s)
    poly_form = sp.expand(integrand.subs({sp.cos(phi): c, sp.sin(phi): sn}))
    poly = sp.Poly(poly_form, s, c, sn)
    total = sp.Integer(0)
    for (n, ec, es), coeff in poly.terms():
        if (ec, es) == (1, 0):
            total += coeff * moment("cos", n)
        elif (ec, es) == (0, 1):
            total += coeff * moment("sin", n)
        else:
            raise ValueError(f"integrand is not linear in cos/sin(phi): {integrand}")
    return total


def to_moments(expr: sp.Expr | sp.Matrix) -> sp.Expr | sp.Matrix:
    """Replace every backbone integral ``int_0^1 (...) ds`` in ``expr`` by backbone moments.

    Differentiation must happen before (SymPy differentiates under the integral sign); the
    result is a polynomial in the moments, so identities between model quantities reduce
    to polynomial identities that ``expand`` decides exactly.
    """
    if isinstance(expr, sp.MatrixBase):
        return expr.applyfunc(to_moments)
    expr = sp.sympify(expr)
    replacements = {}
    for integral in expr.atoms(sp.Integral):
        (var, lo, hi), = integral.limits
        if lo != 0 or hi != 1:
            raise ValueError(f"not a backbone integral over [0, 1]: {integral}")
        replacements[integral] = _integrand_to_moments(integral.function.xreplace({var: s}))
    return expr.xreplace(replacements)


def moments_in(expr: sp.Expr | sp.Matrix) -> list[sp.Symbol]:
    """The moment atoms an expression depends on, sorted by (trig, n)."""
    atoms = [a for a in sp.sympify(expr).free_symbols if a.name[:2] in ("C_", "S_")]
    return sorted(atoms, key=moment_index)


@cache
def _gauss_legendre_nodes(prec: int) -> list:
    """mpmath's 24-node Gauss-Legendre rule on ``[-1, 1]`` at ``prec`` bits: ``(x, w)`` pairs."""
    from mpmath.calculus.quadrature import GaussLegendre

    return GaussLegendre(mpmath.mp).calc_nodes(4, prec)  # degree 4: 3 * 2**3 = 24 nodes


def evaluate_moments(atoms: list[sp.Symbol], th0: float, th1: float, dps: int = 30) -> dict:
    """High-precision values of moments at ``(theta0, theta1)``, ``dps`` digits.

    Composite 24-node Gauss-Legendre quadrature in mpmath at ``dps + 10`` digits: ``[0, 1]``
    is split into at least 8 equal pieces, and so many that the phase ``phi(s)`` turns by at
    most 4 rad over one (``|phi'| <= |theta0| + |theta1|``). The integrand ``s^n e^{i phi}`` is
    entire; on the Bernstein ellipse ``rho = 10`` around a piece ``|Im phi| <= 13``, so the
    rule's error on it is below ``64/15 e^13 1.3^6 rho^-48 / (rho^2 - 1) < 1e-40``. The nodes
    are shared by all moments, so one pass evaluates every ``C_n`` and ``S_n``. Measured:
    within 3e-32 (the final rounding) of a 60-digit reference (mpmath ``quad`` on pieces of
    1 rad) at 24 points from ``(0, 0)`` and ``(1e-300, 0)`` to ``(1e4, 0)`` and
    ``(-3000, 5000)``; 16 times faster than mpmath's adaptive ``quad`` per moment.
    ``tests/derive/test_derive_model.py`` checks it against ``quad`` at 40 digits.
    """
    wanted = [moment_index(atom) for atom in atoms]
    top = max((n for _, n in wanted), default=0)
    with mpmath.workdps(dps + 10):
        t0, t1 = mpmath.mpf(th0), mpmath.mpf(th1)
        pieces = max(8, int(mpmath.ceil((abs(t0) + abs(t1)) / 4)))
        half = mpmath.mpf(1) / (2 * pieces)  # half the length of a piece
        sums = {"cos": [mpmath.mpf(0)] * (top + 1), "sin": [mpmath.mpf(0)] * (top + 1)}
        for k in range(pieces):
            mid = (2 * k + 1) * half
            for x, w in _gauss_legendre_nodes(mpmath.mp.prec):
                at = mid + half * x
                phase = t0 * at + t1 * at * at / 2
                c, sn = mpmath.cos(phase) * w * half, mpmath.sin(phase) * w * half
                power = mpmath.mpf(1)
                for n in range(top + 1):
                    sums["cos"][n] += power * c
                    sums["sin"][n] += power * sn
                    power *= at
    with mpmath.workdps(dps):
        return {atom: +sums[trig][n] for atom, (trig, n) in zip(atoms, wanted, strict=True)}
