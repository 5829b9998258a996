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
from derive.proofs import Claim
from derive.symbols import D, beta, k, l, s, tau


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
                     "det B = m^n sum_S w_S det([J(1); a(1)^T]_S)^2 > 0 (Cauchy-Binet, w = (1, 1, D^2/12))",
                     sp.Matrix([lhs - rhs]))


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


MEMBER_CLAIMS: tuple[Callable[[family.Member], Claim | None], ...] = (
    claim_tip_jacobian_under_integral,
    claim_pcc_tip_closed_form,
    claim_kinetic_energy_of_sections,
    claim_input_is_angle_gradient,
    claim_euler_lagrange_generic,
    claim_bdot_minus_2c_skew,
    claim_hamiltonian_form_generic,
    claim_inertia_determinant_cauchy_binet,
    claim_vertical_is_equilibrium,
    claim_open_loop_threshold,
)

LATER = "not yet derived"
# Every claim of today's report (derive/proofs.py) and what covers it for a member of the family:
# a family claim's name (its verdict), or the reason none does yet.
PAPER_CLAIMS: dict[str, str | dict[int, str]] = {
    "tip_jacobian_under_integral": "tip_jacobian_under_integral",
    "kinetic_energy_of_tip_mass": "kinetic_energy_of_sections",
    "euler_lagrange_is_eq1": "euler_lagrange_is_eq1_generic",
    "euler_lagrange_is_eq1_generic": "euler_lagrange_is_eq1_generic",
    "bdot_minus_2c_skew": "bdot_minus_2c_skew",
    "inertia_determinant_sum_of_squares": "inertia_determinant_sum_of_squares",
    "hamiltonian_form_generic": "hamiltonian_form_generic",
    "hamiltonian_form_sip": "hamiltonian_form_generic",
    "prop1_kinetic_pde_generic": {1: "not applicable (n = 1 is fully actuated: no matching PDE)"},
    "prop1_potential_pde_generic": {1: "not applicable (n = 1 is fully actuated: no matching PDE)"},
    "prop1_matching_generic": {1: "not applicable (n = 1 is fully actuated: no matching PDE)"},
    "prop1_potential_pde_sip": {1: "not applicable (n = 1 is fully actuated: no matching PDE)"},
    "prop1_matching_sip": {1: "not applicable (n = 1 is fully actuated: no matching PDE)"},
    "vd_stationary_at_target": {},
    "gamma_is_one_half": {1: "not applicable (gamma belongs to A = [1, 1/2], n = 2)",
                          3: "not applicable as stated (gamma belongs to A = [1, 1/2]); the n = 3 "
                             "construction is open"},
    "prop2_control_closed_form": {},
    "prop2_energy_rate": {},
    "prop2_closed_loop_matches_open_loop": {},
    "open_loop_threshold": "open_loop_threshold",
    "closed_loop_gain_boundary": {},
    "fl_collocated_form": {},
    "fl_linearizes_collocated": {},
    "pd_compensates_at_rest": {},
}
NEW_CLAIMS = ("pcc_tip_closed_form", "input_is_angle_gradient", "vertical_is_equilibrium")


def run(mb: family.Member) -> list[Claim]:
    """Every family claim that applies to the member."""
    return [c for make in MEMBER_CLAIMS if (c := make(mb)) is not None]


def verdicts(mb: family.Member, claims: list[Claim]) -> dict[str, str]:
    """The member's column of the table: every claim of today's report and the new ones ->
    ``proved`` / ``refuted`` / ``not applicable (why)`` / ``not yet derived``."""
    got = {c.name: ("proved" if c.proved else "refuted") for c in claims}
    out = {}
    for paper, cover in PAPER_CLAIMS.items():
        if isinstance(cover, str):
            out[paper] = got.get(cover, "not applicable (the mass is not at the tip)"
                                 if cover == "inertia_determinant_sum_of_squares" else LATER)
        elif mb.name == family.DEFAULT:
            out[paper] = "proved (derive/proofs.py, the default's report above)"
        else:
            out[paper] = cover.get(mb.order, LATER + " (the controllers: a later slice)")
    for name in NEW_CLAIMS:
        out[name] = got.get(name, "not applicable (n != 1)" if name == "pcc_tip_closed_form" else LATER)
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
             "This slice derives and generates the models (kinematics, B, C, G, the Hamiltonian form, "
             "the open-loop threshold, equilibria); the paper's controllers for the other members are "
             "a later slice (\"not yet derived\").", "",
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
