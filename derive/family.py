"""A family of soft inverted pendulums (issue 21): polynomial curvature of order ``n``, the mass
at the tip or spread along the backbone.

Polynomial curvature (C. Della Santina and D. Rus, "Control oriented modeling of soft robots:
the polynomial curvature case", RA-L 2020): ``kappa(s) = sum_{i<n} theta_i s^i``, so the angle
from the vertical is ``phi(s) = sum_i theta_i s^(i+1)/(i+1)`` and the backbone, with the
conventions of the paper's model (docs/model.md), is ``x(s) = l int_0^s sin(phi)``,
``y(s) = l int_0^s cos(phi)``. ``n = 2`` is the paper's affine curvature, eq. (1).

Mass: ``tip`` (the paper's): all of ``m`` at ``s = 1`` over the diameter ``D``,
``B = m (J(1)^T J(1) + D^2/12 a(1) a(1)^T)``, ``U_g = m g y(1)``; ``uniform``: ``m`` spread
evenly over ``s in [0, 1]``, each slice with its cross-section's rotational inertia,
``B = m int_0^1 (J(s)^T J(s) + D^2/12 a(s) a(s)^T) ds``, ``U_g = m g int_0^1 y(s) ds``, where
``J(s) = d(x, y)(s)/dq`` and ``a(s) = dphi(s)/dq``. Elastic ``k/2 q^T H q``, damping ``beta H qd``
with ``H_ij = int_0^1 s^(i+j) ds = 1/(i+j+1)``, input ``a(1) tau`` (a pure torque at the tip).

Every integral over the backbone stays a ``sympy.Integral`` (the positions have no closed form
for ``n >= 2``: Fresnel integrals for ``n = 2``, worse above); SymPy differentiates under the
integral sign. :func:`to_moments` then rewrites an expression in three kinds of atoms, the only
integrals any member needs:

- ``C_j = int_0^1 s^j cos(phi) ds``, ``S_j = int_0^1 s^j sin(phi) ds`` (the moments of
  :mod:`derive.kinematics`, for this member's ``phi``);
- an outer integral over ``s`` *linear* in the inner integrals ``int_0^s r^j trig(phi(r)) dr``
  (the uniform mass's potential) becomes single moments by Fubini:
  ``int_0^1 s^e int_0^s f(r) dr ds = int_0^1 f(r) (1 - r^(e+1))/(e+1) dr``;
- an outer integral *quadratic* in them (the uniform mass's ``J(s)^T J(s)``) becomes a
  double moment ``W = int_0^1 s^e X_i(s) Y_j(s) ds`` with ``X_i(s) = int_0^s r^i trig(phi(r)) dr``,
  evaluated by a nested rule (:mod:`derive.family_lowering`).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import numpy as np
import sympy as sp

from derive.symbols import D, beta, g, k, l, m, s, tau

r = sp.Symbol("r", real=True)  # inner integration variable, r in [0, s]


@dataclass(frozen=True)
class Member:
    """One model of the family: its name, curvature order ``n``, mass distribution, and the
    Gauss-Legendre rule of its generated code with the box of angles it is verified on
    (``|theta_i| <= box[i]``; derive/family_quadrature.py)."""

    name: str
    order: int
    mass: str  # "tip" or "uniform"
    box: tuple[float, ...]
    nodes: int  # the rule over s in [0, 1] (and, for the uniform mass, over each [0, s])
    outer_nodes: int = 0  # uniform mass: the rule over s for the mass distribution

    @property
    def description(self) -> str:
        curv = {1: "constant curvature kappa = theta0 (PCC)", 2: "affine curvature kappa = theta0 + theta1 s",
                3: "quadratic curvature kappa = theta0 + theta1 s + theta2 s^2"}[self.order]
        mass = ("its mass m at the tip over the diameter D" if self.mass == "tip"
                else "its mass m spread evenly along s in [0, 1], each slice with its cross-section's "
                     "inertia")
        return f"the soft inverted pendulum with {curv}, {mass}"


PI = np.pi
# The paper's member keeps the default's verified domain; the others are verified on the boxes
# below (derive/family_quadrature.py, tests/derive/test_family.py): the same largest phase phi(1)
# as the default's box for the tip members. The nested rule of the uniform mass costs
# nodes x outer_nodes trigonometric evaluations, so its box is the default's inner box (phi(1) up
# to 10 pi); its outer integrand, a product of two inner integrals, oscillates twice as fast:
# 40 outer nodes (28 leave 8e-11, 36 reach 2e-15 at the box's corners).
MEMBERS: dict[str, Member] = {mb.name: mb for mb in (
    Member("affine-tip", 2, "tip", (24 * PI, 48 * PI), 72),
    Member("affine-uniform", 2, "uniform", (5 * PI, 10 * PI), 28, 40),
    Member("pcc-tip", 1, "tip", (48 * PI,), 72),
    Member("quadratic-tip", 3, "tip", (12 * PI, 24 * PI, 36 * PI), 72),
    Member("quadratic-uniform", 3, "uniform", (3 * PI, 6 * PI, 9 * PI), 28, 40),
)}
DEFAULT = "affine-tip"  # the paper's model: generated/ itself, with its controllers


def member(name: str) -> Member:
    """The member called ``name``, or a ``KeyError`` listing the family."""
    try:
        return MEMBERS[name]
    except KeyError:
        raise KeyError(f"no model {name!r}; the family: {', '.join(MEMBERS)}") from None


# --- symbols ---------------------------------------------------------------------------


@cache
def configuration(n: int) -> sp.Matrix:
    """``q = [theta0, ..., theta_{n-1}]`` (the same symbols as derive/symbols.py for n = 2)."""
    return sp.Matrix(sp.symbols(f"theta0:{n}", real=True))


@cache
def velocity(n: int) -> sp.Matrix:
    return sp.Matrix(sp.symbols(f"dtheta0:{n}", real=True))


@cache
def acceleration(n: int) -> sp.Matrix:
    return sp.Matrix(sp.symbols(f"ddtheta0:{n}", real=True))


@cache
def momentum(n: int) -> sp.Matrix:
    return sp.Matrix(sp.symbols(f"p0:{n}", real=True))


def state(n: int) -> tuple[sp.Symbol, ...]:
    """``x = [q, qd]``, the state of every generated function."""
    return (*configuration(n), *velocity(n))


def hankel(n: int) -> sp.Matrix:
    """``H_ij = int_0^1 s^(i+j) ds = 1/(i+j+1)`` (eq. (1)'s Hankel matrix for n = 2)."""
    return sp.Matrix(n, n, lambda i, j: sp.Rational(1, i + j + 1))


# --- kinematics (Della Santina & Rus 2020, eq. (1) of the paper for n = 2) --------------------


def curvature_angle(n: int, at: sp.Expr = s) -> sp.Expr:
    """``phi(at) = sum_i theta_i at^(i+1)/(i+1)``."""
    q = configuration(n)
    return sum((q[i] * at ** (i + 1) / (i + 1) for i in range(n)), sp.Integer(0))


def angle_gradient(n: int, at: sp.Expr = s) -> sp.Matrix:
    """``a(at) = dphi(at)/dq = [at^(i+1)/(i+1)]``; ``a(1) = H e_0`` is the input vector."""
    return sp.Matrix([curvature_angle(n, at)]).jacobian(configuration(n)).T


def backbone_point(n: int, at: sp.Expr) -> sp.Matrix:
    """``(x(at), y(at))`` as integrals over ``r in [0, at]``."""
    phi = curvature_angle(n, r)
    return l * sp.Matrix([sp.Integral(sp.sin(phi), (r, 0, at)), sp.Integral(sp.cos(phi), (r, 0, at))])


def tip_position(n: int) -> sp.Matrix:
    """Tip ``(x(1), y(1))``, integrals over ``s in [0, 1]``."""
    phi = curvature_angle(n, s)
    return l * sp.Matrix([sp.Integral(sp.sin(phi), (s, 0, 1)), sp.Integral(sp.cos(phi), (s, 0, 1))])


def section_point(n: int, at: sp.Expr, d: sp.Expr) -> sp.Matrix:
    """A point across the thickness, ``d in [-1/2, 1/2]`` (docs/model.md)."""
    phi = curvature_angle(n, at)
    return backbone_point(n, at) + d * D * sp.Matrix([sp.cos(phi), -sp.sin(phi)])


# --- the model: B, U, C, G, eq. (1) ------------------------------------------------------------


def inertia_matrix(mb: Member) -> sp.Matrix:
    """``B(q)`` of the member (integral form; differentiable under the integral sign)."""
    n, q = mb.order, configuration(mb.order)
    if mb.mass == "tip":
        J, a = tip_position(n).jacobian(q), angle_gradient(n, 1)
        return m * (J.T * J + D**2 / 12 * a * a.T)
    J, a = backbone_point(n, s).jacobian(q), angle_gradient(n, s)
    density = J.T * J + D**2 / 12 * a * a.T
    return density.applyfunc(lambda e: m * sp.Integral(sp.expand(e), (s, 0, 1)))


def gravity_potential(mb: Member) -> sp.Expr:
    """``U_g = m g y(1)`` (tip) or ``m g int_0^1 y(s) ds`` (uniform)."""
    if mb.mass == "tip":
        return m * g * tip_position(mb.order)[1]
    return m * g * sp.Integral(backbone_point(mb.order, s)[1], (s, 0, 1))


def elastic_potential(n: int) -> sp.Expr:
    """``k/2 q^T H q``."""
    q = configuration(n)
    return k * (q.T * hankel(n) * q)[0] / 2


def gravity_vector(mb: Member) -> sp.Matrix:
    """``G = dU_g/dq``."""
    return sp.Matrix([gravity_potential(mb)]).jacobian(configuration(mb.order)).T


def coriolis_matrix(B: sp.Matrix, q: sp.Matrix, qd: sp.Matrix) -> sp.Matrix:
    """``C_ij = sum_k 1/2 (dB_ij/dq_k + dB_ik/dq_j - dB_jk/dq_i) qd_k`` (Christoffel symbols)."""
    n = B.shape[0]
    dB = [B.diff(q[kk]) for kk in range(n)]
    return sp.Matrix(n, n, lambda i, j: sum(
        (dB[kk][i, j] + dB[j][i, kk] - dB[i][j, kk]) * qd[kk] for kk in range(n)) / 2)


def input_vector(n: int) -> sp.Matrix:
    """``a(1)``: the tip torque's generalised force (``A`` of eq. (5) for n = 2)."""
    return angle_gradient(n, 1)


def kinetic_energy_density(mb: Member, at: sp.Expr) -> sp.Expr:
    """From first principles: the kinetic energy per unit mass of the section at ``at``, its
    points ``section_point(at, d)`` averaged over ``d in [-1/2, 1/2]``."""
    n = mb.order
    d = sp.Symbol("d", real=True)
    v = section_point(n, at, d).jacobian(configuration(n)) * velocity(n)
    half = sp.Rational(1, 2)
    return sp.integrate(sp.expand((v.T * v)[0] / 2), (d, -half, half))


def equations_of_motion(mb: Member) -> tuple[sp.Matrix, sp.Matrix, sp.Matrix]:
    """``(B, C qd, G)`` of ``B qdd + C qd + G + k H q + beta H qd = a(1) tau``, in moments."""
    n, q, qd = mb.order, configuration(mb.order), velocity(mb.order)
    B = inertia_matrix(mb)
    return to_moments(B, n), to_moments(coriolis_matrix(B, q, qd) * qd, n), to_moments(gravity_vector(mb), n)


def forcing(mb: Member, Cqd: sp.Matrix, G: sp.Matrix, torque: sp.Expr = tau) -> sp.Matrix:
    """``a(1) tau - C qd - G - k H q - beta H qd``: ``B qdd`` by eq. (1)."""
    n, q, qd = mb.order, configuration(mb.order), velocity(mb.order)
    return input_vector(n) * torque - Cqd - G - k * hankel(n) * q - beta * hankel(n) * qd


def inertia_determinant(mb: Member, B: sp.Matrix) -> sp.Expr:
    """``det B``; for the tip mass, by Cauchy-Binet as a sum of squares without cancellation,
    ``m^n sum_{|S| = n} w_S det(M_S)^2`` over the ``n``-row subsets of ``M = [J(1); a(1)^T]``
    with ``w = (1, 1, D^2/12)`` (``B`` is ill-conditioned, about 1e4 at 0 for the paper's ``D``)."""
    if mb.mass != "tip":
        return B.det(method="berkowitz")
    n = mb.order
    J, a = to_moments(tip_position(n).jacobian(configuration(n)), n), input_vector(n)
    return m**n * cauchy_binet_sum(J.col_join(a.T), (1, 1, D**2 / 12))


@cache
def inertia_determinant_at_vertical(name: str) -> sp.Expr | None:
    """``det B(0)`` of the tip member ``name``, exact (:func:`inertia_determinant`'s Cauchy-Binet
    sum at ``q = 0``, where the backbone integrals are polynomial); ``None`` for a uniform mass."""
    mb = member(name)
    if mb.mass != "tip":
        return None
    n = mb.order
    J = tip_position(n).jacobian(configuration(n))  # under the integral sign
    M = at_origin(J, n).col_join(input_vector(n).T)
    return sp.factor(m**n * cauchy_binet_sum(M, (1, 1, D**2 / 12)))


def cauchy_binet_sum(M: sp.Matrix, weights: tuple) -> sp.Expr:
    """``det(M^T diag(w) M) = sum_{|S| = n} prod_{i in S} w_i det(M[S, :])^2``."""
    from itertools import combinations

    n = M.shape[1]
    return sum((sp.Mul(*[weights[i] for i in rows]) * M.extract(list(rows), list(range(n))).det() ** 2
                for rows in combinations(range(M.shape[0]), n)), sp.Integer(0))


# --- moments -----------------------------------------------------------------------------------


@cache
def moment(trig: str, j: int) -> sp.Symbol:
    """``C_j`` / ``S_j`` (the names of :func:`derive.kinematics.moment`)."""
    return sp.Symbol(f"{'C' if trig == 'cos' else 'S'}_{j}", real=True)


@cache
def _partial(trig: str, j: int) -> sp.Symbol:
    """The inner integral ``int_0^s r^j trig(phi(r)) dr`` while its outer one is reduced."""
    return sp.Symbol(f"{'Cp' if trig == 'cos' else 'Sp'}_{j}", real=True)


@cache
def double_moment(e: int, x: tuple[str, int], y: tuple[str, int]) -> sp.Symbol:
    """``W = int_0^1 s^e X_i(s) Y_j(s) ds``, ``X_i(s) = int_0^s r^i trig(phi(r)) dr`` (``x <= y``)."""
    x, y = sorted([x, y])
    return sp.Symbol(f"W_{e}_{x[0]}{x[1]}_{y[0]}{y[1]}", real=True)


def moment_index(atom: sp.Symbol) -> tuple:
    """``('cos', j)`` for ``C_j``; ``('W', e, (trig, i), (trig, j))`` for a double moment."""
    head, *rest = atom.name.split("_")
    if head == "W":
        e, x, y = rest
        return ("W", int(e), (x[:3], int(x[3:])), (y[:3], int(y[3:])))
    return ("cos" if head == "C" else "sin"), int(rest[0])


def atoms_in(expr) -> list[sp.Symbol]:
    """The moment atoms of a reduced expression, in a fixed order."""
    atoms = [a for a in sp.sympify(expr).free_symbols if a.name[:2] in ("C_", "S_", "W_")]
    return sorted(atoms, key=lambda a: a.name)


def _trig_poly(integrand: sp.Expr, var: sp.Symbol, n: int, atom) -> sp.Expr:
    """``integrand`` (a polynomial in ``var`` times ``cos/sin(phi(var))``) as ``atom`` terms."""
    c, sn = sp.Dummy("c"), sp.Dummy("sn")
    phi = curvature_angle(n, var)
    poly = sp.Poly(sp.expand(integrand.subs({sp.cos(phi): c, sp.sin(phi): sn})), var, c, sn)
    total = sp.Integer(0)
    for (j, ec, es), coeff in poly.terms():
        if (ec, es) == (1, 0):
            total += coeff * atom("cos", j)
        elif (ec, es) == (0, 1):
            total += coeff * atom("sin", j)
        else:
            raise ValueError(f"integrand is not linear in cos/sin(phi): {integrand}")
    return total


def _outer(integrand: sp.Expr, n: int) -> sp.Expr:
    """``int_0^1 integrand ds`` with the inner integrals already :func:`_partial` atoms."""
    partials = sorted((a for a in integrand.free_symbols if a.name[:3] in ("Cp_", "Sp_")), key=str)
    poly = sp.Poly(sp.expand(integrand), s, *partials)
    total = sp.Integer(0)
    for powers, coeff in poly.terms():
        e, used = powers[0], [(p, k_) for p, k_ in zip(partials, powers[1:], strict=True) if k_]
        idx = [("cos" if p.name[0] == "C" else "sin", int(p.name[3:])) for p, k_ in used for _ in range(k_)]
        if not idx:  # a polynomial in s
            total += coeff / (e + 1)
        elif len(idx) == 1:  # Fubini: int_0^1 s^e int_0^s f = int_0^1 f(r) (1 - r^(e+1))/(e+1)
            trig, j = idx[0]
            total += coeff * (moment(trig, j) - moment(trig, j + e + 1)) / (e + 1)
        elif len(idx) == 2:
            total += coeff * double_moment(e, *idx)
        else:
            raise ValueError(f"outer integrand of degree {len(idx)} in the inner integrals")
    return total


def to_moments(expr, n: int):
    """Replace every backbone integral of ``expr`` (a member of order ``n``) by moment atoms.

    Differentiate first (SymPy differentiates under the integral sign); the result is a
    polynomial in the atoms, so identities between model quantities are polynomial identities.
    """
    if isinstance(expr, sp.MatrixBase):
        return expr.applyfunc(lambda e: to_moments(e, n))
    expr = sp.sympify(expr)
    integrals = expr.atoms(sp.Integral)
    if not integrals:
        return expr
    outer, single = {}, {}
    for integral in integrals:
        (var, lo, hi), = integral.limits
        if lo != 0:
            raise ValueError(f"not a backbone integral: {integral}")
        if hi == s and var == r:
            continue  # an inner integral: reduced with its outer one
        if hi != 1:
            raise ValueError(f"not a backbone integral over [0, 1]: {integral}")
        inner = {i for i in integral.function.atoms(sp.Integral)}
        if inner:
            f = integral.function.xreplace(
                {i: _trig_poly(i.function, r, n, _partial) for i in inner})
            outer[integral] = _outer(f.xreplace({var: s}), n)
        else:
            single[integral] = _trig_poly(integral.function.xreplace({var: s}), s, n, moment)
    return expr.xreplace(outer | single)


def at_origin(expr, n: int):
    """Evaluate at ``q = qd = 0``, where the backbone integrals are polynomial."""
    zero = dict.fromkeys(state(n), 0)
    return sp.sympify(expr).xreplace(zero).doit()


# --- stability of the vertical, the analogue of eq. (3) -------------------------------------

kappa = sp.Symbol("kappa", positive=True)  # k / (m g l)


def open_loop_stiffness(mb: Member) -> sp.Matrix:
    """``hess (k/2 q^T H q + U_g)(0)``, divided by ``m g l``, with ``k = kappa m g l``."""
    n, q = mb.order, configuration(mb.order)
    U = gravity_potential(mb)
    hess = at_origin(sp.Matrix([U]).jacobian(q).T.jacobian(q), n)
    return (kappa * hankel(n) + sp.simplify(hess / (m * g * l))).applyfunc(sp.nsimplify)


@cache
def open_loop_threshold(name: str) -> sp.Expr:
    """The ``k/(m g l)`` above which ``q = 0`` is a strict minimum of the potential (stable
    with ``tau = 0``): ``S(kappa) = kappa H + M``, ``H > 0``, is positive definite iff ``kappa``
    exceeds every root of ``det S(kappa)`` (the generalised eigenvalues of ``(-M, H)``, all real),
    so the threshold is the largest root (exact: radicals for n <= 2, a ``CRootOf`` for n = 3)."""
    S = open_loop_stiffness(member(name))
    poly = sp.Poly(sp.expand(S.det()), kappa)
    roots = poly.real_roots()
    if len(roots) != poly.degree():
        raise ArithmeticError(f"{name}: det S(kappa) has complex roots; the threshold argument fails")
    top = max(roots, key=lambda x: float(x))
    return sp.radsimp(top) if not isinstance(top, sp.CRootOf) else top
