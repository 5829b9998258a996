"""``--model NAME`` on the command line as a user types it (issue 21 point 4): a member's open loop,
its equilibria and its open-loop threshold; what a member cannot run yet is one line, exit 2."""

from __future__ import annotations

import pytest

from tests.helpers import assert_one_line_error, json_of, member_manifest, sipctl


def test_stability_of_a_member_reports_its_open_loop_threshold():
    out = json_of(sipctl("stability", "--model", "quadratic-tip", "--json"))
    manifest = member_manifest("quadratic-tip")
    assert out["open_loop_threshold"] == manifest["stability"]["open_loop_threshold_value"]
    assert out["model"] == "quadratic-tip" and out["open_loop_stable"] is False  # k = 1: 0.102 < 0.405
    text = sipctl("stability", "--model", "pcc-tip", "--k", "4")
    assert text.returncode == 0 and "threshold 0.333333: stable" in text.stdout


def test_simulate_a_member_s_open_loop_with_n_angles(tmp_path):
    out = json_of(sipctl("simulate", "--model", "quadratic-tip", "--q0", "0.1", "-0.2", "pi/60", "--t-final",
                         "0.2", "--json", "--out", tmp_path / "run.npz"))
    assert out["params"]["model"] == "quadratic-tip" and out["params"]["controller"] == "none"
    assert out["integrator"] == "scipy-radau" and len(out["final_state"]) == 6 and len(out["rmse"]) == 3
    assert (tmp_path / "run.params.json").is_file()
    one = json_of(sipctl("simulate", "--model", "pcc-tip", "--q0", "-0.3", "--t-final", "0.1", "--json"))
    assert one["params"]["q0"] == [-0.3] and one["params"]["q_d"] == [0.0]


def test_equilibria_of_a_member():
    out = json_of(sipctl("equilibria", "--model", "pcc-tip", "--json"))
    assert [round(e["theta"][0], 4) for e in out["equilibria"]] == [-3.1352, 0.0, 3.1352]
    assert out["model"] == "pcc-tip" and list(out["box"]) == ["theta0"]


@pytest.mark.parametrize(("args", "fragment"), [
    (("simulate", "--model", "pcc-tip", "--q0", "0.1", "0.2"), "--q0 must be 1 number for model pcc-tip"),
    (("simulate", "--model", "quadratic-tip", "--q0", "0.1", "-0.2"), "--q0 must be 3 numbers"),
    (("simulate", "--model", "pcc-tip", "--q0", "0.1", "--dq0", "0", "0"), "--dq0 must be 1 number"),
    (("simulate", "--model", "nope", "--q0", "0.1"), "unknown --model 'nope'; choose from affine-tip"),
    (("simulate", "--model", "pcc-tip", "--q0", "0.1", "--controller", "state-feedback"),
     "'state-feedback' is not derived for --model pcc-tip; its controllers: ida-pbc, pd, fl, none"),
    (("simulate", "--model", "pcc-tip", "--q0", "0.1", "--integrator", "radau"),
     "--integrator radau is the generated driver of the default model (affine-tip) only; --model pcc-tip"),
    (("simulate", "--model", "pcc-tip"), "give --q0, its 1 angle (theta0)"),
    (("stability", "--model", "pcc-tip", "--plot", "f.png"), "--plot draws Fig. 3, the paper's model's"),
    (("simulate", "--model", "pcc-tip", "--q0", "0.1", "--scenario", "table1-2"),
     "--scenario table1-2 is a preset of the paper's model (affine-tip), not of --model pcc-tip"),
    (("stability", "--model", "nope"), "unknown --model 'nope'"),
    (("equilibria", "--model", "quadratic-tip", "--box", "1", "2"), "--box must be 3 numbers"),
])
def test_what_a_member_cannot_run_is_one_line_and_exit_2(args, fragment):
    assert_one_line_error(sipctl(*args), fragment)
