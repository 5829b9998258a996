"""The family of models (issue 21): each member's generated files against independent numerics.

Nothing here runs a member's full derivation: the generated ``generated/<model>/`` files are
checked against quantities computed independently in this file (nested ``scipy.integrate``
quadrature of the kinematics, finite differences of the energy), plus small symbolic facts.
"""

from __future__ import annotations

import hashlib
from functools import cache

import casadi as ca
import numpy as np
import pytest
import sympy as sp
from scipy.integrate import quad, quad_vec, solve_ivp

from derive import family, family_codegen, family_proofs, family_quadrature
from sipctl.model import generated
from tests.helpers import ROOT, load_member, member_manifest

NEW = [n for n in family.MEMBERS if n != family.DEFAULT]
PARAMS = np.array([1.3, 0.9, 0.12, 9.81, 0.2, 1.7, np.inf])  # m, l, D, g, beta, k, tau_max


@cache
def functions(name: str) -> dict:
    return load_member(name)


def _states(name: str, count: int, seed: int, scale: float = 1.0) -> list[np.ndarray]:
    mb = family.member(name)
    rng = np.random.default_rng(seed)
    box = np.minimum(np.array(mb.box), 3 * np.pi) * scale
    return [np.r_[rng.uniform(-box, box), rng.uniform(-2, 2, mb.order)] for _ in range(count)]


# --- independent model: nested adaptive quadrature of the kinematics ---------------------------


class Independent:
    """The member's B and energy from its definition, by scipy's adaptive quadrature (issue 21)."""

    def __init__(self, name: str, params: np.ndarray = PARAMS):
        mb = family.member(name)
        self.n, self.tip = mb.order, mb.mass == "tip"
        self.m, self.l, self.D, self.g, self.beta, self.k = params[:6]

    def phi(self, q, s):
        return sum(q[i] * s ** (i + 1) / (i + 1) for i in range(self.n))

    def grad_phi(self, s):
        return np.array([s ** (i + 1) / (i + 1) for i in range(self.n)])

    def jacobian(self, q, s):
        """d(x, y)(s)/dq = l int_0^s a(r) (cos phi, -sin phi) dr, a 2 x n matrix."""
        def f(r):
            return np.outer([np.cos(self.phi(q, r)), -np.sin(self.phi(q, r))], self.grad_phi(r)).ravel()
        return self.l * quad_vec(f, 0.0, s, epsabs=1e-14, epsrel=1e-13)[0].reshape(2, self.n)

    def height(self, q, s):
        return self.l * quad(lambda r: np.cos(self.phi(q, r)), 0.0, s, epsabs=1e-14, epsrel=1e-13,
                             limit=200)[0]

    def density(self, q, s):
        J, a = self.jacobian(q, s), self.grad_phi(s)
        return J.T @ J + self.D**2 / 12 * np.outer(a, a)

    def inertia(self, q):
        if self.tip:
            return self.m * self.density(q, 1.0)
        return self.m * quad_vec(lambda s: self.density(q, s), 0.0, 1.0, epsabs=1e-13, epsrel=1e-12)[0]

    def potential(self, q):
        """U_g + k/2 q^T H q."""
        H = 1.0 / (np.add.outer(np.arange(self.n), np.arange(self.n)) + 1)
        grav = self.height(q, 1.0) if self.tip else quad(lambda s: self.height(q, s), 0.0, 1.0,
                                                          epsabs=1e-14, epsrel=1e-13)[0]
        return self.m * self.g * grav + self.k / 2 * q @ H @ q


def _fd(f, q, h=1e-5):
    """Central differences of f at q, one column per coordinate."""
    cols = []
    for i in range(len(q)):
        e = np.zeros(len(q))
        e[i] = h
        cols.append((np.asarray(f(q + e)) - np.asarray(f(q - e))) / (2 * h))
    return np.stack(cols, axis=-1)


@pytest.mark.parametrize("name", NEW)
def test_generated_B_C_G_match_nested_quadrature_and_finite_differences(name):
    """B against nested adaptive quadrature of J(s)^T J(s); G against finite differences of the
    potential U_g; C qd against the Christoffel symbols of finite differences of B."""
    ind, fns = Independent(name), functions(name)
    n = ind.n
    for x in _states(name, 2, seed=3):
        q, qd = x[:n], x[n:]
        B = ind.inertia(q)
        got_B = np.array(fns["sip_inertia"](q, PARAMS))
        assert np.max(np.abs(got_B - B)) <= 1e-11 * np.max(np.abs(B)), (name, x)
        G = _fd(lambda v: ind.potential(v) - ind.k / 2 * v @ (1.0 / (np.add.outer(
            np.arange(n), np.arange(n)) + 1)) @ v, q)
        got_G = np.array(fns["sip_gravity"](q, PARAMS)).ravel()
        assert np.max(np.abs(got_G - G)) <= 1e-7 * max(1.0, np.max(np.abs(G))), (name, x)
        dB = _fd(ind.inertia, q, h=1e-4)  # dB[i, j, k] = dB_ij / dq_k
        C = 0.5 * (np.einsum("ijk,k->ij", dB, qd) + np.einsum("ikj,k->ij", dB, qd)
                   - np.einsum("jki,k->ij", dB, qd))
        got_Cqd = np.array(fns["sip_coriolis"](x, PARAMS)[1]).ravel()
        assert np.max(np.abs(got_Cqd - C @ qd)) <= 1e-6 * max(1.0, np.max(np.abs(C @ qd))), (name, x)


@pytest.mark.parametrize("name", family.MEMBERS)
def test_inertia_is_symmetric_positive_definite(name):
    fns = functions(name)
    for x in _states(name, 40, seed=5, scale=family.member(name).box[0] / min(family.member(name).box[0],
                                                                               3 * np.pi)):
        B = np.array(fns["sip_inertia"](x[:family.member(name).order], PARAMS))
        assert np.array_equal(B, B.T)
        assert np.min(np.linalg.eigvalsh(B)) > 0, (name, x)


@pytest.mark.parametrize("name", family.MEMBERS)
def test_energy_balance_along_a_simulated_trajectory(name):
    """dH/dt = -qd^T beta H qd + qd^T a(1) tau: the energy's change equals the integrated power
    along 0.2 s of the generated forward dynamics under tau(t) = 0.8 sin(3 t) (DOP853, 1e-11: the
    small cross-section inertia gives a fast mode, about 1e3 rad/s, but an oscillating one, not a
    decaying one, so an implicit method gains nothing: Radau with the generated Jacobian took 2-6
    times as long at the same tolerance)."""
    mb, fns = family.member(name), functions(name)
    n = mb.order
    H = 1.0 / (np.add.outer(np.arange(n), np.arange(n)) + 1)
    a = 1.0 / np.arange(1, n + 1)
    beta = PARAMS[4]
    fd, energy = fns["sip_forward_dynamics"], fns["sip_energy"]
    # the generated expressions of xdot alone (the same SX graph, its values bit for bit): the
    # solver calls the right-hand side thousands of times, and fd's Jacobian output is 2/3 of its work
    xs = fd.sx_in()
    xdot = ca.Function("xdot", xs, [fd.call(xs)[fd.index_out("xdot")]])

    def rhs(t, y):
        x, tau = y[:-1], 0.8 * np.sin(3 * t)
        qd = x[n:]
        power = -beta * qd @ H @ qd + qd @ a * tau
        return np.r_[np.array(xdot(x, tau, PARAMS)).ravel(), power]

    x0 = np.r_[np.linspace(0.6, -0.4, n), np.linspace(-0.5, 0.7, n)]
    sol = solve_ivp(rhs, (0.0, 0.2), np.r_[x0, 0.0], method="DOP853", rtol=1e-11, atol=1e-11,
                    t_eval=np.linspace(0, 0.2, 5))
    assert sol.success
    E = np.array([float(energy(y[:-1], PARAMS)) for y in sol.y.T])
    work = sol.y[-1]
    assert np.ptp(E) > 1e-3  # the energy does change
    assert np.max(np.abs(E - E[0] - work)) < 1e-8 * max(1.0, np.max(np.abs(E))), name


@pytest.mark.parametrize("name", NEW)
def test_hamiltonian_at_p_equal_B_qd_is_the_energy_and_its_gradient_is_qd(name):
    fns, n = functions(name), family.member(name).order
    for x in _states(name, 5, seed=9):
        B = np.array(fns["sip_inertia"](x[:n], PARAMS))
        p = B @ x[n:]
        H, _, dH_dp = (np.array(v).ravel() for v in fns["sip_hamiltonian"](x[:n], p, PARAMS))
        assert H[0] == pytest.approx(float(fns["sip_energy"](x, PARAMS)), rel=1e-10, abs=1e-10)
        np.testing.assert_allclose(dH_dp, x[n:], rtol=1e-8, atol=1e-8)


# --- the default reproduced, constant curvature, the threshold ---------------------------------


def test_affine_tip_member_reproduces_the_default():
    """generated/affine-tip/ (built by the family pipeline) against generated/ (the paper's, the
    default): equal to 1e-14 relative at random states. The forward dynamics is compared outside
    the default's inner box, where both use 72 nodes (inside it the default switches to 28,
    which differ at 1e-14); sip_hamiltonian is not compared: the default's divides by SymPy's
    expanded det B (cancellation at B's condition 1e4), the member's by the Cauchy-Binet sum."""
    fns = functions("affine-tip")
    rng = np.random.default_rng(21)
    inner = generated.manifest()["quadrature"]["integrators_inner_rule"]
    for _ in range(25):
        x = np.r_[rng.uniform(-4 * np.pi, 4 * np.pi), rng.uniform(-8 * np.pi, 8 * np.pi),
                  rng.uniform(-3, 3, 2)]
        outside = np.r_[np.sign(x[0]) * (inner["theta0"] + abs(x[0])), x[1:]]
        for name, args in [("sip_inertia", (x[:2], PARAMS)), ("sip_coriolis", (x, PARAMS)),
                           ("sip_gravity", (x[:2], PARAMS)), ("sip_energy", (x, PARAMS)),
                           ("sip_tip", (x[:2], PARAMS)), ("sip_backbone", (x[:2], PARAMS)),
                           ("sip_static", (outside[:2], 0.7, PARAMS)),
                           ("sip_forward_dynamics", (outside, 0.7, PARAMS))]:
            paper = generated.function(name).call(list(args))  # a member's forward dynamics has a 4th
            for got, want in zip(fns[name].call(list(args))[:len(paper)], paper, strict=True):  # dxdot_dtau
                got, want = np.array(got), np.array(want)
                assert np.max(np.abs(got - want)) <= 1e-14 * max(1.0, np.max(np.abs(want))), (name, x)


def test_constant_curvature_tip_is_the_closed_form():
    """n = 1: tip = l ((1 - cos theta)/theta, sin theta/theta), (0, l) at theta = 0 (symbolic,
    SymPy's own integral; and the generated sip_tip, with theta -> 0 by the series)."""
    th, l = family.configuration(1)[0], sp.Symbol("l", positive=True)
    tip = family.tip_position(1).doit()
    for t_val in (sp.Rational(7, 3), -sp.Rational(1, 5), 5 * sp.pi):
        assert sp.simplify(tip.subs(th, t_val) - l * sp.Matrix([(1 - sp.cos(t_val)) / t_val,
                                                                sp.sin(t_val) / t_val])) == sp.zeros(2, 1)
    assert tip.subs(th, 0) == sp.Matrix([0, l])
    fn = functions("pcc-tip")["sip_tip"]
    for t in (0.0, 1e-9, 1e-4, 0.3, -2.0, 3.0, 40.0, -100.0):
        if abs(t) < 1e-3:  # the series of the closed form
            want = PARAMS[1] * np.array([t / 2 - t**3 / 24, 1 - t**2 / 6 + t**4 / 120])
        else:
            want = PARAMS[1] * np.array([(1 - np.cos(t)) / t, np.sin(t) / t])
        got = np.array(fn([t], PARAMS)[0]).ravel()
        assert np.max(np.abs(got - want)) < 1e-14, t


@pytest.mark.parametrize("name", family.MEMBERS)
def test_open_loop_threshold_decides_the_stability_of_the_vertical(name):
    """Just above k/(m g l) = threshold the potential's Hessian at 0 (the generated static Jacobian)
    is positive definite, just below it is not; the affine-tip one is the paper's eq. (3)."""
    fns, man = functions(name), member_manifest(name)
    thr = man["stability"]["open_loop_threshold_value"]
    assert float(fns["stability_boundary"](PARAMS, [10.0, 25.0, 1.0])[0]) == thr
    if name == family.DEFAULT:
        assert thr == pytest.approx((13 + 2 * np.sqrt(31)) / 60, rel=1e-15)
    n = family.member(name).order
    m, l, g = PARAMS[0], PARAMS[1], PARAMS[3]
    for factor, stable in ((1 + 1e-6, True), (1 - 1e-6, False)):
        p = PARAMS.copy()
        p[5] = factor * thr * m * g * l
        jac = np.array(fns["sip_static"](np.zeros(n), 0.0, p)[1])
        assert (np.min(np.linalg.eigvalsh(jac)) > 0) == stable, (name, factor)


@pytest.mark.parametrize("name", family.MEMBERS)
def test_the_vertical_is_an_equilibrium_and_the_side_ones_are_in_the_report(name):
    fns, n = functions(name), family.member(name).order
    assert np.max(np.abs(np.array(fns["sip_static"](np.zeros(n), 0.0, PARAMS)[0]))) == 0.0
    report = (ROOT / "generated" / name / "derivation_report.md").read_text()
    rows = [r for r in report.splitlines() if r.startswith("| (")]
    assert len(rows) >= 3 and any(r.endswith("| yes |") for r in rows)
    if name == family.DEFAULT:  # docs/model.md: +-[6.1875, -6.8720] at k = 1
        assert "| (6.1875, -6.8720) | yes |" in rows


# --- the quadrature ----------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["affine-uniform", "pcc-tip", "quadratic-tip"])
def test_member_rule_reaches_round_off_at_its_box_corner_and_fewer_nodes_do_not(name):
    mb = family.member(name)
    corner = [tuple(mb.box)]
    assert family_quadrature.max_error(mb, corner, dps=20) <= 5e-15
    fewer = (mb.nodes - 16, mb.outer_nodes - 16) if mb.outer_nodes else (mb.nodes - 24, None)
    assert family_quadrature.max_error(mb, corner, *fewer, dps=20) > 1e-9


def test_double_moment_rule_matches_nested_adaptive_quadrature():
    """The nested rule of the uniform mass and the mpmath reference, against scipy's nested quad."""
    mb = family.member("quadratic-uniform")
    q = (2.1, -4.0, 5.5)
    wanted = [("W", 0, ("cos", 1), ("sin", 3)), ("W", 0, ("cos", 2), ("cos", 2)),
              ("W", 0, ("sin", 1), ("sin", 4))]
    phi = lambda r: q[0] * r + q[1] * r**2 / 2 + q[2] * r**3 / 3  # noqa: E731

    def inner(trig, i, s):
        f = np.cos if trig == "cos" else np.sin
        return quad(lambda r: r**i * f(phi(r)), 0, s, epsabs=1e-15, epsrel=1e-14)[0]

    rule = family_quadrature.rule_atoms(mb, wanted, q)
    ref = family_quadrature.reference_atoms(wanted, q, dps=20)
    for a in wanted:
        want = quad(lambda s, a=a: inner(*a[2], s) * inner(*a[3], s), 0, 1, epsabs=1e-15, epsrel=1e-14)[0]
        assert abs(rule[a] - want) < 1e-13 and abs(float(ref[a]) - want) < 1e-13, a


# --- the generated folders are up to date, and the report's table ------------------------------


@pytest.mark.parametrize("name", family.MEMBERS)
def test_member_folder_is_up_to_date_with_derive(name):
    """Cheap staleness check (a member's derivation takes 4-40 s): the manifest's source hash is
    that of today's derive/ sources it was generated from, and its content hash that of its files.
    test_pcc_tip_regenerates_byte_identical regenerates one member for real."""
    man = member_manifest(name)
    stale = f"generated/{name} is stale: run `make derive`"
    assert man["source_hash"] == family_codegen.source_digest(), stale
    folder = ROOT / "generated" / name
    digest = hashlib.sha256()
    for f in ("sipctl_generated.c", "sipctl_generated.h", "sipctl_generated.casadi"):
        digest.update((folder / f).read_bytes())
    assert digest.hexdigest() == man["content_hash"]
    assert man["model"] == name and man["controller_order"] == ["ida_pbc", "pd", "fl", "none"]


def test_pcc_tip_regenerates_byte_identical(tmp_path):
    mb, man = family.member("pcc-tip"), member_manifest("pcc-tip")
    family_codegen.generate(mb, tmp_path, man["claims"], man["quadrature"], log=lambda *_: None)
    for f in ("manifest.json", "sipctl_generated.c", "sipctl_generated.h", "sipctl_generated.casadi"):
        assert (tmp_path / f).read_bytes() == (ROOT / "generated" / "pcc-tip" / f).read_bytes(), f


def test_report_has_the_claim_by_model_table():
    report = (ROOT / "generated" / "derivation_report.md").read_text()
    assert report.count(family_proofs.FAMILY_MARK) == 1
    table = report.split(family_proofs.FAMILY_MARK)[1]
    header = next(r for r in table.splitlines() if r.startswith("| claim |"))
    assert all(f"`{n}`" in header for n in family.MEMBERS)
    for row in ("open_loop_threshold", "gamma_is_one_half", "pcc_tip_closed_form"):
        assert any(r.startswith(f"| `{row}` |") for r in table.splitlines())
    assert "refuted" not in table and "REFUTED" not in table
    for name in family.MEMBERS:
        assert member_manifest(name)["claims"]["open_loop_threshold"] == "proved"
