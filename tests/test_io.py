"""Output files (sipctl.io): formats, the parameters alongside, and atomic replacement."""

import json
import os

import numpy as np
import pytest

from sipctl import io
from sipctl.settings import run


@pytest.fixture(scope="module")
def short_run():
    return run({"scenario": "table1-1", "t_final": 0.5})


@pytest.mark.parametrize("suffix", [".csv", ".npz"])
def test_trajectory_files_round_trip_with_parameters_alongside(tmp_path, short_run, suffix):
    spec, traj = short_run
    path, side = io.write_trajectory(tmp_path / f"traj{suffix}", traj, spec.to_dict())
    table = io.read_trajectory(path)
    np.testing.assert_array_equal(table, io.trajectory_table(traj))
    assert side == tmp_path / "traj.params.json"
    meta = json.loads(side.read_text())
    assert meta["scenario"] == "table1-1" and meta["gains"] == {"K_B": 10.0, "K_P": 25.0, "K_V": 1.0}
    if suffix == ".csv":
        assert path.read_text().splitlines()[0] == "t,theta0,theta1,dtheta0,dtheta1,tau"
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([path.name, side.name])


def test_a_failing_write_leaves_the_old_file_and_no_temporary(tmp_path):
    target = tmp_path / "out.csv"
    target.write_text("old contents\n")

    def crash(tmp):
        tmp.write_text("half a fi")
        raise RuntimeError("simulated crash while writing")

    with pytest.raises(RuntimeError):
        io.atomic_write(target, crash)
    assert target.read_text() == "old contents\n"
    assert os.listdir(tmp_path) == ["out.csv"]


def test_atomic_write_replaces_in_one_step(tmp_path, monkeypatch):
    target = tmp_path / "a.json"
    seen = []
    real_replace = os.replace

    def spy(src, dst):
        seen.append((os.path.dirname(src), os.path.exists(dst)))
        real_replace(src, dst)

    monkeypatch.setattr(io.os, "replace", spy)
    io.write_json(target, {"x": 1})
    assert json.loads(target.read_text()) == {"x": 1}
    assert seen == [(str(tmp_path), False)]  # written next to the target, then moved


@pytest.mark.parametrize("name, message", [("missing/x.csv", "does not exist"), ("x.txt", "must end in"),
                                           (".", "directory")])
def test_unwritable_paths_are_refused_before_work(tmp_path, name, message):
    with pytest.raises(io.OutputError, match=message):
        io.check_writable(tmp_path / name, io.TRAJECTORY_SUFFIXES)
