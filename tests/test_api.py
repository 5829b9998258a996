"""The top-level Python API (issue 10): one call per study, the CLI's settings and defaults."""

import json

import casadi as ca
import numpy as np
import pytest

import sipctl
from sipctl.model.catalogue import controller
from tests.helpers import json_of
from tests.helpers import sipctl as run_cli

SCENARIO_NAMES = [s["name"] for s in sipctl.scenarios()]


def cli_json(*args) -> dict:
    return json_of(run_cli(*args, "--json"))  # sipctl.cli.commands, as the script runs it


@pytest.mark.parametrize("args, settings", [
    *[(("--scenario", name), {"scenario": name}) for name in SCENARIO_NAMES],
    (("--k", "2"), {"k": 2}),
    (("--controller", "pd", "--pd-kp", "4", "--q0", "0.3", "-0.2"),
     {"controller": "pd", "gains": {"K_P": 4}, "q0": (0.3, -0.2)}),
])
def test_the_api_and_the_cli_give_the_same_run(args, settings):
    cli = cli_json("simulate", *args, "--t-final", "0.3")
    traj = sipctl.simulate(**settings, t_final=0.3)
    assert traj.parameters() == cli["params"]
    np.testing.assert_array_equal(np.array(cli["final_state"]), traj.x[-1])
    assert traj.to_dict()["rmse"] == cli["rmse"]


def test_scenario_is_the_first_argument_and_keywords_win():
    traj = sipctl.simulate("table1-4", t_final=0.2, gains={"K_P": 2})
    p = traj.parameters()
    assert p["scenario"] == "table1-4" and p["physical"]["k"] == 2.0
    assert p["gains"] == {"K_B": 10.0, "K_P": 2.0, "K_V": 0.1}  # partial gains keep the preset's others


def test_gains_by_name_accept_the_paper_spelling_and_the_flags():
    a = sipctl.simulate(controller="fl", gains={"phi_D": 2}, t_final=0.1).parameters()["gains"]
    b = sipctl.simulate(controller="fl", fl_kd=2, t_final=0.1).parameters()["gains"]
    c = sipctl.simulate(controller="fl", gains={"kd": 2}, t_final=0.1).parameters()["gains"]
    assert a == b == c == {"phi_P": 1.0, "phi_D": 2.0}


@pytest.mark.parametrize("settings, fragment", [
    ({"colour": 3}, "unknown setting 'colour'"),
    ({"controller": "pd", "gains": {"K_B": 3}}, "pd has no gain 'K_B'"),
    ({"controller": "pd", "KP": 3}, "KP is a gain of ida-pbc"),
    ({"gains": {"K_P": 3}, "KP": 4}, "given twice"),
    ({"scenario": "table9"}, "unknown scenario"),
    ({"q0": (1.0,)}, "q0"),
    ({"t_final": "soon"}, "t_final"),  # the Python name (the CLI says t-final: test_cli)
    ({"gains": [1, 2, 3]}, "mapping"),
])
def test_bad_settings_raise_parameter_error_naming_the_python_setting(settings, fragment):
    with pytest.raises(sipctl.ParameterError, match=fragment):
        sipctl.simulate(**settings)


def test_trajectory_is_a_readable_result(tmp_path):
    traj = sipctl.simulate("table1-1", t_final=20)
    assert traj.ok and traj.reached and 0 < traj.settle_time < 20
    assert traj.q.shape == (len(traj.t), 2) and traj.dq.shape == (len(traj.t), 2)
    assert traj.x.shape == (len(traj.t), 4) and traj.tau.shape == traj.t.shape
    assert traj.control_cost > 0 and traj.peak_torque > 0 and traj.rmse.shape == (2,)
    assert len(repr(traj).splitlines()) <= 4
    d = traj.to_dict()
    assert json.loads(json.dumps(d, allow_nan=False)) == d
    npz, side = traj.save(tmp_path / "run.npz")
    with np.load(npz) as z:
        assert json.loads(str(z["params"]))["scenario"] == "table1-1"
        np.testing.assert_array_equal(z["theta1"], traj.q[:, 1])
    fig = traj.plot()
    assert max(ax.get_xlim()[1] for ax in fig.axes) == pytest.approx(20, rel=0.1)  # the whole run drawn


def test_each_study_is_one_call_with_the_cli_defaults():
    eqs = sipctl.equilibria(k=1)
    cli = cli_json("equilibria", "--k", "1")
    assert [list(e.theta) for e in eqs] == [e["theta"] for e in cli["equilibria"]]
    assert sipctl.stability(k=2, KP=1) == cli_json("stability", "--k", "2", "--KP", "1")
    gm = sipctl.sweep_gains(grid=(6, 5))
    assert gm.to_dict() == cli_json("sweep", "gains", "--grid", "6", "5")
    basin = sipctl.sweep_basin(controller="pd", grid=(2, 2), t_final=3)
    assert basin.to_dict() == cli_json("sweep", "basin", "--controller", "pd", "--grid", "2", "2",
                                       "--t-final", "3")
    rob = sipctl.sweep_robustness(controller="fl", n=2, t_final=3)
    assert rob.to_dict() == cli_json("sweep", "robustness", "--controller", "fl", "--n", "2",
                                     "--t-final", "3")


@pytest.mark.parametrize("call, fragment", [
    (lambda: sipctl.equilibria(colour=1), "equilibria: unknown setting 'colour'"),
    (lambda: sipctl.sweep_basin(grid=(2.7, 3)), "grid must be an integer"),
    (lambda: sipctl.sweep_basin(grid=(3,)), "grid must be two integers"),
    (lambda: sipctl.sweep_robustness(seed=-1), "seed"),
    (lambda: sipctl.sweep_basin(t_final="auto"), "not 'auto'"),
    (lambda: sipctl.stability(KB=0), "K_B"),
])
def test_bad_study_settings_raise_parameter_error(call, fragment):
    with pytest.raises(sipctl.ParameterError, match=fragment):
        call()


# --- the API's edges (issue 24, point 5): one ParameterError of one line, saying what was given ----

COLUMN = np.array([[0.1], [0.2]])  # two numbers, but not a pair


def _law(name: str, build, gains=(), defaults=()):
    return sipctl.Law(name, gains, build, defaults=defaults)


def _control_lqr(**kw):
    from sipctl import control

    return control.lqr(**kw)


@pytest.mark.parametrize("call, fragment", [
    (lambda: sipctl.simulate(q0=COLUMN, t_final=0.1), "q0 must be two numbers, got array([[0.1], [0.2]])"),
    (lambda: sipctl.simulate(q_d=COLUMN, t_final=0.1), "qd must be two numbers, got array([[0.1], [0.2]])"),
    (lambda: sipctl.sweep_noise(q0=COLUMN, n=1, t_final=0.1), "q0 must be two numbers"),
    (lambda: sipctl.equilibria(box=COLUMN), "box must be two numbers"),
    (lambda: controller("pd", "35"), "gains must be"),
    (lambda: controller("pd", b"35"), "gains must be"),
    (lambda: sipctl.Law("chars", "KP", lambda *a: 0.0), "gains must be"),
    (lambda: sipctl.Law("chars", ("K",), lambda *a: 0.0, defaults="1"), "defaults must be"),
    (lambda: sipctl.Law("chars", ("K",), 3.0), "build must be a function"),
    (lambda: sipctl.simulate(controller=_law("asks_other_gain", lambda q, dq, q_d, g, m: g["K_X"] * q[0],
                                             ("K",), (1.0,)), t_final=0.1),
     "build asked for gain 'K_X'; its gains: K"),
    (lambda: sipctl.simulate(controller=_law("casadi_mismatch", lambda q, dq, q_d, g, m: q @ dq),
                             t_final=0.1), "law casadi_mismatch: building its torque failed"),
    (lambda: sipctl.simulate(controller=_law("raises_inside", lambda q, dq, q_d, g, m: 1 / 0), t_final=0.1),
     "law raises_inside: building its torque failed (ZeroDivisionError"),
    (lambda: sipctl.simulate(controller=_law("free_symbol", lambda q, dq, q_d, g, m: ca.SX.sym("z") * q[0]),
                             t_final=0.1), "law free_symbol: its torque depends on symbols other than"),
    (lambda: _control_lqr(Q=-np.eye(4)), "positive semidefinite"),
    (lambda: _control_lqr(Q=np.diag([1.0, 1.0, -0.1, 0.1])), "positive semidefinite"),
])
def test_misuse_at_the_api_edge_is_one_parameter_error_of_one_line(call, fragment):
    with pytest.raises(sipctl.ParameterError) as caught:
        call()
    message = str(caught.value)
    assert "\n" not in message and fragment in message, message


def test_a_python_law_that_is_not_finite_at_the_start_diverges_there():
    """Non-finite torque from a callable at t = 0 is a run that diverged at 0, as it is later."""
    for integrator in ("scipy-radau", "scipy-bdf", "scipy-lsoda"):
        run = sipctl.simulate(controller=lambda t, x: float("nan"), integrator=integrator, t_final=1)
        assert run.status == "diverged" and run.message.startswith("diverged at t = 0 s"), run.message
        assert len(run.t) == 1
        later = sipctl.simulate(controller=lambda t, x: float("inf") if t > 0.25 else 0.0,
                                integrator=integrator, t_final=1)
        assert later.status == "diverged" and 0.2 < later.t[-1] <= 0.25 + 1e-12, later.message
        assert "the law gave tau = inf" in later.message


@pytest.mark.parametrize("name", ["x.txt", "x", "x.npz.tmp"])
def test_a_sweep_file_must_end_in_npz_as_on_the_command_line(tmp_path, name):
    out = tmp_path / name
    with pytest.raises(sipctl.errors.OutputError, match="must end in .npz"):
        sipctl.sweep_basin(grid=(2, 1), t_final=0.1, out=out)
    code = run_cli("sweep", "basin", "--grid", "2", "1", "--t-final", "0.1", "--out", out)
    assert code.returncode == 2 and "must end in .npz" in code.stderr
    assert not out.exists()
