"""NMPC as a controller (issue 20, point 4): it settles Table I test 1, keeps the actuator's limit,
records its solve times, and a failed solve is a stated fallback, not a crash."""

import numpy as np
import pytest

import sipctl
from sipctl.ocp import nmpc
from sipctl.params import PhysicalParams
from sipctl.simulation.runner import simulate
from tests.helpers import assert_one_line_error, json_of
from tests.helpers import sipctl as cli

START = (np.pi / 4, -np.pi / 4)


@pytest.fixture(scope="module")
def run():
    return sipctl.simulate(controller="nmpc", q0=START, t_final=4.0)


def test_nmpc_settles_table1_test1_and_times_every_solve(run):
    assert run.status == "ok" and run.reached and run.settle_time < 3.0
    s = run.stats["nmpc"]
    times = s["solve_time_s"]
    assert times["solves"] == run.stats["control_updates"] + 1 == 401  # 100 Hz over 4 s, and t = 4
    assert 0 < times["median"] <= times["p99"] <= times["max"] and times["period"] == 0.01
    assert s["failures"] == 0 and not run.warnings
    assert run.to_dict()["nmpc_solve_time_s"] == times
    assert run.parameters()["control_rate"] == nmpc.RATE


def test_the_first_input_is_the_open_loop_optimum_of_its_problem():
    """The first sample, solved to convergence, applies the first torque of the optimal control
    problem as IPOPT solves it on the same NLP (an independent solver)."""
    import casadi as ca

    from sipctl.ocp.nmpc import NMPCRun, NMPCSettings

    s = NMPCSettings()
    r = NMPCRun(s, np.zeros(2), PhysicalParams(), 100.0)
    x0 = np.r_[START, 0.0, 0.0]
    tau = r(x0)
    first = nmpc._problem(s)[0]
    fg = first.oracle()  # the NLP (x, p) -> (f, g) the SQP solves
    ipopt = ca.nlpsol("check", "ipopt", fg, {"print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes",
                                            "ipopt.tol": 1e-10})
    sol = ipopt(x0=np.tile(x0, first.size1_in(0) // 4 + 1)[:first.size1_in(0)], p=np.r_[x0, r.params],
                lbx=r.lbx, ubx=r.ubx, lbg=0, ubg=0)
    assert ipopt.stats()["success"]
    lo = r.layout["U"][0]
    assert tau == pytest.approx(float(sol["x"][lo]), abs=1e-6)


def test_the_actuator_limit_bounds_every_torque():
    tr = simulate(nmpc.NMPC(), PhysicalParams(tau_max=1.5), START, t_final=1.0)
    assert tr.status == "ok" and np.max(np.abs(tr.tau)) <= 1.5 + 1e-12
    assert np.max(np.abs(tr.tau)) > 1.4  # the limit is active


def test_a_failed_solve_applies_the_stated_fallback(monkeypatch):
    """Every solve after the first made to fail (a CasADi error, then a NaN): the run completes
    with the LQR law of the terminal cost's design at those samples, counted and warned."""
    calls = {"n": 0}
    real = nmpc.NMPCRun.__call__

    def flaky(self, x):
        calls["n"] += 1
        if calls["n"] in (5, 6):
            saved = self.first, self.each

            class Broken:
                def __call__(self, **_kw):
                    raise RuntimeError("qrqp: the QP failed\nNaN detected")

                def stats(self):
                    return {}
            self.first = self.each = Broken()
            try:
                return real(self, x)
            finally:
                self.first, self.each = saved
        return real(self, x)

    monkeypatch.setattr(nmpc.NMPCRun, "__call__", flaky)
    tr = simulate(nmpc.NMPC(), PhysicalParams(), START, t_final=0.2)
    s = tr.stats["nmpc"]
    assert tr.status == "ok" and s["failures"] == 2
    assert s["first_failure"]["t"] == pytest.approx(0.04) and "NaN detected" in s["first_failure"]["status"]
    assert any("failed at 2 of 21 samples" in w and "LQR" in w for w in tr.warnings)
    run = nmpc.NMPCRun(nmpc.NMPCSettings(), np.zeros(2), PhysicalParams(), 100.0)
    x4 = tr.x[4]
    assert tr.tau[4] == pytest.approx(-float(run.K.ravel() @ x4), rel=1e-9)  # tau_d = 0 at the upright


def test_settings_are_checked_before_a_run():
    for bad, name in (({"nmpc_horizon": -1}, "nmpc_horizon"), ({"nmpc_intervals": 0}, "nmpc_intervals"),
                      ({"nmpc_q": "1 2 3"}, "nmpc_q"), ({"nmpc_r": 0}, "nmpc_r")):
        with pytest.raises(sipctl.ParameterError, match=name):
            sipctl.simulate(controller="nmpc", t_final=0.1, **bad)
    with pytest.raises(sipctl.ParameterError, match="give controller nmpc"):
        sipctl.simulate(controller="pd", nmpc_horizon=0.5, t_final=0.1)
    with pytest.raises(sipctl.ParameterError, match="control_rate"):
        sipctl.simulate(controller="nmpc", integrator="rk4", t_final=0.1)


def test_nmpc_on_the_command_line_and_back(tmp_path):
    out = tmp_path / "n.csv"
    r = json_of(cli("simulate", "--controller", "nmpc", "--nmpc-horizon", "0.5", "--nmpc-intervals", "5",
                    "--nmpc-q", "10", "10", "1", "1", "--t-final", "0.5", "--control-rate", "50",
                    "--out", out, "--json"))
    assert r["status"] == "ok" and r["nmpc_solve_time_s"]["solves"] == 26
    assert r["params"]["gains"]["horizon"] == 0.5 and r["params"]["control_rate"] == 50
    png = tmp_path / "n.png"
    assert cli("simulate", "--scenario", "table1-1", "--controller", "nmpc", "--t-final", "0.2", "--plot",
               png, "-q").returncode == 0 and png.stat().st_size > 10_000  # titled by its problem
    back = sipctl.Trajectory.load(out)
    assert back.controller.label == "nmpc" and back.controller.settings.intervals == 5
    assert_one_line_error(cli("simulate", "--controller", "pd", "--nmpc-r", "2"), "nmpc")
    assert_one_line_error(cli("simulate", "--controller", "nmpc", "--nmpc-iterations", "0"), "nmpc")
    assert "nmpc" in cli("simulate", "--help").stdout


def test_nmpc_in_the_sampled_studies_and_refused_by_the_batches():
    """The noise study runs NMPC like any controller (one sampled run per draw); the torque
    budget's batches run generated laws and refuse it in one line."""
    res = sipctl.sweep_noise(controllers=["nmpc"], q0=START, n=1, t_final=3.0, control_rate=100,
                             noise_std="0.001 0.001")
    assert res.meta["controllers"] == ["nmpc"] and bool(res.reached[0, 0])
    with pytest.raises(sipctl.ParameterError, match="sweep delay and sweep noise run it"):
        sipctl.sweep_budget(controllers=["nmpc"], grid=(2, 2))


def test_the_warm_start_moves_by_the_periods_since_the_last_solution():
    """The shift lands on whole intervals exactly (100 intervals of 10 ms at 100 Hz: a float
    truncation kept intervals 6, 9, 58 unshifted), and after failed solves it moves the last good
    solution on by every period since."""
    from sipctl.ocp.nmpc import NMPCRun, NMPCSettings

    r = NMPCRun(NMPCSettings(intervals=100), np.zeros(2), PhysicalParams(), 100.0)
    lo, hi = r.layout["U"]
    r.w = np.zeros(r.layout["Z"][1])
    U = np.arange(100, dtype=float)
    r.w[lo:hi] = U
    for age in (1, 3):
        r.age = age
        np.testing.assert_array_equal(r._shifted()[lo:hi], np.r_[U[age:], np.full(age, U[-1])])


def test_solvers_are_not_shared_between_threads():
    """Two threads, each with its own run of the same NMPC: CasADi's solvers shared between
    them crashed the process (a double free, or a segfault); each thread builds its own."""
    from tests.helpers import python

    code = """
import threading, numpy as np
from sipctl.ocp import nmpc
from sipctl.ocp.nmpc import NMPCRun, NMPCSettings
from sipctl.params import PhysicalParams
nmpc._problem(NMPCSettings())  # built first, in this thread: a shared cache handed it to every thread
out = {}
def work(i):
    r = NMPCRun(NMPCSettings(), np.zeros(2), PhysicalParams(), 100.0)
    out[i] = [r(np.array([0.3, -0.3, 0.0, 0.0]) * (1 - j / 80)) for j in range(40)]
ts = [threading.Thread(target=work, args=(i,)) for i in range(2)]
[t.start() for t in ts]; [t.join() for t in ts]
assert out[0] == out[1], "threads disagree"
print("ok")
"""
    proc = python(code, timeout=240)
    assert proc.returncode == 0 and proc.stdout.strip() == "ok", proc.stderr[-2000:]


def test_the_effort_of_a_held_torque_is_exact(run):
    """A sampled run's torque is held between instants: its int tau^2 dt is the sum of tau_k^2
    times the period (the trapezoid on the samples was 2.4 % low here)."""
    held = run.tau[:-1]
    assert run.effort == pytest.approx(float(np.sum(held**2) * 0.01), rel=1e-12)
    assert run.control_cost == pytest.approx(abs(float(np.sum(held) * 0.01)), rel=1e-12)


def test_nmpc_takes_no_gains_and_its_name_is_reserved():
    with pytest.raises(sipctl.ParameterError, match="nmpc takes no gains"):
        sipctl.simulate(controller="nmpc", KP=3, t_final=0.1)
    assert_one_line_error(cli("simulate", "--controller", "nmpc", "--pd-kp", "3"), "no gains")
    with pytest.raises(sipctl.ParameterError, match="built-in"):
        sipctl.Law("nmpc", ("K",), lambda q, dq, q_d, g, model: -g["K"] * q[0])
    with pytest.raises(sipctl.ParameterError, match="nmpc_iterations"):
        sipctl.NMPCSettings(solver="ipopt", iterations=3)
    with pytest.raises(sipctl.ParameterError, match="nmpc_solver"):
        sipctl.NMPCSettings(solver=["sqp"])
    # a scenario's gains belong to its controller: the scenario's start with NMPC runs
    tr = sipctl.simulate("table1-1", controller="nmpc", t_final=0.05)
    assert tr.status == "ok" and tr.controller.label == "nmpc"
