"""The command line, end to end, as a user runs it.

``sipctl(...)`` (:mod:`tests.helpers`) runs the CLI in this process, or with ``process=True``
as ``python -m sipctl`` in a subprocess.

Covers each command, the ``--json`` keys, ``--q0 pi/4 -pi/4``, config-file precedence,
outputs, and each error of issue 4 (one line on stderr, exit code 2, no traceback), and a
failing simulation (exit code 3, message with the time, outputs kept).
"""

import json
import math

import numpy as np
import pytest

from sipctl.io import read_trajectory
from tests.helpers import assert_one_line_error, json_of, sipctl


def test_simulate_json_has_the_issue_keys_and_resolved_params():
    out = json_of(sipctl("simulate", "--scenario", "table1-1", "--t-final", "2", "--json", process=True))
    for key in ("final_state", "rmse", "control_cost", "peak_torque", "wall_time_s", "integrator",
                "params", "status", "message"):
        assert key in out
    assert len(out["final_state"]) == 4 and len(out["rmse"]) == 2 and out["status"] == "ok"
    p = out["params"]
    assert p["scenario"] == "table1-1" and p["controller"] == "ida-pbc" and p["t_final"] == 2.0
    assert p["gains"] == {"K_B": 10.0, "K_P": 25.0, "K_V": 1.0} and p["q_d"] == [0.0, 0.0]
    assert p["physical"] == {"m": 1.0, "l": 1.0, "D": 0.1, "g": 9.81, "beta": 0.1, "k": 1.0, "tau_max": None}
    assert p["q0"] == pytest.approx([math.pi / 4, -math.pi / 4])


def test_q0_with_a_leading_minus_is_a_value():
    out = json_of(sipctl("simulate", "--q0", "pi/4", "-pi/4", "--t-final", "0.1", "--json"))
    assert out["params"]["q0"] == pytest.approx([math.pi / 4, -math.pi / 4])
    out = json_of(sipctl("simulate", "--q0", "-2*pi", "-6*pi", "--KP", "-pi", "--KB", "1.5e1",
                         "--t-final", "0.1", "--json"))
    assert out["params"]["q0"] == pytest.approx([-2 * math.pi, -6 * math.pi])
    assert out["params"]["gains"]["K_P"] == pytest.approx(-math.pi) and out["params"]["gains"]["K_B"] == 15


def test_each_controller_and_its_gain_flags():
    pd = json_of(sipctl("simulate", "--controller", "pd", "--pd-kp", "4", "--t-final", "0.1", "--json"))
    assert pd["params"]["gains"] == {"K_P": 4.0, "K_D": 0.01}
    fl = json_of(sipctl("simulate", "--scenario", "fig5-fl", "--fl-kd", "2", "--t-final", "0.1", "--json"))
    assert fl["params"]["gains"] == {"phi_P": 1.0, "phi_D": 2.0}
    assert fl["params"]["q0"][0] == pytest.approx(-6.1875, abs=1e-3)
    k2 = json_of(sipctl("simulate", "--k", "2", "--t-final", "0.1", "--json"))
    assert k2["params"]["gains"] == {"K_B": 10.0, "K_P": 1.0, "K_V": 0.1}  # Table I, k = 2
    none = json_of(sipctl("simulate", "--controller", "none", "--t-final", "0.1", "--json"))
    assert none["peak_torque"] == 0.0


def test_config_file_is_read_and_flags_win(tmp_path):
    cfg = tmp_path / "run.toml"
    cfg.write_text('scenario = "table1-4"\nq0 = ["pi/8", "-pi/8"]\nt-final = 0.2\nKP = 2\n'
                   'integrator = "scipy-radau"\n')
    out = json_of(sipctl("simulate", "--config", cfg, "--json"))
    p = out["params"]
    assert p["scenario"] == "table1-4" and p["physical"]["k"] == 2.0  # from the scenario
    assert p["q0"] == pytest.approx([math.pi / 8, -math.pi / 8])  # file > scenario
    assert p["gains"]["K_P"] == 2.0
    assert p["t_final"] == 0.2 and out["integrator"] == "scipy-radau"
    out = json_of(sipctl("simulate", "--config", cfg, "--KP", "3", "--t-final", "0.1", "--json"))
    assert out["params"]["gains"]["K_P"] == 3.0 and out["params"]["t_final"] == 0.1  # flags > file
    bad = tmp_path / "bad.toml"
    bad.write_text("colour = 3\n")
    assert_one_line_error(sipctl("simulate", "--config", bad), "unknown setting 'colour'")
    bad.write_text("m = [\n")
    assert_one_line_error(sipctl("simulate", "--config", bad), "not valid TOML")
    assert_one_line_error(sipctl("simulate", "--config", tmp_path / "none.toml"), "does not exist")


def test_simulate_writes_every_output(tmp_path):
    files = [tmp_path / n for n in ("t.csv", "t.png", "s.png", "a.gif")]
    proc = sipctl("simulate", "--t-final", "1", "--out", files[0], "--plot", files[1], "--shape", files[2],
                  "--animate", files[3], "--size", "160")  # the smallest frames: each is drawn
    assert proc.returncode == 0, proc.stderr
    for f in [*files, tmp_path / "t.params.json"]:
        assert f.stat().st_size > 0
    table = read_trajectory(files[0])
    assert table.shape == (101, 6) and table[0, 1] == pytest.approx(math.pi / 4)
    assert files[1].read_bytes()[:4] == b"\x89PNG" and files[3].read_bytes()[:3] == b"GIF"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.gif", "s.png", "t.csv", "t.params.json", "t.png"]
    proc = sipctl("simulate", "--t-final", "0.5", "--out", tmp_path / "t.npz")
    assert read_trajectory(tmp_path / "t.npz").shape == (51, 6)


@pytest.mark.parametrize("args, fragment", [
    (["simulate", "--scenario", "table9"], "unknown scenario 'table9'"),
    (["simulate", "--controller", "lqr"], "unknown controller 'lqr'"),
    (["simulate", "--integrator", "euler"], "unknown integrator 'euler'"),
    (["simulate", "--m", "abc"], "m: "),
    (["simulate", "--k", "inf"], "k: "),
    (["simulate", "--beta", "nan"], "beta: "),
    (["simulate", "--q0", "nan", "0"], "q0: "),
    (["simulate", "--q0", "pi/4"], "q0 must be two numbers"),
    (["simulate", "--KP", "1e999"], "KP must be finite"),
    (["simulate", "--m", "0"], "m must be > 0"),
    (["simulate", "--l", "-1"], "l must be > 0"),
    (["simulate", "--D", "-0.1"], "D must be > 0"),
    (["simulate", "--KB", "0"], "K_B"),
    (["simulate", "--KB", "-10"], "K_B"),
    (["simulate", "--t-final", "0"], "t-final must be > 0"),
    (["simulate", "--t-final", "-pi"], "t-final must be > 0"),
    (["simulate", "--out", "/nonexistent-dir/traj.csv"], "does not exist"),
    (["simulate", "--out", "/tmp"], "is a directory"),
    (["simulate", "--out", "traj.txt"], "must end in .csv or .npz"),
    (["simulate", "--plot", "/nonexistent-dir/p.png"], "does not exist"),
    (["simulate", "--q0", "__import__('os')", "0"], "q0: "),
    (["simulate", "--colour", "red"], "unrecognized arguments"),
    (["equilibria", "--k", "x"], "k: "),
    (["equilibria", "--plot", "/nonexistent-dir/f.png"], "does not exist"),
    (["stability", "--KB", "0"], "K_B"),
    (["stability", "--m", "-1"], "m must be > 0"),
    (["reproduce", "--out", "/dev/null/x"], "cannot"),
    (["reproduce", "--t-final", "0"], "t-final must be > 0"),
    (["reproduce", "--study", "most"], "invalid choice"),
    (["frobnicate"], "invalid choice"),
])
def test_bad_input_is_one_line_and_exit_2(args, fragment):
    assert_one_line_error(sipctl(*args), fragment)


def test_failed_simulation_says_when_and_why_and_keeps_what_was_computed(tmp_path):
    # RK4 at h = 1e-4 with K_V = 1e5 is far outside its stability region: it blows up at once.
    proc = sipctl("simulate", "--integrator", "rk4", "--KV", "1e5", "--t-final", "1", "--out",
                  tmp_path / "d.csv", "--json", process=True)
    assert proc.returncode == 3
    out = json.loads(proc.stdout)
    assert out["status"] == "diverged" and "t = " in out["message"]
    assert "diverged at t = 0.0001 s" in proc.stderr and "Traceback" not in proc.stderr  # its first step
    assert read_trajectory(tmp_path / "d.csv").shape[0] >= 1
    assert json.loads((tmp_path / "d.params.json").read_text())["status"] == "diverged"


def test_scenarios_lists_every_preset():
    out = json_of(sipctl("scenarios", "--json"))
    names = [s["name"] for s in out["scenarios"]]
    assert names == [f"table1-{i}" for i in range(1, 7)] + ["fig5-ida", "fig5-pd", "fig5-fl"]
    t2 = out["scenarios"][1]
    assert t2["q0"] == pytest.approx([-6.1875, 6.8720], abs=1e-3)
    assert t2["gains"] == {"K_B": 10.0, "K_P": 25.0, "K_V": 1.0}
    text = sipctl("scenarios")
    assert text.returncode == 0 and "table1-6" in text.stdout and "fig5-fl" in text.stdout


def test_equilibria_json():
    out = json_of(sipctl("equilibria", "--k", "1", "--json"))
    eqs = out["equilibria"]
    assert [e["stable"] for e in eqs] == [True, False, True]
    np.testing.assert_allclose(eqs[0]["theta"], [-6.1875, 6.8720], atol=1e-3)
    assert out["box"]["theta0"][1] >= 4 * math.pi - 1e-12
    out = json_of(sipctl("equilibria", "--k", "5", "--tau", "0", "--json"))
    assert len(out["equilibria"]) == 1 and out["equilibria"][0]["stable"]


def test_stability_json():
    out = json_of(sipctl("stability", "--k", "1", "--KB", "10", "--json"))
    assert out["open_loop_threshold"] == pytest.approx((13 + 2 * math.sqrt(31)) / 60)
    assert out["kp_min"] == pytest.approx(10.8292, abs=1e-3)
    assert "K_P >" in out["formula"]
    out = json_of(sipctl("stability", "--k", "0.5", "--KB", "10", "--KP", "25", "--json"))
    assert out["kp_min"] is None and out["closed_loop_stable"] is False


@pytest.mark.slow
def test_analysis_plots(tmp_path):
    proc = sipctl("equilibria", "--plot", tmp_path / "fig2.png")
    assert proc.returncode == 0, proc.stderr
    assert "Newton iterations" in proc.stderr and "\r" not in proc.stderr  # progress, plain in a log
    proc = sipctl("stability", "--plot", tmp_path / "fig3.png")
    assert proc.returncode == 0, proc.stderr


@pytest.mark.slow
@pytest.mark.xdist_group("reproduce")  # its run (tests/conftest.py) is the report test's too
def test_reproduce(reproduced):  # apart from the plots above: two xdist workers run them at once
    proc, res = reproduced  # sipctl reproduce --out RES --t-final 2 --study none
    assert proc.returncode == 0, proc.stderr
    assert "[9/9] fig5-fl" in proc.stderr and "done in" in proc.stderr  # progress
    for name in ("fig2.png", "fig3.png", "fig4.png", "fig5.png", "report.md", "data/table1-6.csv"):
        assert (res / name).stat().st_size > 0
    report = (res / "report.md").read_text()
    for text in ("1.0989", "7.4893", "6.7094", "Horizon", "2 s", "Sampling", "Solver", "radau",
                 "| controller | reached q_d | settling time [s] |", "Not every run settles"):
        assert text in report
    assert "Sec. IV-C study" not in report and "Horizon study" not in report  # --study none
    assert not [p for p in res.rglob("*") if ".tmp" in p.name]
    # issue 22, point 12: the summary first, a deviation beside each of the paper's numbers, the
    # figures' statements measured, the one-time set-up apart from the runs' wall times
    assert report.index("## Summary") < report.index("## How these numbers were computed")
    summary = report[report.index("## Summary"):report.index("## How these numbers")]
    assert "Sec. IV-C (Fig. 5" in summary and "IDA-PBC +380 % / " in summary  # 2 s: far from the paper
    assert "0 of 6 IDA-PBC swing-ups reach" in summary and "1 undecided" in summary
    assert "| RMSE theta0 (paper) | deviation |" in report and "| 1.0989 | +380 % |" in report
    assert "## Figs. 2-5 against the paper's text" in report and "| Fig. 3 | a softer robot" in report
    assert "of which the one-time set-up" in report and "wall time of the run [s]" in report


def test_presets_carry_their_horizon_and_a_plain_run_settles_by_itself():
    """Issue 22, point 1: the README's first command said "reached": false (the default 10 s
    horizon; the run settles at 32.8 s). Presets run to their 60 s, `scenarios` shows it, a run
    without a scenario defaults to auto, and settling times are on the sample grid."""
    from sipctl.simulation.contract import output_grid

    r = json_of(sipctl("simulate", "--scenario", "table1-2", "--json"))
    assert r["reached"] and r["t_end"] == 60.0 and 32 < r["settle_time_s"] < 34
    assert json_of(sipctl("simulate", "--scenario", "table1-2", "--t-final", "5", "--json"))["t_end"] == 5.0
    listed = sipctl("scenarios")
    assert "horizon" in listed.stdout and "60 s" in listed.stdout
    assert all(s["t_final"] == 60.0 for s in json_of(sipctl("scenarios", "--json"))["scenarios"])
    plain = json_of(sipctl("simulate", "--q0", "0.3", "-0.2", "--json"))
    assert plain["params"]["t_final"] == "auto" and plain["reached"]
    assert plain["stats"]["stopped"] == "certified"  # issue 23: ended where it provably stays settled
    held = json_of(sipctl("simulate", "--q0", "0.3", "-0.2", "--no-early-stop", "--json"))  # issue 23
    assert held["stats"]["stopped"] == "held" and held["settle_time_s"] == plain["settle_time_s"]
    assert plain["t_end"] < held["t_end"] and held["params"]["early_stop"] is False
    assert repr(float(output_grid(40.0, 0.01)[3341])) == "33.41"  # not 33.410000000000004
