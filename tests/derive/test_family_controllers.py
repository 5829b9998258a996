"""The paper's controllers for every member of the family (issue 21 point 1,
derive/family_controllers.py): the generated laws against independent NumPy evaluations, the
closed loops against the plant they drive, the gain boundary against the eigenvalues, and the
claims' table.

Function checks use the members' serialised functions (``tests.helpers.load_member``: no
compile); runs use ``pcc-tip`` and ``quadratic-tip``, whose C the open-loop tests compile too.
"""

from __future__ import annotations

import zlib

import numpy as np
import pytest
import sympy as sp

import sipctl
from derive import family
from derive import family_controllers as fc
from derive import family_proofs as fp
from sipctl.errors import ParameterError
from sipctl.model import generated
from tests.helpers import ROOT, assert_one_line_error, json_of, load_member, member_manifest
from tests.helpers import sipctl as cli

PARAMS = np.array([1.0, 1.0, 0.1, 9.81, 0.1, 1.0, np.inf])  # m, l, D, g, beta, k, tau_max
TIP = ("pcc-tip", "affine-tip", "quadratic-tip")


def _rng(*key) -> np.random.Generator:
    """A generator of its own per test and case (its draws do not depend on which tests ran
    before in this process)."""
    return np.random.default_rng(zlib.crc32(repr(key).encode()))


def _A(n: int) -> np.ndarray:
    return 1.0 / np.arange(1, n + 1)


def _H(n: int) -> np.ndarray:
    i = np.arange(n)
    return 1.0 / (i[:, None] + i[None, :] + 1)


def _states(rng: np.random.Generator, n: int, count: int) -> list[np.ndarray]:
    return [np.r_[rng.uniform(-0.8, 0.8, n), rng.uniform(-0.5, 0.5, n)] + 0.05 for _ in range(count)]


@pytest.mark.parametrize("name", [*TIP, "affine-uniform", "quadratic-uniform"])
def test_the_generated_ida_pbc_is_the_closed_form_with_a_of_1(name):
    """tau = -K_B K_P A^T (q - q_d) + k/2 A^T q - K_V/K_B A^T qd, A = [1, 1/2, ..., 1/n], and its
    generated gradient dtau/dx is that formula's."""
    f = load_member(name)["ctrl_ida_pbc"]
    n = member_manifest(name)["models"][name]["order"]
    A, (K_B, K_P, K_V), rng = _A(n), (10.0, 25.0, 1.0), _rng("ida", name)
    params = PARAMS.copy()
    params[5] = k = 1.7  # not 1: the k/2 A^T q term is told apart from 0.5 A^T q
    for x in _states(rng, n, 3):
        q_d = rng.uniform(-0.2, 0.2, n)
        tau, grad = (np.array(v).ravel() for v in f(x, q_d, params, [K_B, K_P, K_V]))
        q, qd = x[:n], x[n:]
        closed_form = -K_B * K_P * A @ (q - q_d) + k / 2 * A @ q - K_V / K_B * A @ qd
        assert tau[0] == pytest.approx(closed_form, rel=1e-13)
        assert np.allclose(grad, np.r_[(-K_B * K_P + k / 2) * A, -K_V / K_B * A], rtol=1e-13, atol=0)


@pytest.mark.parametrize("ctrl", ["ida_pbc", "pd", "fl"])
def test_the_affine_tip_member_s_controllers_are_the_paper_s(ctrl):
    """n = 2 with the mass at the tip is the paper's model: the family's laws equal the default's
    generated ones (its own derivation, derive/baselines.py, derive/idapbc.py)."""
    mine = load_member("affine-tip")[f"ctrl_{ctrl}"]
    paper = generated.function(f"ctrl_{ctrl}")
    gains = {"ida_pbc": [10.0, 25.0, 1.0], "pd": [3.0, 0.01], "fl": [1.0, 1.0]}[ctrl]
    rng = _rng("paper", ctrl)
    for x in _states(rng, 2, 6):
        q_d = rng.uniform(-0.3, 0.3, 2)
        a = float(mine(x, q_d, PARAMS, gains)[0])
        b = float(paper(x, q_d, PARAMS, gains))
        assert a == pytest.approx(b, rel=1e-9, abs=1e-11), (x, a, b)


@pytest.mark.parametrize(("name", "count"), [("pcc-tip", 3), ("affine-tip", 3), ("quadratic-tip", 3),
                                             ("affine-uniform", 1)])
@pytest.mark.parametrize("ctrl", ["ida_pbc", "pd", "fl"])
def test_a_closed_loop_is_the_plant_driven_by_its_law_with_the_chain_rule(name, count, ctrl):
    """closed_loop_<c> = sip_forward_dynamics(x, ctrl_<c>(x)), and its dxdot/dx agrees with
    Richardson-extrapolated central differences of its xdot (to their truncation error; leaving
    out the chain rule's df/dtau dtau/dx is an error of order 1)."""
    fns = load_member(name)
    n = member_manifest(name)["models"][name]["order"]
    loop, plant, law = fns[f"closed_loop_{ctrl}"], fns["sip_forward_dynamics"], fns[f"ctrl_{ctrl}"]
    gains = {"ida_pbc": [10.0, 25.0, 1.0], "pd": [3.0, 0.01], "fl": [1.0, 1.0]}[ctrl]
    rng = _rng("loop", name, ctrl)
    q_d = rng.uniform(-0.2, 0.2, n)  # not 0: a loop that dropped q_d would differ
    for x in _states(rng, n, count):
        xdot, tau, J = (np.array(v) for v in loop(x, q_d, PARAMS, gains))
        assert tau.item() == float(law(x, q_d, PARAMS, gains)[0])
        assert np.array_equal(xdot.ravel(), np.array(plant(x, tau.item(), PARAMS)[1]).ravel())
        def central(h: float, x: np.ndarray = x) -> np.ndarray:
            return np.column_stack([(np.array(loop(x + h * e, q_d, PARAMS, gains)[0]).ravel()
                                     - np.array(loop(x - h * e, q_d, PARAMS, gains)[0]).ravel()) / (2 * h)
                                    for e in np.eye(2 * n)])

        fd = (4 * central(5e-5) - central(1e-4)) / 3  # Richardson: B is ill-conditioned (quadratic-tip)
        assert np.max(np.abs(fd - J)) < 1e-4 * np.max(np.abs(J)), np.max(np.abs(fd - J))


@pytest.mark.parametrize(("name", "count"), [("pcc-tip", 3), ("affine-tip", 3), ("quadratic-tip", 3),
                                             ("quadratic-uniform", 1)])
def test_fl_makes_the_collocated_coordinate_follow_its_outer_loop(name, count):
    """Under the generated FL law the plant's own acceleration has (H qdd)_0 = v =
    -phi_P A^T (q - q_d) - phi_D A^T qd (Sec. IV-B-2 for n angles; z_0 = (H q)_0 = A^T q)."""
    fns = load_member(name)
    n = member_manifest(name)["models"][name]["order"]
    A, H, (kp, kd), rng = _A(n), _H(n), (2.0, 0.7), _rng("fl", name)
    for x in _states(rng, n, count):
        q_d = rng.uniform(-0.2, 0.2, n)
        tau = float(fns["ctrl_fl"](x, q_d, PARAMS, [kp, kd])[0])
        qdd = np.array(fns["sip_forward_dynamics"](x, tau, PARAMS)[0]).ravel()
        v = -kp * A @ (x[:n] - q_d) - kd * A @ x[n:]
        assert (H @ qdd)[0] == pytest.approx(v, rel=1e-7, abs=1e-7 * np.max(np.abs(H @ qdd)))


@pytest.mark.parametrize("name", TIP)
def test_pd_at_rest_at_its_target_is_the_static_balance(name):
    """At q = q_d, qd = 0 PD's torque is A^L (k H q + G(q)), the member's generated gravity."""
    fns = load_member(name)
    n = member_manifest(name)["models"][name]["order"]
    A, H = _A(n), _H(n)
    for q in _rng("pd", name).uniform(-1.0, 1.0, (3, n)):
        G = np.array(fns["sip_gravity"](q, PARAMS)).ravel()
        tau = float(fns["ctrl_pd"](np.r_[q, np.zeros(n)], q, PARAMS, [3.0, 0.01])[0])
        assert tau == pytest.approx(A @ (PARAMS[5] * H @ q + G) / (A @ A), rel=1e-12, abs=1e-12)


@pytest.mark.parametrize("name", ["pcc-tip", "affine-tip", "affine-uniform", "quadratic-uniform"])
def test_the_closed_loop_boundary_is_where_the_eigenvalues_cross(name):
    """The member's exact boundary (generated stability_boundary, derive/family_controllers.py):
    IDA-PBC's linearisation at q = q_d = 0 (the generated closed-loop Jacobian) is stable 2 %
    above kp_min and unstable 2 % below it, at two stiffnesses."""
    fns = load_member(name)
    n = member_manifest(name)["models"][name]["order"]
    for k in (1.2, 1.6):  # above every member's k_min (affine-tip: m g l / 10)
        params = PARAMS.copy()
        params[5] = k
        _, kp_min, k_min = (float(v) for v in fns["stability_boundary"](params, [10.0, 0.0, 1.0]))
        assert k > k_min and kp_min > 0  # a boundary to cross at these k
        for factor, stable in ((1.02, True), (0.98, False)):
            J = np.array(fns["closed_loop_ida_pbc"](np.zeros(2 * n), np.zeros(n), params,
                                                    [10.0, factor * kp_min, 1.0])[2])
            assert bool(np.max(np.linalg.eigvals(J).real) < 0) is stable, (k, factor)


def test_the_boundary_of_the_affine_tip_member_is_fig_3_s():
    fns = load_member("affine-tip")
    for k in (0.5, 1.0, 2.0):
        params = PARAMS.copy()
        params[5] = k
        mine = [float(v) for v in fns["stability_boundary"](params, [10.0, 25.0, 1.0])]
        paper = [float(v) for v in generated.function("stability_boundary")(params, [10.0, 25.0, 1.0])]
        assert np.allclose(mine, paper, rtol=1e-13, atol=0)


def test_quadratic_tip_has_no_inertia_along_one_direction_at_the_vertical():
    """n = 3 with the mass at the tip: det B(0) = 0 (the tip's height is stationary there), so the
    stability report gives V_d's boundary with a note and no eigenvalues; the generated B agrees."""
    B = np.array(load_member("quadratic-tip")["sip_inertia"](np.zeros(3), PARAMS))
    assert np.linalg.matrix_rank(B, tol=1e-12 * np.linalg.norm(B)) == 2
    assert member_manifest("quadratic-tip")["stability"]["inertia_singular_at_vertical"] is True
    assert member_manifest("quadratic-uniform")["stability"]["inertia_singular_at_vertical"] is False
    report = sipctl.stability(model="quadratic-tip", KP=25)
    assert report["eigenvalues"] is None and "singular at q = 0" in report["note"]
    assert report["closed_loop_stable"] is None and report["vd_strict_minimum"] is True
    assert "no stability claim" in report["formula"]
    text = cli("stability", "--model", "quadratic-tip", "--KP", "25")
    assert text.returncode == 0 and "V_d has a strict minimum at q_d = 0 (no stability claim" in text.stdout


def test_every_claim_of_the_report_has_a_verdict_for_every_member():
    """generated/derivation_report.md's claim x model table: nothing left "not yet derived", and
    the controllers' claims proved for every member they apply to."""
    table = (ROOT / "generated" / "derivation_report.md").read_text().split(fp.FAMILY_MARK)[1]
    assert "not yet derived" not in table and "refuted" not in table.lower()
    for name in family.MEMBERS:
        claims = member_manifest(name)["claims"]
        for key in ("prop2_control_closed_form", "prop2_energy_rate", "prop2_closed_loop_matches_open_loop",
                    "closed_loop_gain_boundary", "fl_linearizes_collocated", "pd_compensates_at_rest"):
            assert claims[key] == "proved", (name, key)
        assert claims["prop1_matching_generic"] == ("proved" if name != "pcc-tip" else fp.FULLY_ACTUATED)


def test_a_wrong_law_is_refuted_by_the_family_s_claims(monkeypatch):
    """Break (21) (K_V instead of K_V/K_B): Proposition 2's claims no longer cancel."""
    mb = family.member("pcc-tip")
    assert fp.claim_prop2_control_closed_form_family(mb).proved
    right = fc.ida_pbc_law

    def wrong(n):
        from derive.symbols import K_B, K_V

        return right(n).subs(K_V / K_B, K_V)

    monkeypatch.setattr(fc, "ida_pbc_law", wrong)
    assert not fp.claim_prop2_control_closed_form_family(mb).proved
    assert not fp.claim_prop2_closed_loop_matches_open_loop_family(mb).proved
    assert not fp.claim_closed_loop_gain_boundary_family(mb).proved


def test_a_wrong_k_threshold_is_refuted_by_the_boundary_claim(monkeypatch):
    """The boundary claim checks its kappa_u (the bound on k/(m g l) where N^T S_0 N > 0): a wrong
    one (1/3 for affine-uniform's 1/20) is refuted."""
    from dataclasses import replace

    mb = family.member("affine-uniform")
    right = fc.gain_boundary("affine-uniform")
    monkeypatch.setattr(fc, "gain_boundary", lambda name: replace(right, kappa_u=sp.Rational(1, 3)))
    assert not fp.claim_closed_loop_gain_boundary_family(mb).proved


def test_a_member_s_controller_on_the_paper_s_model_is_one_parameter_error():
    from sipctl.model.catalogue import controller, model
    from sipctl.params import PhysicalParams
    from sipctl.simulation.runner import simulate

    ctrl = controller("pd", model=model("pcc-tip"))
    with pytest.raises(ParameterError, match="is a member's of the family"):
        simulate(ctrl, PhysicalParams(), (0.1, 0.1), t_final=0.5)


@pytest.mark.parametrize(("ctrl", "extra"), [("ida-pbc", ()), ("pd", ("--pd-kp", "30", "--pd-kd", "3")),
                                             ("fl", ("--fl-kp", "4", "--fl-kd", "4"))])
def test_a_member_s_controllers_bring_pcc_tip_upright_from_the_command_line(ctrl, extra):
    out = json_of(cli("simulate", "--model", "pcc-tip", "--controller", ctrl, "--q0", "0.5", *extra,
                      "--t-final", "auto", "--json"))
    assert out["params"]["model"] == "pcc-tip" and out["params"]["controller"] == ctrl
    assert out["status"] == "ok" and out["reached"] is True and out["final_error"] < 0.05


def test_h_d_never_increases_along_a_member_s_ida_pbc_run():
    """Proposition 2 for n = 1: dH_d/dt <= 0 along the closed loop (the member's generated
    ida_pbc_energy), to the integrator's tolerance, and the run reaches the vertical."""
    traj = sipctl.simulate(model="pcc-tip", controller="ida-pbc", q0=(0.6,), dq0=(0.5,), t_final=6.0,
                           rtol=1e-9, atol=1e-9)
    energy = traj.system.controller("ida-pbc").function("energy")
    args = (traj.q_d, traj.params.vector(), traj.controller.gains.vector())
    H_d = np.array([float(energy(x, *args)) for x in traj.x])
    floor = float(energy(np.zeros(2), *args))  # V_d(q_d), its minimum
    assert H_d[0] - floor > 20 * (H_d[-1] - floor)  # damped, slowly: K_V / K_B = 0.1
    assert np.max(np.diff(H_d)) < 1e-7 * (H_d[0] - floor)


def test_a_member_s_target_that_cannot_be_held_is_refused_with_one_that_can():
    """Issue 22's check for n = 3: k H q_d + G(q_d) must lie along A = [1, 1/2, 1/3]; the nearby
    target it names passes the check."""
    proc = cli("simulate", "--model", "quadratic-tip", "--controller", "pd", "--q0", "0.1", "0.1", "0.1",
               "--qd", "0.4", "0.4", "0.4", "--t-final", "0.1")
    assert_one_line_error(proc, "q_d = [0.4, 0.4, 0.4] cannot be held at rest")
    near = proc.stderr.split("a nearby target that can: [")[1].split("]")[0]
    q_near = [float(v) for v in near.split(",")]
    from sipctl.model.catalogue import model
    from sipctl.model.equilibrium import check_target
    from sipctl.params import PhysicalParams

    check_target(PhysicalParams(), q_near, model("quadratic-tip"))  # does not raise
    with pytest.raises(ParameterError, match="cannot be held at rest"):
        check_target(PhysicalParams(), [0.4, 0.4, 0.4], model("quadratic-tip"))
