"""Every claim of the paper that can be proved, as a function returning a :class:`Claim`.

A claim is *proved* when its residual simplifies to exactly zero (symbolic claims) or is
below ``1e-20`` at every sample point in 30-digit arithmetic (numeric claims, used only
where the symbolic route is needlessly expensive). The tests in ``tests/`` call these
functions one by one; ``python -m derive`` runs all of them and writes a report.
"""

from __future__ import annotations

import random
from collections.abc import Callable
from dataclasses import dataclass, field

import sympy as sp

from derive import baselines, hamiltonian, idapbc, kinematics, lagrangian, numeric, stability
from derive.hamiltonian import generic_height, generic_inertia_matrix, grad
from derive.symbols import (
    K_B,
    K_P,
    K_V,
    ONE_HALF,
    A,
    D,
    H,
    beta,
    g,
    gamma,
    k,
    l,
    m,
    p,
    q,
    q_d,
    qd,
    qdd,
    tau,
    u,
)


@dataclass(frozen=True)
class Claim:
    """One proved (or refuted) statement of the paper."""

    name: str
    equation: str
    statement: str
    method: str
    residual: sp.Matrix
    numeric_max: float | None = None
    notes: tuple[str, ...] = field(default=())

    @property
    def proved(self) -> bool:
        if self.numeric_max is not None:
            return self.numeric_max < 1e-20
        return all(e == 0 for e in self.residual)


def reduce(expr: sp.Expr | sp.Matrix) -> sp.Matrix:
    """Canonical form for residuals: backbone moments, then ``cancel`` and ``expand``.

    Every residual here is a rational function of the moments, of ``q, qd, p`` and of
    undefined functions and their derivatives, so ``cancel`` decides whether it is zero.
    """
    expr = expr if isinstance(expr, sp.MatrixBase) else sp.Matrix([expr])
    return kinematics.to_moments(expr).applyfunc(lambda e: sp.expand(sp.cancel(sp.expand(e))))


def _symbolic(name: str, equation: str, statement: str, residual, method: str = "") -> Claim:
    return Claim(name, equation, statement, method or "symbolic: residual cancels to 0",
                 reduce(residual))


# Sample points in 30-digit arithmetic for the SIP's own B (numeric claims).
def sample_points(n: int = 12, seed: int = 2024) -> list[dict]:
    """Fixed-seed points over ``|th0| <= 4 pi``, ``|th1| <= 8 pi``, plus special ones."""
    rng = random.Random(seed)
    pi = 3.141592653589793
    pts = [(0.0, 0.0), (1.3, 0.0), (2 * pi, -6 * pi), (0.0, -2.1)]
    pts += [(rng.uniform(-4 * pi, 4 * pi), rng.uniform(-8 * pi, 8 * pi)) for _ in range(n)]
    out = []
    for th0, th1 in pts:
        out.append({q[0]: th0, q[1]: th1, qd[0]: rng.uniform(-3, 3), qd[1]: rng.uniform(-3, 3),
                    m: rng.uniform(0.5, 2), l: rng.uniform(0.5, 2), D: rng.uniform(0.05, 0.3),
                    g: 9.81, beta: rng.uniform(0, 1), k: rng.uniform(0.5, 3),
                    tau: rng.uniform(-5, 5), u: rng.uniform(-5, 5)})
    return out


def _numeric(name: str, equation: str, statement: str, residual: sp.Matrix) -> Claim:
    residual = kinematics.to_moments(residual)
    worst = 0.0
    points = sample_points()
    evaluate = numeric.high_precision(residual)
    for pt in points:
        worst = max(worst, max(abs(float(v)) for v in evaluate(pt)))
    return Claim(name, equation, statement,
                 f"numeric: 30-digit mpmath quadrature at {len(points)} points", residual,
                 numeric_max=worst)


# --- 1. kinematics -------------------------------------------------------------------


def claim_tip_jacobian_under_integral() -> Claim:
    """The tip Jacobian is the backbone integral of ``d phi/dq`` times the local direction."""
    expected = l * sp.Matrix([[kinematics.moment("cos", 1), kinematics.moment("cos", 2) / 2],
                              [-kinematics.moment("sin", 1), -kinematics.moment("sin", 2) / 2]])
    return _symbolic("tip_jacobian_under_integral", "Sec. II-A, docs/model.md",
                     "J = d(x_1, y_1)/dq = l [[C_1, C_2/2], [-S_1, -S_2/2]] (differentiation "
                     "under the integral sign, no Fresnel forms)",
                     kinematics.tip_jacobian() - expected)


def claim_kinetic_energy_of_tip_mass() -> Claim:
    """``T`` averaged over the tip section equals ``1/2 qd^T B qd`` with docs/model.md's ``B``."""
    T = lagrangian.kinetic_energy_of_tip_section()
    B = lagrangian.inertia_matrix()
    res = reduce(T - (qd.T * B * qd)[0] / 2)
    c1 = sp.cos(kinematics.curvature_angle(1))
    res = res.applyfunc(lambda e: sp.expand(e.subs(sp.sin(kinematics.curvature_angle(1)) ** 2, 1 - c1**2)))
    return Claim("kinetic_energy_of_tip_mass", "(1), docs/model.md",
                 "T of the tip mass spread over d in [-1/2, 1/2] is 1/2 qd^T m (J^T J + D^2/12 a a^T) qd",
                 "symbolic: residual cancels to 0 (with sin^2 + cos^2 = 1)", res)


# --- 2. Lagrangian ---------------------------------------------------------------------


def claim_euler_lagrange_is_eq1() -> Claim:
    """Euler-Lagrange equations of ``L = T - U - k/2 q^T H q`` are eq. (1) with Christoffel ``C``."""
    return _symbolic("euler_lagrange_is_eq1", "(1)",
                     "d/dt dL/dqd - dL/dq + beta H qd - A tau equals "
                     "B qdd + C qd + G + kHq + beta H qd - H[1,0]^T tau",
                     lagrangian.euler_lagrange_residual() - lagrangian.equations_of_motion_residual())


def claim_euler_lagrange_is_eq1_generic() -> Claim:
    B, h = generic_inertia_matrix(), generic_height()
    return _symbolic("euler_lagrange_is_eq1_generic", "(1)",
                     "the Christoffel C reproduces Euler-Lagrange for any symmetric B(q) and h(q)",
                     lagrangian.euler_lagrange_residual(B, h) - lagrangian.equations_of_motion_residual(B, h))


def claim_bdot_minus_2c_skew() -> Claim:
    """``Bdot - 2 C`` is skew-symmetric (passivity of (1)) for any symmetric ``B(q)``."""
    B = generic_inertia_matrix()
    C = lagrangian.coriolis_matrix(B)
    Bdot = sum((B.diff(q[i]) * qd[i] for i in range(2)), sp.zeros(2, 2))
    N = Bdot - 2 * C
    return _symbolic("bdot_minus_2c_skew", "(1)", "Bdot - 2C is skew-symmetric", N + N.T)


def claim_inertia_determinant_sum_of_squares() -> Claim:
    return _symbolic("inertia_determinant_sum_of_squares", "(1), docs/model.md",
                     "det B = m^2 (det(J)^2 + D^2/12 norm(adj(J)^T a)^2) > 0",
                     sp.Matrix([lagrangian.inertia_matrix().det() - lagrangian.inertia_determinant()]))


# --- 3. Hamiltonian form -------------------------------------------------------------------


def _hamiltonian_vs_lagrangian(B: sp.Matrix, h: sp.Expr) -> sp.Matrix:
    """(5) with ``p = B qd`` minus (1): ``[qdot - qd; pdot - d/dt(B qd)]``."""
    rhs = hamiltonian.port_hamiltonian_dynamics(B, h, u).xreplace(dict(zip(p, B * qd, strict=True)))
    Bdot = sum((B.diff(q[i]) * qd[i] for i in range(2)), sp.zeros(2, 2))
    C = lagrangian.coriolis_matrix(B)
    G = lagrangian.gravity_vector(h)
    B_qdd = A * u - C * qd - G - k * H * q - beta * H * qd  # B qdd from eq. (1)
    return (rhs[:2, 0] - qd).col_join(rhs[2:, 0] - (Bdot * qd + B_qdd))


def claim_hamiltonian_form_generic() -> Claim:
    return _symbolic("hamiltonian_form_generic", "(4)-(5) vs (1)",
                     "(5) with p = B qd is (1), for any symmetric positive definite B(q) and any h(q)",
                     _hamiltonian_vs_lagrangian(generic_inertia_matrix(), generic_height()))


def claim_hamiltonian_form_sip() -> Claim:
    return _numeric("hamiltonian_form_sip", "(4)-(5) vs (1)",
                    "(5) with p = B qd is (1) for the SIP's own B(q) and h(q)",
                    _hamiltonian_vs_lagrangian(lagrangian.inertia_matrix(), kinematics.tip_height()))


# --- 4-5. IDA-PBC and Proposition 1 -------------------------------------------------------


def _prop1(B: sp.Matrix, h: sp.Expr, B_d: sp.Matrix | None = None, gam: sp.Expr = ONE_HALF):
    B_d = idapbc.desired_inertia_matrix(B) if B_d is None else B_d
    V_d = idapbc.desired_potential(h, gam)
    return B_d, V_d


def claim_prop1_kinetic_pde_generic() -> Claim:
    B = generic_inertia_matrix()
    B_d, _ = _prop1(B, generic_height())
    return _symbolic("prop1_kinetic_pde_generic", "(15)-(16), Prop. 1",
                     "B_d = K_B B, J_2 = 0 solve the kinetic PDE identically in q, p, K_B, for any B(q)",
                     idapbc.kinetic_matching_residual(B, B_d))


def claim_prop1_potential_pde_generic() -> Claim:
    B, h = generic_inertia_matrix(), generic_height()
    B_d, V_d = _prop1(B, h)
    return _symbolic("prop1_potential_pde_generic", "(17)-(18), Prop. 1",
                     "V_d of (17) solves the potential PDE (18) identically, for any B(q), h(q)",
                     idapbc.potential_matching_residual(B, B_d, h, V_d))


def claim_prop1_matching_generic() -> Claim:
    B, h = generic_inertia_matrix(), generic_height()
    B_d, V_d = _prop1(B, h)
    return _symbolic("prop1_matching_generic", "(15), Prop. 1",
                     "the whole matching PDE (15) vanishes identically in q, p and every parameter",
                     idapbc.matching_residual(B, h, B_d, V_d))


def claim_prop1_potential_pde_sip() -> Claim:
    B, h = lagrangian.inertia_matrix(), kinematics.tip_height()
    B_d, V_d = _prop1(B, h)
    return _symbolic("prop1_potential_pde_sip", "(17)-(18), Prop. 1",
                     "V_d of (17) solves (18) identically for the SIP's own B(q), h(q) (in moments)",
                     idapbc.potential_matching_residual(B, B_d, h, V_d))


def claim_prop1_matching_sip() -> Claim:
    B, h = lagrangian.inertia_matrix(), kinematics.tip_height()
    B_d, V_d = _prop1(B, h)
    residual = idapbc.matching_residual(B, h, B_d, V_d)
    residual = residual.xreplace({K_B: sp.Rational(37, 7), K_P: sp.Rational(13, 3),
                                  q_d[0]: sp.Rational(1, 5), q_d[1]: -sp.Rational(2, 3),
                                  p[0]: sp.Rational(3, 2), p[1]: -sp.Rational(5, 4)})
    return _numeric("prop1_matching_sip", "(15), Prop. 1",
                    "(15) vanishes for the SIP's own B(q), h(q), at p = [3/2, -5/4], K_B = 37/7, "
                    "K_P = 13/3, q_d = [1/5, -2/3] and random q and parameters", residual)


def claim_vd_stationary_at_target() -> Claim:
    """Below (20): ``grad V_d(q_d) = 0``, since the SIP's ``G(0) = 0`` (at ``q_d = 0``)."""
    h = generic_height()
    V_d = idapbc.desired_potential(h)
    shaped = sp.expand(grad(V_d, q) - m * g * grad(h, q) / K_B)  # all but gravity
    origin = {q[0]: 0, q[1]: 0, q_d[0]: 0, q_d[1]: 0}
    res = shaped.xreplace(origin).col_join(stability.at_origin(lagrangian.gravity_vector()))
    return _symbolic("vd_stationary_at_target", "(8), (20)",
                     "grad V_d(0) = m g grad h(0)/K_B at q_d = 0, and G(0) = 0 for the SIP",
                     res)


# --- 6. gamma -------------------------------------------------------------------------


def gamma_solutions() -> list[sp.Expr]:
    """All ``gamma`` for which (18) with (19)-(20) holds for all ``q``, ``q_d``, ``k``, ``K_P``."""
    B, h = generic_inertia_matrix(), generic_height()
    B_d, V_d = _prop1(B, h, gam=gamma)
    res = reduce(idapbc.potential_matching_residual(B, B_d, h, V_d))[0]
    coeffs = sp.Poly(res, q[0], q[1], q_d[0], q_d[1], k, K_P).coeffs()
    return sp.solve(coeffs, gamma, dict=False)


def claim_gamma_is_one_half() -> Claim:
    sols = gamma_solutions()
    sols = [sp.Eq(gamma, s_) if not isinstance(s_, tuple) else sp.Eq(gamma, s_[0]) for s_ in sols]
    values = [e.rhs for e in sols]
    res = sp.Matrix([len(values) - 1, values[0] - sp.Rational(1, 2)]) if values else sp.Matrix([1])
    return Claim("gamma_is_one_half", "(19)-(20)",
                 "gamma = 1/2 is the only gamma for which (18) holds for all q, q_d, k, K_P",
                 f"symbolic: coefficients of (18) in q, q_d, k, K_P solved for gamma: {values}",
                 res)


# --- 7. Proposition 2 ------------------------------------------------------------------


def claim_prop2_control_closed_form() -> Claim:
    B, h = generic_inertia_matrix(), generic_height()
    B_d, V_d = _prop1(B, h)
    u_total = idapbc.energy_shaping(B, h, B_d, V_d) + idapbc.damping_injection(B_d, V_d)
    u_total = u_total.xreplace(dict(zip(p, B * qd, strict=True)))
    return _symbolic("prop2_control_closed_form", "(13)-(14) -> (21)",
                     "u_es + u_di with (16)-(17) and p = B qd is exactly (21)",
                     sp.Matrix([u_total - idapbc.energy_shaping_control()]))


def claim_prop2_energy_rate() -> Claim:
    B, h = generic_inertia_matrix(), generic_height()
    B_d, V_d = _prop1(B, h)
    res = idapbc.desired_energy_rate(B, h, B_d, V_d) - idapbc.claimed_energy_rate(B, B_d, V_d)
    return _symbolic("prop2_energy_rate", "Prop. 2 proof",
                     "dH_d/dt along (11) = -grad_p H_d^T (A K_V A^T + beta H K_B) grad_p H_d",
                     sp.Matrix([res]))


def claim_prop2_closed_loop_matches_open_loop() -> Claim:
    B, h = generic_inertia_matrix(), generic_height()
    B_d, V_d = _prop1(B, h)
    closed = idapbc.closed_loop_dynamics(B, h, B_d, V_d)
    u21 = idapbc.energy_shaping_control().xreplace(dict(zip(qd, hamiltonian.inverse(B) * p, strict=True)))
    open_ = hamiltonian.port_hamiltonian_dynamics(B, h, u21)
    return _symbolic("prop2_closed_loop_matches_open_loop", "(11) vs (5)+(21)",
                     "the target closed loop (11) equals (5) driven by (21), both rows",
                     closed - open_)


# --- 8. stability ---------------------------------------------------------------------


def claim_open_loop_threshold() -> Claim:
    thr = stability.open_loop_threshold()
    return Claim("open_loop_threshold", "(3)",
                 "q = 0 is stable with tau = 0 iff k/(l g m) > (13 + 2 sqrt(31))/60",
                 f"symbolic: Hessian of V at 0, exact roots; threshold = {thr}",
                 sp.Matrix([sp.radsimp(thr - (13 + 2 * sp.sqrt(31)) / 60)]))


def claim_closed_loop_gain_boundary() -> Claim:
    """The exact Fig. 3 boundary; the residuals are the sign facts the proof rests on."""
    gb = stability.gain_boundary()
    lin = stability.closed_loop_linearization()
    w = m * g * l
    # Facts, each as a residual: the damping is beta H + K_V/K_B A A^T; S is affine in
    # K_B K_P along A A^T; S_11 at the boundary and the infeasibility gap are both
    # 5 w^2 / (24 (10 k - w)).
    V_d = idapbc.desired_potential(kinematics.tip_height())
    hess_V_d = stability.at_origin(grad(V_d, q).jacobian(q))
    res = sp.Matrix([
        *(K_B * hess_V_d - lin.stiffness),  # the same S decides whether q_d is a strict min of V_d
        *(lin.damping - (beta * H + K_V / K_B * A * A.T)),
        *(lin.stiffness - (stability.open_loop_stiffness() + (K_B * K_P - k / 2) * A * A.T)),
        gb.first_entry_at_boundary - 5 * w**2 / (24 * (10 * k - w)),
        gb.infeasibility_gap - 5 * w**2 / (24 * (10 * k - w)),
        gb.k_min - w / 10,
    ])
    return Claim("closed_loop_gain_boundary", "(22)-(23), Fig. 3",
                 "linearised closed loop at q_d = 0 is asymptotically stable iff "
                 f"k > m g l/10 and K_P > {sp.sstr(gb.kp_min)} (beta > 0, K_B > 0, K_V >= 0); "
                 "Prop. 2's 'for all K_B' needs K_B K_P large enough; the same S = K_B hess V_d(0), "
                 "so this is also exactly when q_d is a strict minimum of V_d, eq. (8)",
                 "symbolic: S(K_P) > 0 solved exactly (det S affine in K_B K_P)",
                 res.applyfunc(sp.simplify))


# --- 9. baselines ---------------------------------------------------------------------


def claim_fl_collocated_form() -> Claim:
    B, h = generic_inertia_matrix(), generic_height()
    C, G = lagrangian.coriolis_matrix(B), lagrangian.gravity_vector(h)
    form = baselines.collocated_form(B, C, G)
    zdd = H * qdd
    lhs = form.B * zdd + form.bias() - sp.Matrix([tau, 0])
    return _symbolic("fl_collocated_form", "Sec. IV-B-2",
                     "B~ zdd + C~ zd + G~ + K~ z + D~ zd - [tau, 0] = H^-1 (eq. (1) residual)",
                     lhs - H.inv() * lagrangian.equations_of_motion_residual(B, h))


def claim_fl_linearizes_collocated() -> Claim:
    B, h = generic_inertia_matrix(), generic_height()
    form = baselines.collocated_form(B, lagrangian.coriolis_matrix(B), lagrangian.gravity_vector(h))
    law = baselines.feedback_linearization_control(form)
    # B~ zdd + bias = [law, 0] solved for zdd with B~^-1 = adj(B~)/det(B~) (B~ is an inertia,
    # det B~ != 0); sp.solve's Gauss-Jordan on the same system took twice as long
    zdd = hamiltonian.inverse(form.B) * (sp.Matrix([law, 0]) - form.bias())
    v = -baselines.fl_kp * (form.z[0] - (H * q_d)[0]) - baselines.fl_kd * form.zd[0]
    return _symbolic("fl_linearizes_collocated", "Sec. IV-B-2",
                     "with the FL law, z0'' = -varphi_P (z_0 - z_d0) - varphi_D z0'",
                     sp.Matrix([zdd[0] - v]))


def claim_pd_compensates_at_rest() -> Claim:
    """At ``q = q_d``, ``qd = 0`` the PD torque is ``A^L (k H q + G)``: the static balance."""
    G = lagrangian.gravity_vector()
    law = baselines.pd_control(G).xreplace({q_d[0]: q[0], q_d[1]: q[1], qd[0]: 0, qd[1]: 0})
    return _symbolic("pd_compensates_at_rest", "Sec. IV-B-1",
                     "PD torque at rest at the target is A^L (k H q + G(q))",
                     sp.Matrix([law - (baselines.A_left_inverse * (k * H * q + G))[0]]))


ALL_CLAIMS: tuple[Callable[[], Claim], ...] = (
    claim_tip_jacobian_under_integral,
    claim_kinetic_energy_of_tip_mass,
    claim_euler_lagrange_is_eq1,
    claim_euler_lagrange_is_eq1_generic,
    claim_bdot_minus_2c_skew,
    claim_inertia_determinant_sum_of_squares,
    claim_hamiltonian_form_generic,
    claim_hamiltonian_form_sip,
    claim_prop1_kinetic_pde_generic,
    claim_prop1_potential_pde_generic,
    claim_prop1_matching_generic,
    claim_prop1_potential_pde_sip,
    claim_prop1_matching_sip,
    claim_vd_stationary_at_target,
    claim_gamma_is_one_half,
    claim_prop2_control_closed_form,
    claim_prop2_energy_rate,
    claim_prop2_closed_loop_matches_open_loop,
    claim_open_loop_threshold,
    claim_closed_loop_gain_boundary,
    claim_fl_collocated_form,
    claim_fl_linearizes_collocated,
    claim_pd_compensates_at_rest,
)

