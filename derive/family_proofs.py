"""The claims of today's report, re-run for each member of the family (issue 21), and the
claim x model table of ``generated/derivation_report.md``.

Each ``claim_*`` takes a member and returns a :class:`derive.proofs.Claim` (proved when its
residual cancels to exactly 0), or ``None`` where the claim does not apply to the member.
:data:`PAPER_CLAIMS` says for every claim of today's report (derive/proofs.py) which family
claim covers it for a member, or why none does yet.
"""

from __future__ import annotations

from collections.abc import Callable
from itertools import combinations

import sympy as sp

from derive import family
from derive import family_controllers as fc
from derive.proofs import Claim
from derive.symbols import K_B, K_P, K_V, D, beta, g, k, l, m, s, tau


def _cancel(e: sp.Matrix) -> sp.Matrix:
    return e.applyfunc(lambda x: sp.expand(sp.cancel(sp.expand(x))))


def _symbolic(name, equation, statement, residual, method="symbolic: residual cancels to 0") -> Claim:
    return Claim(name, equation, statement, method, _cancel(sp.Matrix(residual)))


def generic_inertia_matrix(n: int) -> sp.Matrix:
    """A symmetric ``n x n`` ``B(q)`` of undefined functions."""
    q = family.configuration(n)
    return sp.Matrix(n, n, lambda i, j: sp.Function(f"b{min(i, j)}{max(i, j)}", real=True)(*q))


def generic_potential(n: int) -> sp.Expr:
    return sp.Function("U", real=True)(*family.configuration(n))


# --- kinematics ----------------------------------------------------------------------------


def claim_tip_jacobian_under_integral(mb: family.Member) -> Claim:
    n, q = mb.order, family.configuration(mb.order)
    J = family.to_moments(family.tip_position(n).jacobian(q), n)
    expected = l * sp.Matrix([[family.moment("cos", i + 1) / (i + 1) for i in range(n)],
                              [-family.moment("sin", i + 1) / (i + 1) for i in range(n)]])
    return _symbolic("tip_jacobian_under_integral", "Sec. II-A; Della Santina & Rus 2020",
                     "J(1) = l [[C_{i+1}/(i+1)], [-S_{i+1}/(i+1)]] by differentiation under the integral",
                     J - expected)


def claim_pcc_tip_closed_form(mb: family.Member) -> Claim | None:
    """Constant curvature: the tip is ``l ((1 - cos theta)/theta, sin theta/theta)``, and
    ``(0, l)`` at ``theta = 0`` (the limit of the closed form)."""
    if mb.order != 1:
        return None
    th = family.configuration(1)[0]
    tip = family.tip_position(1).doit()  # SymPy's own integration: a Piecewise in theta0
    closed = l * sp.Matrix([(1 - sp.cos(th)) / th, sp.sin(th) / th])
    generic = tip.applyfunc(lambda e: sp.piecewise_fold(e).args[0][0] if isinstance(
        sp.piecewise_fold(e), sp.Piecewise) else e)
    at_zero = tip.subs(th, 0) - l * sp.Matrix([0, 1])
    limit = closed.applyfunc(lambda e: sp.limit(e, th, 0)) - l * sp.Matrix([0, 1])
    res = sp.Matrix([*(generic - closed).applyfunc(sp.simplify), *at_zero, *limit])
    return Claim("pcc_tip_closed_form", "docs/model.md, n = 1",
                 "tip = l ((1 - cos theta)/theta, sin theta/theta) for theta != 0, (0, l) at theta = 0, "
                 "which is the closed form's limit", "symbolic: SymPy integrates, residual cancels", res)


def claim_kinetic_energy_of_sections(mb: family.Member) -> Claim:
    """The section at ``s`` (``s = 1`` for the tip mass), its points averaged over the diameter,
    has the kinetic energy density ``1/2 qd^T (J^T J + D^2/12 a a^T) qd``: ``B`` is ``m`` times it
    (tip) or ``m`` times its integral over ``s`` (uniform)."""
    n, q, qd = mb.order, family.configuration(mb.order), family.velocity(mb.order)
    at = sp.Integer(1) if mb.mass == "tip" else s
    J, a = family.backbone_point(n, at).jacobian(q), family.angle_gradient(n, at)
    T = family.kinetic_energy_density(mb, at)
    res = sp.expand(T - (qd.T * (J.T * J + D**2 / 12 * a * a.T) * qd)[0] / 2)
    # each backbone integral over [0, at] as its atoms (linear in r^j cos/sin(phi(r))), so that
    # equal integrals written differently cancel
    res = res.xreplace({i: family._trig_poly(i.function, family.r, n, family._partial)
                        for i in res.atoms(sp.Integral)})
    phi = family.curvature_angle(n, at)
    res = sp.expand(res.subs(sp.sin(phi) ** 2, 1 - sp.cos(phi) ** 2))
    return Claim("kinetic_energy_of_sections", "(1), docs/model.md",
                 "T of the mass over the diameter is 1/2 qd^T B qd, B = m (J^T J + D^2/12 a a^T) at s = 1 "
                 "(tip) or integrated over s (uniform)",
                 "symbolic: residual cancels to 0 (with sin^2 + cos^2 = 1)", sp.Matrix([res]))


def claim_input_is_angle_gradient(mb: family.Member) -> Claim:
    n = mb.order
    return _symbolic("input_is_angle_gradient", "(1), (5)",
                     "the tip torque's generalised force is a(1) tau = H e_0 tau (A = [1, 1/2] for n = 2)",
                     family.input_vector(n) - family.hankel(n)[:, 0])


# --- Lagrangian, Hamiltonian (generic in B(q), U(q) of order n) -----------------------------


def _el_residual(n: int, B: sp.Matrix, U: sp.Expr) -> sp.Matrix:
    q, qd, qdd = family.configuration(n), family.velocity(n), family.acceleration(n)
    H, a = family.hankel(n), family.input_vector(n)
    L = (qd.T * B * qd)[0] / 2 - U - family.elastic_potential(n)
    t = sp.Symbol("t")
    path = {qi: sp.Function(f"{qi.name}_of_t")(t) for qi in q}
    vel = {qdi: path[qi].diff(t) for qi, qdi in zip(q, qd, strict=True)}
    back = {path[qi].diff(t, 2): qddi for qi, qddi in zip(q, qdd, strict=True)}
    back |= {path[qi].diff(t): qdi for qi, qdi in zip(q, qd, strict=True)}
    back |= {path[qi]: qi for qi in q}
    ddt = sp.Matrix([L]).jacobian(qd).T.xreplace(vel).xreplace(path).diff(t).xreplace(back)
    el = ddt - sp.Matrix([L]).jacobian(q).T + beta * H * qd - a * tau
    G = sp.Matrix([U]).jacobian(q).T
    eq1 = B * qdd + family.coriolis_matrix(B, q, qd) * qd + G + k * H * q + beta * H * qd - a * tau
    return el - eq1


def claim_euler_lagrange_generic(mb: family.Member) -> Claim:
    n = mb.order
    return _symbolic("euler_lagrange_is_eq1_generic", "(1)",
                     f"Euler-Lagrange of L = T - U - k/2 q^T H q (n = {n}) is B qdd + C qd + G + kHq + "
                     "beta H qd = a(1) tau with the Christoffel C, for any symmetric B(q) and U(q)",
                     _el_residual(n, generic_inertia_matrix(n), generic_potential(n)))


def claim_bdot_minus_2c_skew(mb: family.Member) -> Claim:
    n, q, qd = mb.order, family.configuration(mb.order), family.velocity(mb.order)
    B = generic_inertia_matrix(n)
    Bdot = sum((B.diff(q[i]) * qd[i] for i in range(n)), sp.zeros(n, n))
    N = Bdot - 2 * family.coriolis_matrix(B, q, qd)
    return _symbolic("bdot_minus_2c_skew", "(1)", f"Bdot - 2C is skew-symmetric (any symmetric B, n = {n})",
                     N + N.T)


def claim_hamiltonian_form_generic(mb: family.Member) -> Claim:
    """(5) with ``p = B qd`` is (1): ``qdot = dH/dp``, ``pdot = -dH/dq - beta H dH/dp + a u``.
    Written with ``Binv`` an undefined symmetric matrix function and ``B Binv = I`` used through
    ``dBinv/dq_k = -Binv dB/dq_k Binv`` (which differentiating ``B Binv = I`` gives), so that the
    residual is polynomial and cancels for any ``n``."""
    n, q, qd = mb.order, family.configuration(mb.order), family.velocity(mb.order)
    B, U = generic_inertia_matrix(n), generic_potential(n)
    Hn, a = family.hankel(n), family.input_vector(n)
    p = B * qd
    # grad_q of 1/2 p^T Binv p at fixed p, with Binv' = -Binv B' Binv and Binv p = qd:
    dT_dq = sp.Matrix([-(qd.T * B.diff(q[kk]) * qd)[0] / 2 for kk in range(n)])
    grad_q = dT_dq + sp.Matrix([U]).jacobian(q).T + k * Hn * q
    grad_p = qd  # Binv p
    pdot = -grad_q - beta * Hn * grad_p + a * tau
    Bdot = sum((B.diff(q[i]) * qd[i] for i in range(n)), sp.zeros(n, n))
    G = sp.Matrix([U]).jacobian(q).T
    B_qdd = a * tau - family.coriolis_matrix(B, q, qd) * qd - G - k * Hn * q - beta * Hn * qd
    del p
    return _symbolic("hamiltonian_form_generic", "(4)-(5) vs (1)",
                     f"(5) with p = B qd is (1), for any symmetric positive definite B(q) and any U(q), "
                     f"n = {n}",
                     pdot - (Bdot * qd + B_qdd),
                     "symbolic: residual cancels to 0 (d Binv/dq = -Binv dB/dq Binv)")


def claim_inertia_determinant_cauchy_binet(mb: family.Member) -> Claim | None:
    """Tip mass: ``det(J^T J + w a a^T) = sum_{|S| = n} prod w_S det(M_S)^2``, ``M = [J; a^T]``,
    for any ``2 x n`` ``J`` and ``a`` (Cauchy-Binet): the cancellation-free ``det B`` of the
    generated forward dynamics. The uniform mass's ``B`` is an integral; not applicable."""
    if mb.mass != "tip":
        return None
    n = mb.order
    J = sp.Matrix(2, n, lambda i, j: sp.Symbol(f"J{i}{j}", real=True))
    a = sp.Matrix(n, 1, lambda i, _: sp.Symbol(f"a{i}", real=True))
    w = sp.Symbol("w", positive=True)
    lhs = (J.T * J + w * a * a.T).det()
    M = J.col_join(a.T)
    rhs = sum((sp.Mul(*[(1, 1, w)[i] for i in rows]) * M.extract(list(rows), list(range(n))).det() ** 2
               for rows in combinations(range(3), n)), sp.Integer(0))
    return _symbolic("inertia_determinant_sum_of_squares", "(1), docs/model.md",
                     "det B = m^n sum_S w_S det([J(1); a(1)^T]_S)^2 >= 0 (Cauchy-Binet, w = (1, 1, D^2/12)), "
                     "zero exactly where [J(1); a(1)^T] loses rank",
                     sp.Matrix([lhs - rhs]))


def claim_inertia_at_vertical(mb: family.Member) -> Claim | None:
    """Tip mass: is ``B`` regular at the vertical? At ``q = 0`` the tip's height is stationary
    (``dy(1)/dq = 0``), so ``[J(1); a(1)^T]`` has rank at most 2: for ``n <= 2`` ``det B(0) > 0``;
    for ``n = 3`` it is 0, so the tip-mass model has no inertia along one direction at the
    vertical (its forward dynamics and its linearisation at ``q = 0`` do not exist)."""
    det0 = family.inertia_determinant_at_vertical(mb.name)
    if det0 is None:
        return None
    singular = mb.order > 2
    if singular:
        statement = ("det B(0) = 0: B is singular at the vertical (the tip's height is stationary there, "
                     "so [J(1); a(1)^T] has rank 2 < 3); no forward dynamics or linearisation at q = 0")
        res = [det0]
    else:
        statement = f"det B(0) = {sp.sstr(det0)} > 0: B is regular at the vertical"
        res = [sp.Integer(0) if (det0 / (m**mb.order)).subs(D, sp.Rational(1, 10)) > 0 else sp.Integer(1)]
    return _symbolic("inertia_at_vertical", "(1), docs/model.md", statement, res,
                     "symbolic: the Cauchy-Binet sum at q = 0, exact")


# --- equilibria and stability ---------------------------------------------------------------


def claim_vertical_is_equilibrium(mb: family.Member) -> Claim:
    n = mb.order
    G0 = family.at_origin(family.gravity_vector(mb), n)
    return _symbolic("vertical_is_equilibrium", "(2)",
                     "G(0) = 0: q = 0 is an equilibrium with tau = 0, every k",
                     G0)


def claim_open_loop_threshold(mb: family.Member) -> Claim:
    n = mb.order
    S = family.open_loop_stiffness(mb)
    poly = sp.Poly(sp.expand(S.det()), family.kappa)
    thr = family.open_loop_threshold(mb.name)
    minors = [family.hankel(n)[:i, :i].det() for i in range(1, n + 1)]
    res = [len(poly.real_roots()) - n, *[sp.Integer(0) if mi > 0 else sp.Integer(1) for mi in minors]]
    statement = f"q = 0 is a strict minimum of V (stable, tau = 0) iff k/(l g m) > {sp.sstr(thr)}"
    if mb.name == family.DEFAULT:
        res.append(sp.radsimp(thr - (13 + 2 * sp.sqrt(31)) / 60))
        statement += ", the paper's eq. (3)"
    if not isinstance(thr, sp.CRootOf):
        res.append(sp.simplify(S.det().subs(family.kappa, thr)))
    return Claim("open_loop_threshold", "(3)", f"{statement} (= {float(thr):.10f})",
                 f"symbolic: det(kappa H + hess U_g(0)/(m g l)) of degree {n} has {n} real roots (H > 0), "
                 "the threshold is the largest", sp.Matrix(res))


# --- the controllers (derive/family_controllers.py): Propositions 1 and 2 for n angles -----------
#
# Proposition 1 takes B_d = K_B B, so B_d B^-1 = B^-1 B_d = K_B I and B_d^-1 = Binv/K_B; the claims
# below are written with Binv = B^-1 an undefined symmetric matrix function (any inertia matrix)
# and U(q) an undefined potential, so they hold for every member of order n at once.


def _generic_inverse(n: int) -> sp.Matrix:
    q = family.configuration(n)
    return sp.Matrix(n, n, lambda i, j: sp.Function(f"binv{min(i, j)}{max(i, j)}", real=True)(*q))


def _generic_energies(n: int):
    """``(H, H_d, V, V_d, Binv)`` of Proposition 1 with a generic ``Binv`` and ``U``."""
    q, p = family.configuration(n), family.momentum(n)
    Binv, U = _generic_inverse(n), generic_potential(n)
    V = family.elastic_potential(n) + U
    V_d = fc.desired_potential(n, V)
    T = (p.T * Binv * p)[0] / 2
    del q
    return T + V, T / K_B + V_d, V, V_d, Binv


def _grad(e: sp.Expr, v: sp.Matrix) -> sp.Matrix:
    return sp.Matrix([e]).jacobian(v).T


def _fully_actuated(mb: family.Member) -> bool:
    return mb.order == 1


def claim_prop1_kinetic_pde_family(mb: family.Member) -> Claim | None:
    if _fully_actuated(mb):
        return None
    n, q, p = mb.order, family.configuration(mb.order), family.momentum(mb.order)
    Binv = _generic_inverse(n)
    T, T_d = (p.T * Binv * p)[0], (p.T * Binv * p)[0] / K_B  # p^T B^-1 p, p^T B_d^-1 p
    res = fc.left_annihilator(n) * (_grad(T, q) - K_B * _grad(T_d, q))  # B_d B^-1 = K_B I, J_2 = 0
    return _symbolic("prop1_kinetic_pde_family", "(15)-(16)",
                     f"the kinetic part of (15) vanishes with B_d = K_B B, J_2 = 0, for any B(q), n = {n} "
                     "(by construction: B_d B^-1 = K_B I and B_d^-1 = B^-1/K_B are used, not re-derived)",
                     res)


def claim_prop1_potential_pde_family(mb: family.Member) -> Claim | None:
    """``A^perp (grad V - K_B grad V_d) = 0`` with the member's own ``U_g`` and, separately, any
    ``U(q)``."""
    if _fully_actuated(mb):
        return None
    n, q = mb.order, family.configuration(mb.order)
    Ap = fc.left_annihilator(n)
    res = []
    for U in (generic_potential(n), family.to_moments(family.gravity_potential(mb), n)):
        V = family.elastic_potential(n) + U
        res += list(Ap * (_grad(V, q) - K_B * _grad(fc.desired_potential(n, V), q)))
    res.append(Ap * family.input_vector(n))  # A^perp annihilates A, and has full rank n - 1:
    res.append(sp.Integer(0) if Ap.rank() == n - 1 else sp.Integer(1))
    return _symbolic("prop1_potential_pde_family", "(15), (17)-(20)",
                     "the potential part of (15) vanishes with V_d = V/K_B - k/(4 K_B) (A^T q)^2 + "
                     f"K_P/2 (A^T (q - q_d))^2 (the member's U_g, and any U), n = {n}", sp.Matrix(res))


def claim_vd_is_eq17(mb: family.Member) -> Claim | None:
    """For ``n = 2`` the family's ``V_d`` is the paper's eq. (17) (``gamma = 1/2``), any height."""
    if mb.order != 2:
        return None
    from derive import idapbc

    h = sp.Function("h", real=True)(*family.configuration(2))
    V = family.elastic_potential(2) + m * g * h
    res = fc.desired_potential(2, V) - idapbc.desired_potential(h)
    return _symbolic("vd_is_eq17", "(17), (19)-(20)",
                     "for n = 2 the family's V_d is eq. (17) with gamma = 1/2, for any height h(q)",
                     sp.Matrix([sp.expand(res)]))


def claim_vd_stationary_at_target_family(mb: family.Member) -> Claim:
    n, q = mb.order, family.configuration(mb.order)
    V = family.elastic_potential(n) + family.gravity_potential(mb)
    grad_vd = _grad(fc.desired_potential(n, V), q).xreplace(dict.fromkeys(fc.target(n), 0))
    return _symbolic("vd_stationary_at_target_family", "(8)",
                     "grad V_d(0) = 0 at q_d = 0 (G(0) = 0 for the member)",
                     family.at_origin(grad_vd, n))


def claim_prop2_control_closed_form_family(mb: family.Member) -> Claim:
    n, q, p = mb.order, family.configuration(mb.order), family.momentum(mb.order)
    Hq, H_d, _, _, Binv = _generic_energies(n)
    A = family.input_vector(n)
    A_star = (A.T * A).inv() * A.T
    u_es = (A_star * (_grad(Hq, q) - K_B * _grad(H_d, q)))[0]  # (14), B_d B^-1 = K_B I, J_2 = 0
    u_di = (-K_V * A.T * _grad(H_d, p))[0]  # (13)
    law = fc.ida_pbc_law(n).xreplace(dict(zip(family.velocity(n), Binv * p, strict=True)))
    return _symbolic("prop2_control_closed_form_family", "(13)-(14), (21)",
                     f"u_es + u_di = -K_B K_P A^T (q - q_d) + k/2 A^T q - K_V/K_B A^T qd for any B(q), U(q), "
                     f"n = {n}", sp.Matrix([u_es + u_di - law]))


def _closed_loop_target(n: int, H_d: sp.Expr) -> tuple[sp.Matrix, sp.Matrix]:
    """``(grad H_d, (J_d - R_d) grad H_d)`` of (9)-(11) with ``B_d = K_B B``."""
    q, p, A = family.configuration(n), family.momentum(n), family.input_vector(n)
    I, Z = sp.eye(n), sp.zeros(n, n)
    Jd = sp.BlockMatrix([[Z, K_B * I], [-K_B * I, Z]]).as_explicit()  # (9), J_2 = 0
    Rd = sp.BlockMatrix([[Z, Z], [Z, beta * family.hankel(n) * K_B + A * K_V * A.T]]).as_explicit()  # (10)
    gradient = _grad(H_d, q).col_join(_grad(H_d, p))
    return gradient, (Jd - Rd) * gradient


def claim_prop2_energy_rate_family(mb: family.Member) -> Claim:
    n, p, A = mb.order, family.momentum(mb.order), family.input_vector(mb.order)
    _, H_d, _, _, _ = _generic_energies(n)
    gradient, flow = _closed_loop_target(n, H_d)
    gp = _grad(H_d, p)
    claimed = -(gp.T * (A * K_V * A.T + beta * family.hankel(n) * K_B) * gp)[0]
    return _symbolic("prop2_energy_rate_family", "Prop. 2 proof",
                     f"dH_d/dt along (11) = -grad_p H_d^T (A K_V A^T + beta H K_B) grad_p H_d, n = {n}",
                     sp.Matrix([(gradient.T * flow)[0] - claimed]))


def claim_prop2_closed_loop_matches_open_loop_family(mb: family.Member) -> Claim:
    n, q, p = mb.order, family.configuration(mb.order), family.momentum(mb.order)
    Hq, H_d, _, _, Binv = _generic_energies(n)
    _, closed = _closed_loop_target(n, H_d)
    u = fc.ida_pbc_law(n).xreplace(dict(zip(family.velocity(n), Binv * p, strict=True)))
    Hn, A = family.hankel(n), family.input_vector(n)
    open_ = _grad(Hq, p).col_join(-_grad(Hq, q) - beta * Hn * _grad(Hq, p) + A * u)  # (5)
    return _symbolic("prop2_closed_loop_matches_open_loop_family", "(11) vs (5)+(21)",
                     f"the target closed loop (11) equals (5) driven by the law, both rows, n = {n}",
                     closed - open_)


def claim_closed_loop_gain_boundary_family(mb: family.Member) -> Claim:
    """The boundary of :func:`derive.family_controllers.gain_boundary`; the residuals are the facts
    its proof rests on."""
    n, q, qd = mb.order, family.configuration(mb.order), family.velocity(mb.order)
    gb = fc.gain_boundary(mb.name)
    A, Hn = family.input_vector(n), family.hankel(n)
    c = sp.Symbol("c", real=True)
    V = family.elastic_potential(n) + family.gravity_potential(mb)
    hess_vd = family.at_origin(_grad(fc.desired_potential(n, V), q).jacobian(q), n)
    law = fc.ida_pbc_law(n)
    stiffness = gb.S0 - A * sp.Matrix([law]).jacobian(q)  # the linearised closed loop's: B qdd + D qd + S q
    damping = beta * Hn - A * sp.Matrix([law]).jacobian(qd)
    slope = (A.T * gb.S0.adjugate() * A)[0]
    res = [
        *(K_B * hess_vd - stiffness),  # the same S decides the strict minimum of V_d, eq. (8)
        *(stiffness - (gb.S0 + (K_B * K_P - k / 2) * A * A.T)),  # S affine in c = K_B K_P - k/2
        *(damping - (beta * Hn + K_V / K_B * A * A.T)),  # D > 0 with beta > 0
        (gb.S0 + c * A * A.T).det() - gb.S0.det() - c * slope,  # det S affine in c
        sp.together(gb.S0.det() + (gb.kbkp_min - k / 2) * slope),  # the bound is where det S = 0
    ]
    if n > 1:  # A^T adj(S_0) A is a positive multiple of det N^T S_0 N: > 0 where N^T S_0 N > 0
        ratio = sp.cancel(slope / (gb.N.T * gb.S0 * gb.N).det())
        res += [sp.Integer(0) if ratio.is_number and ratio > 0 else sp.Integer(1)]
        # kappa_u: N^T S_0 N / (m g l) = kappa N^T H N + N^T M N with N^T H N > 0 (its leading
        # minors), so it is positive definite iff kappa exceeds every root of its determinant (all
        # real: generalised eigenvalues of a symmetric pencil with a definite matrix); kappa_u is
        # the largest, and a root.
        R = (gb.N.T * family.open_loop_stiffness(mb) * gb.N).applyfunc(sp.expand)
        NHN = gb.N.T * Hn * gb.N
        poly = sp.Poly(sp.expand(R.det()), family.kappa)
        roots = poly.real_roots()
        res += [sp.Integer(0) if all(NHN[:i, :i].det() > 0 for i in range(1, n)) else sp.Integer(1),
                sp.Integer(len(roots) - poly.degree()),
                sp.Integer(0) if sp.simplify(max(roots, key=float) - gb.kappa_u) == 0 else sp.Integer(1),
                sp.Integer(0) if poly.eval(gb.kappa_u).equals(0) else sp.Integer(1)]
    if mb.name == family.DEFAULT:  # the paper's model: Fig. 3's boundary of derive/stability.py
        from derive import stability

        res.append(sp.simplify(gb.kbkp_min / K_B - stability.gain_boundary().kp_min))
    return Claim("closed_loop_gain_boundary_family", "(22)-(23), Fig. 3",
                 f"{fc.boundary_text(mb.name)}; S = K_B hess V_d(0) is the linearised closed loop's "
                 "stiffness, so this is also when q_d = 0 is a strict minimum of V_d",
                 "symbolic: S = S_0 + c A A^T, det S affine in c (matrix determinant lemma), "
                 "N^T S_0 N > 0 solved exactly", sp.Matrix(res).applyfunc(sp.simplify))


def claim_fl_collocated_form_family(mb: family.Member) -> Claim:
    n, q, qd, qdd = (mb.order, family.configuration(mb.order), family.velocity(mb.order),
                     family.acceleration(mb.order))
    B, U = generic_inertia_matrix(n), generic_potential(n)
    C, G = family.coriolis_matrix(B, q, qd), _grad(U, q)
    Hn, A = family.hankel(n), family.input_vector(n)
    form = fc.collocated(n, B, C * qd, G)
    e0 = sp.eye(n)[:, 0]
    lhs = form.B * (Hn * qdd) + form.h - e0 * tau
    eq1 = B * qdd + C * qd + G + k * Hn * q + beta * Hn * qd - A * tau
    return _symbolic("fl_collocated_form_family", "Sec. IV-B-2",
                     f"B~ zdd + h - e_0 tau = H^-1 (eq. (1) residual), z = H q, any B(q), U(q), n = {n}",
                     lhs - Hn.inv() * eq1)


def claim_fl_linearizes_collocated_family(mb: family.Member) -> Claim:
    """For any symmetric ``B~`` (with ``B~_uu`` invertible) and any bias ``h``, the law gives
    ``zdd_0 = v``."""
    n = mb.order
    Bt = sp.Matrix(n, n, lambda i, j: sp.Symbol(f"bt{min(i, j)}{max(i, j)}", real=True))
    h = sp.Matrix(n, 1, lambda i, _: sp.Symbol(f"h{i}", real=True))
    v = sp.Symbol("v", real=True)
    cramer = lambda M, b: M.adjugate() * b / M.det()  # noqa: E731  (SymPy's LU is slow here)
    u = fc.fl_torque(n, Bt, h, v, solve=cramer)
    zdd0 = (Bt.adjugate()[0, :] * (sp.eye(n)[:, 0] * u - h))[0] / Bt.det()
    return _symbolic("fl_linearizes_collocated_family", "Sec. IV-B-2",
                     f"with the law, the collocated coordinate obeys zdd_0 = v (any B~, h), n = {n}",
                     sp.Matrix([sp.together(zdd0 - v)]))


def claim_pd_compensates_at_rest_family(mb: family.Member) -> Claim:
    n, q = mb.order, family.configuration(mb.order)
    G = family.to_moments(family.gravity_vector(mb), n)
    A = family.input_vector(n)
    law = fc.pd_law(n, G).xreplace({**dict(zip(fc.target(n), q, strict=True)),
                                   **dict.fromkeys(family.velocity(n), 0)})
    balance = ((A.T * A).inv() * A.T * (k * family.hankel(n) * q + G))[0]
    return _symbolic("pd_compensates_at_rest_family", "Sec. IV-B-1",
                     "PD torque at rest at the target is A^L (k H q + G(q)) (the member's G)",
                     sp.Matrix([law - balance]))


CONTROLLER_CLAIMS: tuple[Callable[[family.Member], Claim | None], ...] = (
    claim_prop1_kinetic_pde_family,
    claim_prop1_potential_pde_family,
    claim_vd_is_eq17,
    claim_vd_stationary_at_target_family,
    claim_prop2_control_closed_form_family,
    claim_prop2_energy_rate_family,
    claim_prop2_closed_loop_matches_open_loop_family,
    claim_closed_loop_gain_boundary_family,
    claim_fl_collocated_form_family,
    claim_fl_linearizes_collocated_family,
    claim_pd_compensates_at_rest_family,
)


MEMBER_CLAIMS: tuple[Callable[[family.Member], Claim | None], ...] = (
    claim_tip_jacobian_under_integral,
    claim_pcc_tip_closed_form,
    claim_kinetic_energy_of_sections,
    claim_input_is_angle_gradient,
    claim_euler_lagrange_generic,
    claim_bdot_minus_2c_skew,
    claim_hamiltonian_form_generic,
    claim_inertia_determinant_cauchy_binet,
    claim_inertia_at_vertical,
    claim_vertical_is_equilibrium,
    claim_open_loop_threshold,
)

LATER = "not yet derived"
FULLY_ACTUATED = "not applicable (n = 1 is fully actuated: no matching PDE)"
# Every claim of today's report (derive/proofs.py) and what covers it for a member of the family:
# a family claim's name (its verdict), or per curvature order n a claim's name or the reason none
# applies (key 0: every other order).
PAPER_CLAIMS: dict[str, str | dict[int, str]] = {
    "tip_jacobian_under_integral": "tip_jacobian_under_integral",
    "kinetic_energy_of_tip_mass": "kinetic_energy_of_sections",
    "euler_lagrange_is_eq1": "euler_lagrange_is_eq1_generic",
    "euler_lagrange_is_eq1_generic": "euler_lagrange_is_eq1_generic",
    "bdot_minus_2c_skew": "bdot_minus_2c_skew",
    "inertia_determinant_sum_of_squares": "inertia_determinant_sum_of_squares",
    "hamiltonian_form_generic": "hamiltonian_form_generic",
    "hamiltonian_form_sip": "hamiltonian_form_generic",
    "prop1_kinetic_pde_generic": {1: FULLY_ACTUATED, 0: "prop1_kinetic_pde_family"},
    "prop1_potential_pde_generic": {1: FULLY_ACTUATED, 0: "prop1_potential_pde_family"},
    "prop1_matching_generic": {1: FULLY_ACTUATED, 0: "prop1_potential_pde_family"},
    "prop1_potential_pde_sip": {1: FULLY_ACTUATED, 0: "prop1_potential_pde_family"},
    "prop1_matching_sip": {1: FULLY_ACTUATED, 0: "prop1_potential_pde_family"},
    "vd_stationary_at_target": "vd_stationary_at_target_family",
    "gamma_is_one_half": {1: "not applicable (gamma belongs to A = [1, 1/2], n = 2)", 2: "vd_is_eq17",
                          3: "not applicable as stated (gamma belongs to A = [1, 1/2]); its n = 3 analogue, "
                             "V_d shaped in A^T q = theta0 + theta1/2 + theta2/3, is "
                             "prop1_potential_pde_family"},
    "prop2_control_closed_form": "prop2_control_closed_form_family",
    "prop2_energy_rate": "prop2_energy_rate_family",
    "prop2_closed_loop_matches_open_loop": "prop2_closed_loop_matches_open_loop_family",
    "open_loop_threshold": "open_loop_threshold",
    "closed_loop_gain_boundary": "closed_loop_gain_boundary_family",
    "fl_collocated_form": "fl_collocated_form_family",
    "fl_linearizes_collocated": "fl_linearizes_collocated_family",
    "pd_compensates_at_rest": "pd_compensates_at_rest_family",
}
NEW_CLAIMS = ("pcc_tip_closed_form", "input_is_angle_gradient", "vertical_is_equilibrium",
              "inertia_at_vertical")


def run(mb: family.Member) -> list[Claim]:
    """Every family claim that applies to the member: the model's, then the controllers'."""
    return [c for make in (*MEMBER_CLAIMS, *CONTROLLER_CLAIMS) if (c := make(mb)) is not None]


def verdicts(mb: family.Member, claims: list[Claim]) -> dict[str, str]:
    """The member's column of the table: every claim of today's report and the new ones ->
    ``proved`` / ``refuted`` / ``not applicable (why)`` / ``not yet derived``."""
    got = {c.name: ("proved" if c.proved else "refuted") for c in claims}
    out = {}
    for paper, cover in PAPER_CLAIMS.items():
        if isinstance(cover, dict):
            cover = cover.get(mb.order, cover.get(0, LATER))
        if not cover.isidentifier():  # a reason, not a claim's name
            out[paper] = cover
        else:
            out[paper] = got.get(cover, "not applicable (the mass is not at the tip)"
                                 if cover == "inertia_determinant_sum_of_squares" else LATER)
    for name in NEW_CLAIMS:
        out[name] = got.get(name, {"pcc_tip_closed_form": "not applicable (n != 1)",
                                   "inertia_at_vertical": "not applicable (the mass is not at the tip)"}
                            .get(name, LATER))
    return out


def member_report(mb: family.Member, claims: list[Claim], quadrature: dict, equilibria: list[dict]) -> str:
    """``generated/<model>/derivation_report.md``."""
    n_ok = sum(c.proved for c in claims)
    lines = [f"# Derivation report: `{mb.name}`", "", f"{mb.description}.", "",
             "Written by `python -m derive --model " + mb.name + "` (derive/family_proofs.py).", "",
             f"**{n_ok} of {len(claims)} claims proved.**", "",
             "| claim | equation | statement | method | result |", "|---|---|---|---|---|"]
    for c in claims:
        lines.append(f"| `{c.name}` | {c.equation} | {c.statement} | {c.method} | "
                     f"{'proved' if c.proved else '**REFUTED**: residual ' + sp.sstr(list(c.residual))} |")
    vd = quadrature["verified_domain"]
    box = ", ".join(f"|{k_}| <= {v:.4g}" for k_, v in vd.items() if k_.startswith("theta"))
    rule = f"{quadrature['nodes']} nodes" + (f" (nested: {quadrature['outer_nodes']} outer nodes in s, "
                                             f"{quadrature['nodes']} on each [0, s])"
                                             if "outer_nodes" in quadrature else "")
    lines += ["", "## Quadrature", "", f"Gauss-Legendre, {rule}, verified on {box}: largest atom error "
              f"{vd['max_abs_error']:.1e} against 30-digit mpmath at the {vd['points']}.", "",
              "## Equilibria (k = 1, tau = 0, the paper's m, l, D, g)", "",
              "Newton on the generated `sip_static` from a grid of starts over the verified box, "
              "kept when the residual is below 1e-10 (`q = 0` is one for every `k`, proved above); "
              "stable when the Hessian of the potential (the static Jacobian) is positive definite.", "",
              "| q | stable |", "|---|---|"]
    for e in equilibria:
        lines.append(f"| ({', '.join(f'{v:.4f}' for v in e['q'])}) | {'yes' if e['stable'] else 'no'} |")
    lines.append("")
    return "\n".join(lines)


FAMILY_MARK = "## A family of models (issue 21)"


def family_table(columns: dict[str, dict[str, str]]) -> str:
    """The claim x model section of ``generated/derivation_report.md``."""
    names = list(columns)
    rows = list(PAPER_CLAIMS) + list(NEW_CLAIMS)
    lines = [FAMILY_MARK, "",
             "Every claim of the report above, re-run per member by `python -m derive --model NAME` "
             "(derive/family_proofs.py; each member's own report: `generated/<model>/derivation_report.md`). "
             "Each member's model (kinematics, B, C, G, the Hamiltonian form, the open-loop threshold, "
             "equilibria) and its controllers: Propositions 1-2 for n angles (B_d = K_B B, V_d shaped "
             "in the actuated coordinate A^T q, derive/family_controllers.py), PD and the collocated FL, "
             "with the closed-loop gain boundary at q_d = 0.", "",
             "| claim | " + " | ".join(f"`{n}`" for n in names) + " |",
             "|---|" + "---|" * len(names)]
    for row in rows:
        lines.append(f"| `{row}` | " + " | ".join(columns[n].get(row, LATER) for n in names) + " |")
    lines.append("")
    return "\n".join(lines)


def with_family_table(report: str, table: str) -> str:
    """``report`` with its family section (everything from :data:`FAMILY_MARK` on) replaced."""
    head = report.split(FAMILY_MARK)[0].rstrip("\n")
    return head + "\n\n" + table
