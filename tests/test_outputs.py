"""Outputs are really atomic and go only where a file belongs (issue 9): no device, FIFO,
socket or folder is replaced, symbolic links are followed on purpose, the umask is kept,
sweep saves use unique temporary files and a lock, a trajectory and its parameters are
written as a pair, and every output is validated before the run."""

import contextlib
import json
import os
import socket
import stat
import subprocess
import threading
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from sipctl import io
from sipctl.settings import run
from sipctl.sweeps import store
from tests.helpers import assert_one_line_error, sipctl


@pytest.fixture(scope="module")
def traj():
    return run({"controller": "pd", "t_final": 1.0})[1]


def shortened(traj, n: int):
    return replace(traj, t=traj.t[:n], x=traj.x[:n], tau=traj.tau[:n])


@pytest.fixture
def tiny_disk(tmp_path):
    """A 64 kB tmpfs: a disk that fills up."""
    disk = tmp_path / "disk"
    disk.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(disk)],
                      capture_output=True).returncode != 0:
        pytest.skip("cannot mount a tmpfs here (needs root)")
    yield disk
    subprocess.run(["umount", str(disk)], capture_output=True)


def fill(disk: Path, leave: int) -> None:
    """Fill ``disk`` so that only ``leave`` bytes (whole pages) stay free."""
    st = os.statvfs(disk)
    free = st.f_bavail * st.f_frsize
    (disk / "filler").write_bytes(b"\0" * max(0, free - leave))


def pages(n_bytes: int) -> int:
    return -(-n_bytes // 4096) * 4096


# --- only regular files are replaced ----------------------------------------------------------


def _fifo(path: Path):
    os.mkfifo(path)
    return contextlib.nullcontext()


def _socket(path: Path):
    s = socket.socket(socket.AF_UNIX)
    s.bind(str(path))
    return contextlib.closing(s)


def _device(path: Path):
    if os.geteuid() != 0:
        pytest.skip("creating a device node needs root")
    os.mknod(path, stat.S_IFCHR | 0o666, os.makedev(1, 7))  # what /dev/full is
    return contextlib.nullcontext()


def _folder(path: Path):
    path.mkdir()
    return contextlib.nullcontext()


@pytest.mark.parametrize("make", [_fifo, _socket, _device, _folder],
                         ids=["fifo", "socket", "device", "folder"])
def test_only_regular_files_are_replaced(tmp_path, make):
    path = tmp_path / "out.png"
    with make(path):
        before = path.lstat().st_mode
        with pytest.raises(io.OutputError, match="(?i)not a regular file|is a directory"):
            io.check_writable(path)
        with pytest.raises(io.OutputError, match="(?i)not a regular file|is a directory"):
            io.write_text(path, "would replace it\n")
        assert path.lstat().st_mode == before
        assert [p.name for p in tmp_path.iterdir()] == ["out.png"]  # no temporary left


def test_plot_onto_a_device_node_is_refused_and_the_node_stays(tmp_path):
    node = tmp_path / "full.png"
    with _device(node):
        assert_one_line_error(sipctl("simulate", "--t-final", "0.1", "--plot", node), "not a regular file")
        assert stat.S_ISCHR(node.lstat().st_mode)


def test_a_symlink_is_followed_and_stays_a_link(tmp_path):
    (tmp_path / "real").mkdir()
    target = tmp_path / "real" / "fig.svg"
    target.write_text("old\n")
    link = tmp_path / "fig.svg"
    link.symlink_to(target)
    io.write_text(link, "new\n")
    assert link.is_symlink() and target.read_text() == "new\n"
    dangling = tmp_path / "new.svg"
    dangling.symlink_to(tmp_path / "real" / "created.svg")
    io.write_text(dangling, "created\n")
    assert dangling.is_symlink() and (tmp_path / "real" / "created.svg").read_text() == "created\n"


def test_new_files_follow_the_umask_and_replaced_files_keep_their_mode(tmp_path):
    old = os.umask(0o077)
    try:
        io.write_text(tmp_path / "private.json", "{}\n")
    finally:
        os.umask(old)
    assert stat.S_IMODE((tmp_path / "private.json").stat().st_mode) == 0o600
    kept = tmp_path / "kept.json"
    kept.write_text("{}\n")
    kept.chmod(0o640)
    io.write_text(kept, "[]\n")
    assert stat.S_IMODE(kept.stat().st_mode) == 0o640 and kept.read_text() == "[]\n"


# --- sweep files ------------------------------------------------------------------------------

META = {"sweep": "basin", "grid": [2, 2]}


def arrays(n: int = 4, fill_value: float = 0.0) -> dict:
    return {"status": np.ones(n, dtype=np.int8), "final_error": np.full(n, fill_value)}


def test_a_sweep_save_does_not_follow_a_planted_link(tmp_path):
    victim = tmp_path / "victim.txt"
    victim.write_text("precious\n")
    out = tmp_path / "b.npz"
    (tmp_path / "b.npz.partial.npz").symlink_to(victim)  # the old fixed temporary name
    store.save(out, META, arrays())
    assert victim.read_text() == "precious\n"
    assert store.load(out)[0] == META


def test_two_writers_of_one_sweep_file_never_collide_and_a_reader_never_sees_half_a_file(tmp_path):
    out = tmp_path / "b.npz"
    store.save(out, META, arrays())
    errors, stop = [], threading.Event()

    def writer(value: float) -> None:
        try:
            for _ in range(40):
                store.save(out, META, arrays(2000, value))
        except Exception as err:  # noqa: BLE001 - recorded for the assertion
            errors.append(err)

    def reader() -> None:
        while not stop.is_set():
            try:
                store.load(out)
            except Exception as err:  # noqa: BLE001
                errors.append(err)

    threads = [threading.Thread(target=writer, args=(v,)) for v in (1.0, 2.0)]
    watcher = threading.Thread(target=reader)
    for t in [*threads, watcher]:
        t.start()
    for t in threads:
        t.join()
    stop.set()
    watcher.join()
    assert errors == []
    assert sorted(p.name for p in tmp_path.iterdir()) == ["b.npz"]


def test_a_full_disk_keeps_the_previous_sweep_file_and_leaves_no_temporary(tiny_disk):
    out = tiny_disk / "b.npz"
    store.save(out, META, arrays())
    with pytest.raises(OSError, match="No space left"):
        store.save(out, META, arrays(20_000, 1.0))  # 160 kB on a 64 kB disk
    assert sorted(p.name for p in tiny_disk.iterdir()) == ["b.npz"]
    np.testing.assert_array_equal(store.load(out)[1]["final_error"], np.zeros((2, 2)))  # the grid's shape


def test_a_second_sweep_on_the_same_out_fails_at_once_with_one_line(tmp_path):
    out = tmp_path / "basin.npz"
    with io.exclusive(out, what="running a sweep into"):  # as a sweep in another process holds it
        proc = sipctl("sweep", "basin", "--controller", "pd", "--grid", "2", "1", "--t-final", "0.1",
                      "--out", out, process=True)
    assert_one_line_error(proc, "another sipctl process")
    assert not out.exists()
    proc = sipctl("sweep", "basin", "--controller", "pd", "--grid", "2", "1", "--t-final", "0.1",
                  "--out", out)
    assert proc.returncode == 0, proc.stderr  # the lock is free again
    assert sorted(p.name for p in tmp_path.iterdir()) == ["basin.npz"]  # no lock file left behind


# --- a trajectory and its parameters ----------------------------------------------------------


def test_a_full_disk_between_the_two_files_leaves_the_old_pair(tiny_disk, traj, tmp_path):
    big = {"note": "x" * 9000}  # the parameters need three pages, the old data frees one
    path = tiny_disk / "traj.csv"
    io.write_trajectory(path, shortened(traj, 3), {**big, "run": "old"})
    old = (path.read_bytes(), io.params_path(path).read_bytes())
    io.write_trajectory(tmp_path / "probe.csv", traj, {**big, "run": "new"})
    fill(tiny_disk, pages((tmp_path / "probe.csv").stat().st_size))  # room for the new data only
    with pytest.raises(OSError, match="No space left"):
        io.write_trajectory(path, traj, {**big, "run": "new"})
    assert (path.read_bytes(), io.params_path(path).read_bytes()) == old  # neither is new
    assert sorted(p.name for p in tiny_disk.iterdir()) == ["filler", "traj.csv", "traj.params.json"]


def test_concurrent_writers_of_one_trajectory_leave_a_matching_pair(tmp_path, traj):
    """Six writers start together on one path, 15 times: the pair left is always one run's."""
    path = tmp_path / "traj.csv"
    variants = [shortened(traj, n) for n in (20, 40, 60, 80, 100, 101)]
    mismatched = 0
    for _ in range(15):
        barrier = threading.Barrier(len(variants))

        def writer(tr, barrier=barrier) -> None:
            barrier.wait()
            io.write_trajectory(path, tr, {"t_end": float(tr.t[-1])})

        threads = [threading.Thread(target=writer, args=(v,)) for v in variants]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        side = json.loads(io.params_path(path).read_text())
        mismatched += io.read_trajectory(path)[-1, 0] != side["t_end"]  # parameters of other data
    assert mismatched == 0
    assert io.pair_matches(path)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["traj.csv", "traj.params.json"]


def test_the_npz_holds_the_parameters_and_the_sidecar_names_its_data(tmp_path, traj):
    path, side = io.write_trajectory(tmp_path / "t.npz", traj, {"t_final": 1.0})
    with np.load(path) as z:
        inside = json.loads(str(z["params"]))
    sidecar = json.loads(side.read_text())
    assert inside["t_final"] == sidecar["t_final"] == 1.0
    assert sidecar["data_file"] == "t.npz" and io.pair_matches(path)
    data = bytearray(path.read_bytes())
    data[-1] ^= 0xFF
    path.write_bytes(bytes(data))
    assert not io.pair_matches(path)


# --- validated before the run -----------------------------------------------------------------


@pytest.mark.parametrize("args, fragment", [
    (["--plot", "p.xyz"], "must end in .png"),
    (["--out", "a.csv", "--plot", "a.csv"], "must end in .png"),
    (["--shape", "X.params.json"], "must end in .png"),
    (["--plot", "a.png", "--shape", "a.png"], "name the same file"),
    (["--animate", "a.png"], "must end in .gif"),
    (["--out", "x.csv", "--plot", "x.params.json"], "must end in .png"),
])
def test_every_output_is_validated_before_the_run(tmp_path, args, fragment):
    proc = sipctl("simulate", "--t-final", "1", *args, cwd=tmp_path)
    assert_one_line_error(proc, fragment)
    assert list(tmp_path.iterdir()) == []


def test_outputs_named_by_the_same_file_through_a_link_are_refused(tmp_path):
    (tmp_path / "a.png").write_bytes(b"")
    (tmp_path / "b.png").symlink_to(tmp_path / "a.png")
    assert_one_line_error(sipctl("simulate", "--t-final", "1", "--plot", "a.png", "--shape", "b.png",
                                 cwd=tmp_path), "name the same file")


@pytest.mark.parametrize("text, fragment", [('out = 5', "out must be a file name, got 5"),
                                            ('out = ["a.csv"]', "out must be a file name"),
                                            ('plot = true', "plot must be a file name, got True")])
def test_config_outputs_must_be_file_names(tmp_path, text, fragment):
    cfg = tmp_path / "run.toml"
    cfg.write_text(text + "\n")
    assert_one_line_error(sipctl("simulate", "--config", cfg, "--t-final", "1"), fragment)


def test_json_to_a_full_stdout_is_one_line_and_exit_2(tmp_path):
    import sys

    with open("/dev/full", "w") as full:
        proc = subprocess.run([sys.executable, "-m", "sipctl", "simulate", "--t-final", "0.1", "--json"],
                              stdout=full, stderr=subprocess.PIPE, text=True, timeout=120)
    assert proc.returncode == 2, proc.stderr
    [line] = proc.stderr.strip().splitlines()
    assert "cannot write to standard output" in line and "Traceback" not in proc.stderr


@pytest.mark.parametrize("suffix", [".csv", ".npz"])
def test_a_saved_run_loads_back_and_plots(tmp_path, suffix):
    """Reloading a run to .plot() it took 12 lines of undocumented constructors (issue 22, 7)."""
    import sipctl

    run = sipctl.simulate("fig5-pd", t_final=3, tau_max=2.0)
    path = tmp_path / f"run{suffix}"
    run.save(path)
    back = sipctl.Trajectory.load(path)
    np.testing.assert_array_equal(back.x, run.x)
    np.testing.assert_array_equal(back.tau, run.tau)
    np.testing.assert_array_equal(back.tau_law, run.tau_law)
    assert back.controller == run.controller and back.params == run.params
    assert back.rmse.tolist() == run.rmse.tolist() and back.settle_time == run.settle_time
    assert back.plot().axes
    path.write_bytes(path.read_bytes()[:-10] + b"0123456789")
    with pytest.raises(sipctl.ParameterError, match="belongs to another"):
        sipctl.Trajectory.load(path)
