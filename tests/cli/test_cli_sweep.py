"""``sipctl sweep basin|gains|robustness`` end to end, on small grids."""

import json

import numpy as np
import pytest

from sipctl.sweeps import store
from tests.helpers import assert_one_line_error, json_of, sipctl


def test_sweep_basin_json_out_plot_and_resume(tmp_path):
    out, png = tmp_path / "basin.npz", tmp_path / "basin.png"
    args = ["sweep", "basin", "--controller", "pd", "--grid", "3", "2", "--th0-range", "-1", "1",
            "--th1-range", "-pi/2", "pi/2", "--t-final", "2", "--out", out, "--plot", png, "--json"]
    proc = sipctl(*args)
    summary = json_of(proc)
    assert summary["runs"] == 6 and summary["grid"] == [3, 2]
    assert {"reached", "reached_fraction", "median_time_to_reach_s", "max_peak_torque"} <= set(summary)
    assert png.stat().st_size > 10_000
    assert "runs" in proc.stderr  # the progress bar
    meta, arrays = store.load(out)
    assert np.all(arrays["status"] == 1)
    assert arrays["status"].shape == (3, 2)  # the grid's shape
    arrays["status"].reshape(-1)[3:] = 0  # as if interrupted after three runs
    store.save(out, meta, arrays)
    resumed = json_of(sipctl(*args, "--resume"))
    assert resumed["reached"] == summary["reached"]
    assert json.loads(json.dumps(resumed))["runs"] == 6


def test_sweep_gains_agrees_with_the_exact_boundary():
    summary = json_of(sipctl("sweep", "gains", "--grid", "12", "10", "--k-range", "0.5", "3",
                             "--kp-range", "-5", "30", "--json"))
    assert summary["points"] == 120
    assert summary["disagreements_off_boundary"] == 0
    assert 0 < summary["stable_points"] < 120


def test_sweep_robustness_reports_success_and_distributions():
    summary = json_of(sipctl("sweep", "robustness", "--controller", "pd", "--n", "4", "--spread", "0.2",
                             "--t-final", "2", "--json"))
    assert summary["runs"] == 4
    assert 0.0 <= summary["success_rate"] <= 1.0
    assert set(summary["cost"]) == {"median", "p05", "p95"}


@pytest.mark.parametrize(("args", "fragment"), [
    (["sweep", "basin", "--grid", "0", "3"], "grid"),
    (["sweep", "basin", "--grid", "3", "3", "--out", "/nonexistent/x.npz"], "cannot write"),
    (["sweep", "basin", "--grid", "3", "3", "--out", "x.csv"], ".npz"),
    (["sweep", "robustness", "--spread", "1.5"], "spread"),
    (["sweep", "gains", "--KB", "0"], "K_B"),
    (["sweep", "basin", "--dask", "tcp://127.0.0.1:1", "--grid", "2", "2"], "Dask"),
    (["sweep", "nothing"], "invalid choice"),
])
def test_sweep_bad_input_is_one_line(args, fragment, monkeypatch):
    monkeypatch.setenv("SIPCTL_DASK_TIMEOUT", "1")  # the refused port: 2 s, not the default 20 s
    # a Dask connection in a process of its own: a failed one leaves threads behind
    assert_one_line_error(sipctl(*args, process="--dask" in args), fragment)
