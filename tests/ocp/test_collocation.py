"""``sipctl optimal`` (issue 20): the optimal swing-up, checked against an independently written
plant, against the controllers, and on a finer mesh."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import sipctl
from sipctl.model import generated, linear
from sipctl.model.catalogue import model
from sipctl.params import PhysicalParams
from sipctl.simulation.runner import simulate
from tests.helpers import assert_one_line_error, json_of
from tests.helpers import sipctl as cli

P = PhysicalParams()
START = (np.pi / 4, -np.pi / 4)


SWING = pytest.mark.xdist_group("collocation-swing")  # the tests of the one swing-up, on one worker


@pytest.fixture(scope="module")
def swing():
    return sipctl.optimal(q0=START, t_final=3.0, intervals=12)


@SWING
def test_the_held_torques_reach_q_d_on_an_independent_plant(swing):
    """SciPy's LSODA on the generated right-hand side (the 72-node rule, the C library), the
    torque held on each interval: the end is within the stated tolerance of q_d at rest."""
    assert swing.success and swing.verify["reaches"] and swing.verify["end_error"] < 1e-5
    fwd = generated.load(model().function_name("forward_dynamics"), "c")
    pv = P.vector()
    x = np.r_[START, 0.0, 0.0]
    for k, tau in enumerate(swing.u):
        sol = solve_ivp(lambda _t, y, tau=tau: np.array(fwd(y, tau, pv)[1]).ravel(),
                        (swing.t[k], swing.t[k + 1]), x, method="LSODA", rtol=1e-12, atol=1e-12)
        x = sol.y[:, -1]
    assert np.max(np.abs(x)) < swing.verify["tolerance"]


@SWING
def test_the_optimum_spends_less_than_every_controller_that_reaches(swing):
    """The effort of the optimum against each controller's int tau^2 dt over the same 3 s from
    the same start, where it settles within 0.05 rad by then (here LQR: 1.64 against 1.29)."""
    reached = 0
    others = [sipctl.model.catalogue.controller(c) for c in ("ida-pbc", "pd", "fl")]
    for ctrl in (linear.lqr_controller(P), *others):
        tr = simulate(ctrl, P, START, t_final=3.0, dt_out=0.001)
        if tr.reached:
            reached += 1
            assert swing.effort < np.trapezoid(tr.tau**2, tr.t)
    assert reached >= 1
    assert swing.mesh["relative_change"] < 0.04  # 12 -> 24 intervals: 2.8 % here


def test_a_torque_limit_bounds_the_optimum():
    res = sipctl.optimal(q0=START, t_final=3.0, intervals=5, tau_max=1.5, refine=False)
    assert res.success and res.verify["reaches"]
    assert np.max(np.abs(res.u)) <= 1.5 + 1e-7 and np.max(np.abs(res.u)) > 1.4  # it is active


def test_optimal_on_the_command_line(tmp_path):
    out = tmp_path / "opt.csv"
    r = json_of(cli("optimal", "--q0", "pi/4", "-pi/4", "--t-final", "2", "--intervals", "4", "--no-refine",
                    "--out", out, "--json"))
    assert r["status"] == "Solve_Succeeded" and r["control_interpolation"] == "zoh"
    assert r["objective"] == pytest.approx(r["effort"]) and r["verify"]["reaches"]
    table = sipctl.io.read_trajectory(out)
    assert table.shape == (5, 6)
    head = out.read_text().splitlines()[0]
    assert head == "t,theta0,theta1,dtheta0,dtheta1,tau"
    for args, words in ((["--intervals", "1"], "--intervals"), (["--t-final", "-1"], "--t-final"),
                        (["--objective", "time"], "--tau-max"), (["--q0", "20.5", "0"], "--q0"),
                        (["--q-max", "100", "1"], "--q-max")):
        assert_one_line_error(cli("optimal", *args), words)


def test_a_replay_that_does_not_end_is_reported_not_a_crash(monkeypatch, tmp_path):
    """A verification run that did not complete left inf in the result: --json and --out failed
    with an internal error (JSON has no inf). It reads null now, and the run exits 3."""
    from sipctl.ocp import collocation

    real = collocation.replay

    def broken(params, x0, t, u, q_d, **kw):
        nodes, times, states = real(params, x0, t, u, q_d, **kw)
        nodes[-1] = np.nan
        return nodes, times, states

    monkeypatch.setattr(collocation, "replay", broken)
    r = cli("optimal", "--q0", "0.3", "-0.3", "--t-final", "1", "--intervals", "4", "--no-refine",
            "--out", tmp_path / "o.csv", "--json")
    assert r.returncode == 3, r.stderr
    out = json_of(type(r)(r.args, 0, r.stdout, r.stderr))
    assert out["verify"]["end_error"] is None and out["verify"]["reaches"] is False
    assert out["verify"]["intervals_not_completed"] == list(range(4))
    assert (tmp_path / "o.params.json").is_file()


def test_too_few_intervals_and_the_iterations_counted():
    with pytest.raises(sipctl.ParameterError, match="intervals must be an integer >= 4"):
        sipctl.optimal(q0=START, t_final=1.0, intervals=3)
    res = sipctl.optimal(q0=(0.3, -0.3), t_final=1.0, intervals=4, refine=False, shooting=False)
    assert 0 <= res.iterations < 3000


def test_one_problem_per_size_and_thread_solves_each_start_as_a_fresh_build(monkeypatch):
    """The collocation NLP of one size is built once per thread and solved again with the start,
    the target and the torque limit as its parameters: the second problem's optimum is the one
    a fresh build finds, another thread builds its own (CasADi's solvers shared between threads
    crash the process), and a thread keeps only so many."""
    import threading

    from sipctl.ocp import collocation

    def solve(q0, q_d, tau_max):
        return sipctl.optimal(q0=q0, q_d=q_d, tau_max=tau_max, t_final=1.5, intervals=5, refine=False,
                              shooting=False)

    second = ((0.4, -0.2), (0.03021683864, -0.05996890607), 1.2)  # a target that can be held
    monkeypatch.setattr(collocation, "_LOCAL", threading.local())
    first = solve((0.3, -0.3), (0.0, 0.0), 1.5)
    reused = solve(*second)
    mine = collocation._LOCAL.problems
    assert len(mine) == 1 and first.success and reused.success
    assert abs(first.effort - reused.effort) > 1e-3 and np.max(np.abs(reused.u)) > 1.19  # its limit active
    monkeypatch.setattr(collocation, "_LOCAL", threading.local())
    fresh = solve(*second)
    np.testing.assert_allclose(reused.u, fresh.u, rtol=0, atol=1e-9)
    np.testing.assert_allclose(reused.x, fresh.x, rtol=0, atol=1e-9)
    assert reused.effort == pytest.approx(fresh.effort, rel=1e-10)
    theirs = {}

    def work():
        theirs["res"] = solve(*second)
        theirs["problems"] = collocation._LOCAL.problems

    monkeypatch.setattr(collocation, "_LOCAL", threading.local())
    collocation._LOCAL.problems = mine
    t = threading.Thread(target=work)
    t.start()
    t.join()
    assert theirs["problems"] is not mine and len(mine) == 1
    assert set(theirs["problems"]) == set(mine)  # the same size, a problem of its own
    assert next(iter(theirs["problems"].values())) is not next(iter(mine.values()))
    np.testing.assert_allclose(theirs["res"].u, fresh.u, rtol=0, atol=1e-9)
    # a thread keeps at most PROBLEM_STEPS_PER_THREAD steps (the NLP at 100 intervals of 4 steps
    # holds about 1 GB): the least recently used problem is freed before a new one is built
    monkeypatch.setattr(collocation, "PROBLEM_STEPS_PER_THREAD", 10)  # 5 and 6 intervals: not both
    sipctl.optimal(q0=(0.3, -0.3), t_final=1.5, intervals=6, refine=False, shooting=False)
    assert [key[3] for key in collocation._LOCAL.problems] == [6]
