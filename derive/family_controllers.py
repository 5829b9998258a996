"""The paper's controllers for every member of the family (issue 21, point 1).

Proposition 1 carries over to any member: with ``B_d = K_B B`` and ``J_2 = 0`` (16) the kinetic
part of the matching PDE (15) vanishes for *any* inertia matrix (``B_d B^-1 = K_B I``), and its
potential part ``A^perp (grad V - K_B grad V_d) = 0`` holds exactly when ``K_B V_d - V`` is a
function of the actuated coordinate ``A^T q`` alone (``A = a(1)``, the tip torque's input
vector, a constant for every member). The paper's choice (17), (19)-(20) with ``gamma = 1/2`` is
that function for ``n = 2``, where ``A^T q = theta0 + theta1/2``; for any ``n``

    ``V_d = V / K_B - k/(4 K_B) (A^T q)^2 + K_P/2 (A^T (q - q_d))^2``,   ``V = k/2 q^T H q + U_g``

(eq. (17) rewritten: for ``n = 2`` it is eq. (17) term by term, a claim of the report), and
Proposition 2's law (21) is the same formula with ``A = [1, 1/2, ..., 1/n]``:

    ``tau = -K_B K_P A^T (q - q_d) + k/2 A^T q - K_V/K_B A^T qd``.

It does not depend on ``B`` or ``U_g``: what depends on the member is whether ``q_d`` is a strict
minimum of ``V_d``, i.e. the closed-loop gain boundary (:func:`gain_boundary`).

PD (Sec. IV-B-1) is written with ``A^L = (A^T A)^-1 A^T`` for any ``n``; the collocated feedback
linearization (Sec. IV-B-2) in ``z = H q`` (so that the input is ``e_0 tau``, as ``A = H e_0``)
is, with ``u`` the unactuated coordinates ``1..n-1``,
``tau = h_0 - B~_0u B~_uu^-1 h_u + (B~_00 - B~_0u B~_uu^-1 B~_u0) v``, ``v = -varphi_P (z_0 -
z_d0) - varphi_D zd_0``, ``h = H^-1 (C qd + G) + k q + beta qd``; for ``n = 1`` (fully actuated)
it is ``tau = h_0 + B~_00 v``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import sympy as sp

from derive import family
from derive.controllers import ControllerSpec, Defaults, Gain
from derive.symbols import K_B, K_P, K_V, beta, fl_kd, fl_kp, g, k, l, m, pd_kd, pd_kp


@cache
def target(n: int) -> sp.Matrix:
    """``q_d = [q_d0, ..., q_d{n-1}]`` (derive/symbols.py's for ``n = 2``)."""
    return sp.Matrix(sp.symbols(f"q_d0:{n}", real=True))


def actuated_coordinate(n: int, q: sp.Matrix | None = None) -> sp.Expr:
    """``A^T q`` with ``A = a(1) = [1, 1/2, ..., 1/n]``: the tip's angle ``phi(1)``."""
    q = family.configuration(n) if q is None else q
    return (family.input_vector(n).T * q)[0]


def left_annihilator(n: int) -> sp.Matrix:
    """A full-rank ``(n-1) x n`` ``A^perp`` with ``A^perp A = 0`` (eq. (15)): rows
    ``e_0 - (i+1) e_i``; ``[1, -2]`` for ``n = 2`` as derive/symbols.py's."""
    return sp.Matrix(n - 1, n, lambda i, j: 1 if j == 0 else (-(i + 2) if j == i + 1 else 0))


def desired_potential(n: int, V: sp.Expr) -> sp.Expr:
    """``V_d = V/K_B - k/(4 K_B) (A^T q)^2 + K_P/2 (A^T (q - q_d))^2`` (module docstring)."""
    y = actuated_coordinate(n)
    e = actuated_coordinate(n, family.configuration(n) - target(n))
    return V / K_B - k / (4 * K_B) * y**2 + K_P / 2 * e**2


def ida_pbc_law(n: int) -> sp.Expr:
    """Proposition 2's (21) for ``n`` angles (module docstring)."""
    q, qd, A = family.configuration(n), family.velocity(n), family.input_vector(n)
    return (-K_B * K_P * (A.T * (q - target(n)))[0] + k / 2 * (A.T * q)[0]
            - K_V / K_B * (A.T * qd)[0])


def pd_law(n: int, G: sp.Matrix) -> sp.Expr:
    """Sec. IV-B-1: ``A^L (k H q + G(q)) + K_P A^T (q_d - q) - K_D A^T qd``."""
    q, qd, A = family.configuration(n), family.velocity(n), family.input_vector(n)
    A_left = (A.T * A).inv() * A.T
    return (A_left * (k * family.hankel(n) * q + G) + pd_kp * A.T * (target(n) - q) - pd_kd * A.T * qd)[0]


@dataclass(frozen=True)
class Collocated:
    """The collocated form in ``z = H q``: ``B~ = H^-1 B H^-1`` and the bias
    ``h = H^-1 (C qd + G) + k q + beta qd``, so that ``B~ zdd + h = e_0 tau``."""

    B: sp.Matrix  # B~
    h: sp.Matrix


def collocated(n: int, B: sp.Matrix, Cqd: sp.Matrix, G: sp.Matrix) -> Collocated:
    """:class:`Collocated` of a member's (or a generic) ``B``, ``C qd``, ``G``."""
    Hi = family.hankel(n).inv()
    return Collocated(B=Hi * B * Hi,
                      h=Hi * (Cqd + G) + k * family.configuration(n) + beta * family.velocity(n))


def fl_torque(n: int, Bt, h, v, solve=None):
    """``tau = h_0 - B~_0u B~_uu^-1 h_u + (B~_00 - B~_0u B~_uu^-1 B~_u0) v`` (module docstring),
    for SymPy matrices or CasADi SX alike; ``solve(M, b)`` solves ``M x = b`` (SymPy's
    ``LUsolve`` by default, ``casadi.solve`` for SX)."""
    if n == 1:
        return h[0, 0] + Bt[0, 0] * v
    solve = solve or (lambda M, b: M.LUsolve(b))
    b_u, B_uu, h_u = Bt[1:, 0], Bt[1:, 1:], h[1:, 0]
    x_h, x_b = solve(B_uu, h_u), solve(B_uu, b_u)
    return h[0, 0] - (b_u.T @ x_h)[0, 0] + (Bt[0, 0] - (b_u.T @ x_b)[0, 0]) * v


def fl_outer_loop(n: int) -> sp.Expr:
    """``v = -varphi_P (z_0 - z_d0) - varphi_D zd_0``, ``z_0 = (H q)_0 = A^T q``."""
    q, qd = family.configuration(n), family.velocity(n)
    return -fl_kp * actuated_coordinate(n, q - target(n)) - fl_kd * actuated_coordinate(n, qd)


def fl_law(mb: family.Member) -> sp.Expr:
    """The collocated FL law of the member in the moment atoms (``B~_uu^-1`` by SymPy's LU)."""
    n = mb.order
    B, Cqd, G = family.equations_of_motion(mb)
    form = collocated(n, B, Cqd, G)
    return fl_torque(n, form.B, form.h, fl_outer_loop(n))


@cache
def controller_specs(mb: family.Member) -> tuple[ControllerSpec, ...]:
    """IDA-PBC, PD, collocated FL and no control for the member, with the paper's gains as
    defaults (whether they stabilise the member is :func:`gain_boundary`'s to say). The FL law
    here is symbolic in the moments (its ``B~_uu^-1`` by SymPy's LU); the generated code builds
    the same formula in CasADi (derive/family_codegen.py)."""
    n = mb.order
    A_text = "A = a(1) = [" + ", ".join("1" if i == 0 else f"1/{i + 1}" for i in range(n)) + "]^T"
    G = family.to_moments(family.gravity_vector(mb), n)
    return (
        ControllerSpec(
            "ida_pbc", "ida-pbc", "IDA-PBC", "IDA-PBC (eq. (21), Proposition 2, for n angles)", "(21)",
            f"tau = -K_B K_P A^T (q - q_d) + k/2 A^T q - K_V/K_B A^T qd,  {A_text}",
            (Gain(K_B, "K_B", "desired inertia B_d = K_B B", "dimensionless", "KB", positive=True),
             Gain(K_P, "K_P", "potential shaping", "K_B K_P in N m/rad", "KP"),
             Gain(K_V, "K_V", "damping injection", "K_V / K_B in N m s/rad", "KV")),
            ida_pbc_law(n),
            (Defaults(1.0, (10.0, 25.0, 1.0), "Table I, tests 1-3 (k = 1), the paper's model's"),
             Defaults(2.0, (10.0, 1.0, 0.1), "Table I, tests 4-6 (k = 2), the paper's model's"))),
        ControllerSpec(
            "pd", "pd", "PD", "PD with compensation of gravity and elasticity (Sec. IV-B-1)", "Sec. IV-B-1",
            f"tau = A^L (k H q + G(q)) + K_P A^T (q_d - q) - K_D A^T qd,  A^L = (A^T A)^-1 A^T,  {A_text}",
            (Gain(pd_kp, "K_P", "proportional gain", "N m/rad", "pd_kp"),
             Gain(pd_kd, "K_D", "derivative gain", "N m s/rad", "pd_kd")),
            pd_law(n, G), (Defaults(1.0, (3.0, 0.01), "Sec. IV-B-1 (Fig. 5)"),)),
        ControllerSpec(
            "fl", "fl", "FL", "collocated partial feedback linearization (Sec. IV-B-2, n angles)",
            "Sec. IV-B-2",
            "tau = h_0 - B~_0u B~_uu^-1 h_u + (B~_00 - B~_0u B~_uu^-1 B~_u0) v,  "
            "v = -phi_P (z_0 - z_d0) - phi_D zd_0,  z = H q" if n > 1 else
            "tau = h_0 + B~_00 v,  v = -phi_P (z_0 - z_d0) - phi_D zd_0,  z = H q",
            (Gain(fl_kp, "phi_P", "outer-loop stiffness", "1/s^2", "fl_kp", aliases=("kp",)),
             Gain(fl_kd, "phi_D", "outer-loop damping", "1/s", "fl_kd", aliases=("kd",))),
            fl_law(mb),
            (Defaults(1.0, (1.0, 1.0), "Sec. IV-B-2 (Fig. 5)"),)),
        ControllerSpec("none", "none", "no control", "no control", "tau = 0", "tau = 0", (), sp.Integer(0),
                       (Defaults(1.0, (), "no gains"),)),
    )


# --- the closed-loop gain boundary at q_d = 0 ----------------------------------------------------


@dataclass(frozen=True)
class GainBoundary:
    """When is ``q_d = 0`` a strict minimum of ``V_d`` (and the linearised closed loop, with
    ``beta > 0``, asymptotically stable)? ``S = K_B hess V_d(0) = S_0 + c A A^T`` with
    ``S_0 = k H + hess U_g(0)`` and ``c = K_B K_P - k/2``. ``S > 0`` iff ``N^T S_0 N > 0`` (``N``
    a basis of ``{x : A^T x = 0}``, where ``c`` does not act) and ``det S > 0``, which is affine in
    ``c``: ``det S = det S_0 + c A^T adj(S_0) A`` (the matrix determinant lemma). So:
    ``k/(m g l) > kappa_u`` and ``K_B K_P > k/2 - det S_0 / (A^T adj(S_0) A)``. For ``n = 1``
    (fully actuated) ``N`` is empty: no condition on ``k``."""

    kappa_u: sp.Expr | None  # k/(m g l) above which N^T S_0 N > 0 (None for n = 1)
    kbkp_min: sp.Expr  # the bound on K_B K_P, in k, m, g, l
    S0: sp.Matrix  # k H + hess U_g(0)
    N: sp.Matrix  # a basis of {x : A^T x = 0}, n x (n - 1)


def kernel_basis(n: int) -> sp.Matrix:
    """``N``: the columns ``(i + 1) e_i - e_0``, ``i = 1..n-1`` (``A^T`` of each is ``1 - 1 = 0``)."""
    return sp.Matrix(n, n - 1, lambda r_, c_: -1 if r_ == 0 else (c_ + 2 if r_ == c_ + 1 else 0))


@cache
def gain_boundary(name: str) -> GainBoundary:
    """:class:`GainBoundary` of the member ``name``, exact (``kappa_u`` a radical or a
    ``CRootOf``, as the open-loop threshold)."""
    mb = family.member(name)
    n = mb.order
    w = m * g * l
    S0 = (w * family.open_loop_stiffness(mb)).subs(family.kappa, k / w)
    A = family.input_vector(n)
    N = kernel_basis(n)
    kappa_u = None
    if n > 1:
        R = (N.T * family.open_loop_stiffness(mb) * N).applyfunc(sp.expand)
        poly = sp.Poly(sp.expand(R.det()), family.kappa)
        roots = poly.real_roots()
        if len(roots) != poly.degree():
            raise ArithmeticError(f"{name}: det N^T S N has complex roots; the boundary argument fails")
        kappa_u = max(roots, key=float)
        kappa_u = sp.radsimp(kappa_u) if not isinstance(kappa_u, sp.CRootOf) else kappa_u
    slope = sp.factor(sp.expand((A.T * S0.adjugate() * A)[0]))
    kbkp_min = sp.factor(sp.together(k / 2 - sp.expand(S0.det()) / slope))
    return GainBoundary(kappa_u=kappa_u, kbkp_min=kbkp_min, S0=S0, N=N)


def boundary_text(name: str) -> str:
    """The boundary in one line (the manifest's ``stability.closed_loop``)."""
    gb = gain_boundary(name)
    first = ("" if gb.kappa_u is None
             else f"k/(g*l*m) > {sp.sstr(gb.kappa_u)} (= {float(gb.kappa_u):.6g}) and ")
    condition = f"{first}K_B*K_P > {sp.sstr(gb.kbkp_min)}"
    if singular_at_vertical(name):
        return (f"q_d = 0 is a strict minimum of V_d iff {condition}; no stability claim: B is singular at "
                "q = 0 (det B(0) = 0), so H_d's kinetic part is not positive definite there and the "
                "closed loop has no linearisation")
    return f"q_d = 0 asymptotically stable iff {condition} (with beta > 0, K_B > 0, K_V >= 0)"


def singular_at_vertical(name: str) -> bool:
    """Is the member's ``B(0)`` singular (``det B(0) = 0``,
    :func:`derive.family.inertia_determinant_at_vertical`, the claim ``inertia_at_vertical`` of
    derive/family_proofs.py)? A uniform mass's is not computed there: ``False``."""
    return family.inertia_determinant_at_vertical(name) == 0
