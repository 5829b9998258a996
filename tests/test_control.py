"""sipctl.control: the generated model as python-control systems (issue 10)."""

import numpy as np
import pytest

import sipctl
from sipctl.model.equilibrium import find_equilibria
from sipctl.model.stability import stability_report
from sipctl.params import PhysicalParams

# python-control takes about 2 s to import: in the one worker that runs these tests (their xdist
# group), when they run, not in every worker while it collects.
pytestmark = pytest.mark.xdist_group("python-control")
ct = sc = None


@pytest.fixture(autouse=True, scope="module")
def _python_control():
    global ct, sc
    ct, sc = pytest.importorskip("control"), pytest.importorskip("sipctl.control")


def test_input_output_response_of_the_closed_loop_agrees_with_simulate_on_table1_test1():
    traj = sipctl.simulate("table1-1", t_final=5.0, rtol=1e-10, atol=1e-10)  # 5 s, the paper's gains
    resp = ct.input_output_response(sc.closed_loop("ida-pbc", {"K_B": 10, "K_P": 25, "K_V": 1}), traj.t,
                                    0.0, traj.x[0], solve_ivp_method="Radau",
                                    solve_ivp_kwargs={"rtol": 1e-10, "atol": 1e-10})
    assert np.max(np.abs(resp.states.T - traj.x)) < 1e-5
    assert np.max(np.abs(resp.outputs[4] - traj.tau)) < 1e-5 * max(1.0, traj.peak_torque)
    assert resp.output_labels[:5] == ["theta0", "theta1", "dtheta0", "dtheta1", "tau"]


def test_the_plant_has_named_signals_and_rests_at_an_equilibrium():
    sys = sc.plant(PhysicalParams())
    assert sys.input_labels == ["tau"] and sys.state_labels == ["theta0", "theta1", "dtheta0", "dtheta1"]
    assert sys.output_labels[-2:] == ["tip_x", "tip_y"]
    eq = [e for e in find_equilibria(PhysicalParams()) if e.stable]
    x_eq = np.r_[eq[0].theta, 0.0, 0.0]
    np.testing.assert_allclose(sys.updfcn(0.0, x_eq, [0.0], None), 0.0, atol=1e-9)
    tip = sys.outfcn(0.0, np.zeros(4), [0.0], None)[-2:]
    np.testing.assert_allclose(tip, [0.0, 1.0], atol=1e-14)  # upright: the tip at (0, l)


@pytest.mark.parametrize("factor, stable", [(0.999, False), (1.001, True)])
def test_upright_eigenvalues_of_the_linearisation_follow_eq_3(factor, stable):
    p = PhysicalParams()
    threshold = stability_report(p, K_B=10.0)["open_loop_threshold"] * p.l * p.g * p.m  # eq. (3), on k
    lin = sc.linearize(PhysicalParams(k=factor * threshold))
    assert isinstance(lin, ct.StateSpace) and lin.input_labels == ["tau"]
    assert (np.max(lin.poles().real) < 0) == stable


def test_linearisation_is_the_jacobian_of_the_generated_dynamics():
    p = PhysicalParams(k=2)
    q, dq, tau = (0.4, -1.1), (0.3, 0.2), 1.5
    lin = sc.linearize(p, q=q, dq=dq, tau=tau)
    x = np.r_[q, dq]
    f = sc.plant(p).updfcn
    for j in range(4):  # central differences agree with the exact Jacobian
        e = np.zeros(4)
        e[j] = 1e-6
        fd = (f(0, x + e, [tau], None) - f(0, x - e, [tau], None)) / 2e-6
        np.testing.assert_allclose(lin.A[:, j], fd, rtol=1e-5, atol=1e-5)
    fd_tau = (f(0, x, [tau + 1e-6], None) - f(0, x, [tau - 1e-6], None)) / 2e-6
    np.testing.assert_allclose(lin.B[:, 0], fd_tau, rtol=1e-6, atol=1e-8)


def test_an_lqr_design_runs_on_the_nonlinear_plant_in_generated_code():
    p = PhysicalParams(k=1)
    gains = sc.lqr(p)
    lin = sc.linearize(p)
    K = np.array(gains["K"])[None, :]
    assert np.max(np.linalg.eigvals(lin.A - lin.B @ K).real) < 0  # the design is stabilising
    traj = sipctl.simulate("table1-1", controller="state-feedback", gains=gains, t_final=20)
    assert traj.ok and traj.reached and traj.controller.name == "state_feedback"
    x = traj.x[5]
    np.testing.assert_allclose(traj.tau[5], -K[0] @ x, rtol=1e-12)  # tau = tau_ff - K (x - x_d)
    assert traj.stats["attempts"] > 0  # the generated Radau IIA driver, not SciPy


def test_state_feedback_with_zero_gain_holds_its_feed_forward_torque():
    traj = sipctl.simulate(controller="state-feedback", tau_ff=0.7, t_final=1.0)
    np.testing.assert_array_equal(traj.tau, 0.7)
    flags = sipctl.simulate(controller="state-feedback", K="0 0 0 0", gains={"tau_ff": 0.7}, t_final=1.0)
    np.testing.assert_array_equal(flags.x, traj.x)
    with pytest.raises(sipctl.ParameterError, match="4 numbers"):
        sipctl.simulate(controller="state-feedback", gains={"K": [1, 2]})


def test_the_lqr_gain_is_python_controls_on_the_same_linearisation():
    """sipctl.model.linear.lqr (SciPy's Riccati solver, no python-control) against control.lqr."""
    import control as ct

    from sipctl.model import linear

    for p, Q, R in ((PhysicalParams(k=1), None, 1.0), (PhysicalParams(k=2), np.diag([5, 1, 1, 0.5]), 0.3)):
        lin = sc.linearize(p)
        K, _, _ = ct.lqr(lin.A, lin.B, np.diag([1, 1, 0.1, 0.1]) if Q is None else Q, [[R]])
        np.testing.assert_allclose(linear.lqr(p, Q, R)["K"], np.ravel(K), rtol=1e-9)
    with pytest.raises(sipctl.ParameterError, match="R must be one positive"):
        linear.lqr(R=0.0)
    with pytest.raises(sipctl.ParameterError, match="symmetric"):
        linear.lqr(Q=np.ones((4, 3)))


def test_lqr_sampled_at_200_hz_is_unstable_and_at_1_khz_stable():
    """The README's reason for LQR failing at 200 Hz: the zero-order-hold discretisation of the
    linearised loop has spectral radius 3.71 at 200 Hz, 2.17 at 500 Hz, 0.997 at 1 kHz."""
    from scipy.signal import cont2discrete

    from sipctl.model import linear

    A, B = linear.jacobians(PhysicalParams())
    K = np.array(linear.lqr()["K"])[None, :]
    radius = {}
    for rate in (200, 500, 1000):
        Ad, Bd, *_ = cont2discrete((A, B, np.eye(4), np.zeros((4, 1))), 1 / rate, "zoh")
        radius[rate] = np.max(np.abs(np.linalg.eigvals(Ad - Bd @ K)))
    assert radius[200] == pytest.approx(3.71, abs=0.01) and radius[500] == pytest.approx(2.17, abs=0.01)
    assert 0.99 < radius[1000] < 1


def test_response_settles_the_stiff_loop_as_sipctl_does():
    """python-control's defaults (RK45, rtol 1e-3) end Table I test 2's 10 s 0.033 rad from
    sipctl's run (issue 22, point 10); sipctl.control.response passes Radau at 1e-8."""
    import control as ct

    from sipctl.model.equilibrium import side_equilibrium

    P = PhysicalParams()
    sys = sc.closed_loop("ida-pbc", params=P)
    T = np.linspace(0, 10, 501)
    x0 = np.r_[side_equilibrium(P), 0.0, 0.0]
    ref = sipctl.simulate("table1-2", t_final=10, rtol=1e-10, atol=1e-10).x[-1]
    assert np.max(np.abs(sc.response(sys, T, x0).states[:, -1] - ref)) < 1e-8
    default = ct.input_output_response(sys, T, np.zeros((2, len(T))), x0)
    assert np.max(np.abs(default.states[:, -1] - ref)) > 1e-2  # why response() exists


def test_a_member_of_the_family_as_python_control_systems():
    """``model_name=`` (issue 21): pcc-tip's plant and its own IDA-PBC closed loop, with one angle,
    driven by python-control with the stiff settings, end where sipctl.simulate ends."""
    loop = sc.closed_loop("ida-pbc", params=PhysicalParams(), model_name="pcc-tip")
    assert loop.ninputs == 1 and loop.state_labels == ["theta0", "dtheta0"]
    traj = sipctl.simulate(model="pcc-tip", controller="ida-pbc", q0=(0.4,), t_final=1.0, rtol=1e-10,
                           atol=1e-10)
    resp = sc.response(loop, traj.t, [0.4, 0.0], U=np.zeros((1, len(traj.t))))
    assert np.max(np.abs(resp.states.T - traj.x)) < 1e-6
    assert np.allclose(resp.outputs[2], traj.tau, rtol=1e-5, atol=1e-5)  # tau, the third output
    open_loop = sc.plant(model_name="quadratic-tip")
    assert open_loop.nstates == 6 and open_loop.input_labels == ["tau"]
