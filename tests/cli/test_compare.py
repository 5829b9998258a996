"""``sipctl compare`` (issue 22, point 8): several runs or controllers side by side, from run
files and from scenario specs, as Fig. 5 compares three controllers; typed as a user types it."""

import json

import numpy as np
import pytest

import sipctl
from sipctl import plots
from tests.helpers import assert_one_line_error, json_of
from tests.helpers import sipctl as cli


@pytest.fixture(scope="module")
def saved(tmp_path_factory):
    """``sipctl simulate --scenario table1-1 --t-final 20 --out a.npz``: a run file to compare."""
    folder = tmp_path_factory.mktemp("runs")
    proc = cli("-q", "simulate", "--scenario", "table1-1", "--t-final", "20", "--out", folder / "a.npz")
    assert proc.returncode == 0, proc.stderr
    return folder


def test_compare_fig5s_three_controllers_gives_what_simulate_reports():
    out = json_of(cli("compare", "fig5-ida", "fig5-pd", "fig5-fl", "--json"))
    rows = out["runs"]
    assert [r["label"] for r in rows] == ["fig5-ida", "fig5-pd", "fig5-fl"]
    assert [r["controller"] for r in rows] == ["ida-pbc", "pd", "fl"]
    for row in rows:
        alone = json_of(cli("simulate", "--scenario", row["label"], "--json"))
        for key in ("reached", "settle_time_s", "rmse", "control_cost", "peak_torque", "t_end"):
            assert row[key] == alone[key], key
        assert row["effort"] > 0 and row["t_end"] == 60.0
    assert rows[0]["settle_time_s"] == pytest.approx(32.8, abs=0.1)  # Fig. 5's IDA-PBC, the slowest


def test_compare_a_run_file_with_another_controller_prints_a_table_and_draws(saved):
    proc = cli("compare", saved / "a.npz", "table1-1:pd", "--t-final", "20", "--plot", saved / "cmp.png",
               cwd=saved)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert lines[0].split()[:4] == ["run", "controller", "k", "settled"]
    assert lines[1].split()[:2] == ["a", "ida-pbc"] and lines[2].split()[:2] == ["table1-1:pd", "pd"]
    assert "effort = int tau^2 dt" in proc.stdout and "wrote" in proc.stdout
    assert (saved / "cmp.png").stat().st_size > 10_000
    again = json_of(cli("simulate", "--scenario", "table1-1", "--t-final", "20", "--json"))
    assert f"{again['settle_time_s']:.4g}" in lines[1]  # the file gives what the run gave


def test_plots_compare_overlays_every_run_with_its_table(saved):
    traj = sipctl.simulate("table1-1", controller="fl", t_final=20)
    fig = plots.compare([saved / "a.npz", "table1-1:pd", traj], t_final=20)
    fig.canvas.draw()
    signal_axes = [ax for ax in fig.axes if ax.get_lines()]
    assert len(signal_axes) == 6  # theta0, theta1, tau; the first 0.2 s and the whole runs
    for ax in signal_axes:
        assert len([ln for ln in ax.get_lines() if len(ln.get_xdata()) > 2]) == 3  # one line per run
    tables = [t for ax in fig.axes for t in ax.tables]
    assert len(tables) == 1
    cells = {(r, c): cell.get_text().get_text() for (r, c), cell in tables[0].get_celld().items()}
    assert [cells[(i, 0)] for i in (1, 2, 3)] == ["a", "table1-1:pd", "fl"]
    comparison = sipctl.compare(["table1-1:pd", "table1-1:pd"], t_final=5)
    assert comparison.labels == ["table1-1:pd", "table1-1:pd #2"]
    assert np.isfinite(comparison.rows()[0]["effort"])


@pytest.mark.parametrize("run, fragment", [
    ("missing.npz", "cannot read run missing.npz: no such file"),
    ("table9-9", "scenario of table1-1"),
    ("table1-2:zz", "unknown controller 'zz'"),
    ("bad.csv", "cannot load bad.csv"),
])
def test_compare_refuses_what_it_cannot_read_in_one_line(tmp_path, run, fragment):
    (tmp_path / "bad.csv").write_text("not a run\n")
    (tmp_path / "bad.params.json").write_text(json.dumps({"data_file": "other.csv"}))
    proc = cli("compare", "fig5-pd", run, cwd=tmp_path)
    assert_one_line_error(proc, fragment)
    assert not proc.stdout


def test_compare_help_explains_the_runs_with_an_example():
    proc = cli("compare", "--help")
    assert proc.returncode == 0
    assert "SCENARIO:CONTROLLER" in proc.stdout and "table1-2:pd" in proc.stdout
    assert "sipctl compare fig5-ida fig5-pd fig5-fl --plot" in proc.stdout
    assert "run.params.json" in proc.stdout
