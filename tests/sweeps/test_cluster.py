"""A sweep on a Dask cluster that loses a machine (issue 24, point 2; :mod:`sipctl.sweeps.cluster`).

Real ``dask scheduler`` and ``dask worker`` processes on localhost (no nanny, so a worker
killed stays dead, as a machine that is lost), killed with SIGKILL once the sweep's progress
line says some chunks are done; the sweep runs as ``sipctl`` in a process of its own, with one
run per Dask task (``DASK_CHUNK = 1``, set by the command that starts it), so that most of its
tasks are still to run when the kill comes. The tests that kill only workers share one
scheduler (started once for the module; each test's workers are killed after it, and the
scheduler has removed them before the next test starts); a test that kills the scheduler, or
needs other settings, starts its own. Every process started here is killed by the fixture's
finalizer, whatever the test's outcome.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from sipctl.sweeps import store
from tests.helpers import sipctl

pytest.importorskip("distributed")
pytestmark = pytest.mark.xdist_group("dask")  # the Dask tests on one xdist worker, one at a time

DASK = shutil.which("dask", path=str(Path(sys.executable).parent)) or shutil.which("dask")
# ``sipctl`` with one run per Dask task (a test's setting: the default chunk is 512 runs)
# SIGINT's Python default restored first: a suite started in the background by a non-interactive
# shell (as CI may) has SIGINT ignored, a child inherits that, and the Ctrl-C tests then failed
SIPCTL = [sys.executable, "-c", "import signal; signal.signal(signal.SIGINT, signal.default_int_handler); "
          "import sys, sipctl.sweeps.cluster as c; c.DASK_CHUNK = 1; "
          "from sipctl.cli.commands import main; sys.exit(main(sys.argv[1:]))"]
GRID = ("8", "8")  # 64 runs, 64 tasks of about 25 ms each
SWEEP = ["sweep", "basin", "--controller", "pd", "--grid", *GRID, "--t-final", "20"]
WAIT_S = 1.0  # SIPCTL_DASK_TIMEOUT of these tests: a cluster without workers is given up after this


class Cluster:
    """A scheduler and its workers, each a process of its own; :meth:`close` kills them all."""

    def __init__(self, folder: Path, env: dict[str, str] | None = None):
        self.folder, self.file = folder, folder / "scheduler.json"
        self.env = {**os.environ, **(env or {})}
        self.procs: list[subprocess.Popen] = []
        self.mark = 0  # where this test's part of the scheduler's log starts (a shared scheduler)
        # --no-dashboard alone still serves its HTTP routes on port 8787: a free port instead
        self.scheduler = self._start("scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                                     "--dashboard-address", "127.0.0.1:0")

    def _start(self, kind: str, *args: str) -> subprocess.Popen:
        log = open(self.folder / f"{kind}-{len(self.procs)}.log", "w")  # noqa: SIM115 - closed with the process
        proc = subprocess.Popen([DASK, kind, *args, "--scheduler-file", str(self.file)], stdout=log,
                                stderr=subprocess.STDOUT, env=self.env)
        proc.log = log
        self.procs.append(proc)
        return proc

    def worker(self) -> subprocess.Popen:
        """One more worker of one thread, without a nanny (killed, it is not restarted)."""
        return self._start("worker", "--nthreads", "1", "--no-nanny", "--no-dashboard")

    @property
    def address(self) -> str:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            try:
                return json.loads(self.file.read_text())["address"]
            except (OSError, ValueError, KeyError):
                time.sleep(0.05)
        raise AssertionError("the scheduler did not start")

    def wait_for_workers(self, n: int) -> None:
        """Until the scheduler's log has registered ``n`` workers."""
        deadline = time.monotonic() + 60
        while self.scheduler_log().count("Register worker") < n:
            assert time.monotonic() < deadline, self.scheduler_log()
            time.sleep(0.05)

    def scheduler_log(self) -> str:
        """The scheduler's log since :meth:`begin` (all of it for a cluster of one test)."""
        return self._log()[self.mark:]

    def _log(self) -> str:
        return (self.folder / "scheduler-0.log").read_text()

    def begin(self) -> None:
        """A test starts on this (shared) scheduler: its log and its workers from here on."""
        self.mark, self.first = len(self._log()), len(self.procs)

    def end(self) -> None:
        """Kill the workers started since :meth:`begin`; return once the scheduler has removed
        every worker it registered (the next test starts on a scheduler without workers)."""
        for proc in self.procs[self.first:]:
            if proc.poll() is None:
                proc.kill()
        for proc in self.procs[self.first:]:
            proc.wait(timeout=30)
            proc.log.close()
        del self.procs[self.first:]
        deadline = time.monotonic() + 30
        while self._log().count("Remove worker") < self._log().count("Register worker"):
            assert time.monotonic() < deadline, self._log()[self.mark:]
            time.sleep(0.02)

    def close(self) -> None:
        for proc in self.procs:
            if proc.poll() is None:
                proc.kill()
        for proc in self.procs:
            proc.wait(timeout=30)
            proc.log.close()


@pytest.fixture
def clusters(tmp_path):
    """``clusters(env)``: a new :class:`Cluster` (its processes with ``env`` added), closed after the test."""
    made: list[Cluster] = []

    def make(env: dict[str, str] | None = None) -> Cluster:
        folder = tmp_path / f"cluster-{len(made)}"
        folder.mkdir()
        made.append(Cluster(folder, env))
        return made[-1]

    yield make
    for cluster in made:
        cluster.close()


@pytest.fixture(scope="module")
def shared(tmp_path_factory) -> Cluster:
    """One scheduler for the module's tests that kill only workers; killed after the module."""
    folder = tmp_path_factory.mktemp("shared-cluster")
    made = Cluster(folder)
    yield made
    made.close()


@pytest.fixture
def cluster(shared) -> Cluster:
    """The shared scheduler, without workers; the workers the test starts are killed after it."""
    shared.begin()
    yield shared
    shared.end()


def start_sweep(*args: str, wait_s: float = WAIT_S) -> subprocess.Popen:
    env = {**os.environ, "SIPCTL_DASK_TIMEOUT": str(wait_s)}
    return subprocess.Popen([*SIPCTL, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=env)


def kill_at_first_progress(sweep: subprocess.Popen, victim: subprocess.Popen) -> str:
    """SIGKILL ``victim`` when the sweep's first progress line (a quarter of its runs) comes;
    that line."""
    line = sweep.stderr.readline()
    assert re.search(r"\] \d+/64 runs", line), line + sweep.stderr.read()
    victim.send_signal(signal.SIGKILL)
    victim.wait(timeout=30)
    return line


def finish(sweep: subprocess.Popen, limit_s: float = 30) -> tuple[int, str, str]:
    try:
        out, err = sweep.communicate(timeout=limit_s)
    except subprocess.TimeoutExpired:
        sweep.kill()
        out, err = sweep.communicate()
        raise AssertionError(f"the sweep still ran {limit_s:g} s after the kill: {err}") from None
    return sweep.returncode, out, err


def one_line(err: str, fragment: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1 and fragment in lines[0], err
    return lines[0]


@pytest.fixture(scope="module")
def local(tmp_path_factory) -> dict[str, np.ndarray]:
    """The same sweep in this process, without Dask: the results each cluster run must equal."""
    out = tmp_path_factory.mktemp("local") / "b.npz"
    proc = sipctl("-q", *SWEEP, "--out", out)
    assert proc.returncode == 0, proc.stderr
    return saved(out)


def assert_same_runs(arrays: dict[str, np.ndarray], local: dict[str, np.ndarray], done: np.ndarray) -> None:
    np.testing.assert_array_equal(arrays["status"][done], local["status"][done])
    np.testing.assert_array_equal(arrays["reached"][done], local["reached"][done])
    np.testing.assert_allclose(arrays["final_error"][done], local["final_error"][done], rtol=0, atol=1e-12)
    np.testing.assert_allclose(arrays["peak_torque"][done], local["peak_torque"][done], rtol=0, atol=1e-9)


def saved(out: Path) -> dict[str, np.ndarray]:
    """A basin file's results, one entry per run (the file holds them as its grid)."""
    arrays = store.load(out)[1]
    return {k: np.ravel(arrays[k]) for k in ("status", "reached", "final_error", "peak_torque")}


def test_a_lost_worker_s_tasks_run_on_the_other_and_the_sweep_completes(cluster, tmp_path, local):
    """Dask reruns the lost worker's tasks on the one left; a chunk whose result was taken is
    released, so the scheduler reruns none of the lost worker's finished chunks (the old code
    held every future to the end: it lost, and ran again, all of them)."""
    workers = [cluster.worker(), cluster.worker()]
    cluster.wait_for_workers(2)
    out = tmp_path / "b.npz"
    sweep = start_sweep(*SWEEP, "--out", str(out), "--dask", cluster.address)
    kill_at_first_progress(sweep, workers[0])
    code, _, err = finish(sweep)
    assert code == 0, err
    arrays = saved(out)
    assert np.all(arrays["status"] == 1)
    assert_same_runs(arrays, local, np.ones(64, dtype=bool))
    lost = re.findall(r"lose already computed task\(s\), which will be recomputed elsewhere: \{([^}]*)\}",
                      cluster.scheduler_log())
    rerun = sum(len(found.split(",")) for found in lost)
    assert rerun <= 2, f"{rerun} finished chunks of the lost worker ran again"


def test_the_only_worker_lost_saves_the_finished_runs_and_resume_completes_them(cluster, tmp_path, local):
    worker = cluster.worker()
    out = tmp_path / "b.npz"
    sweep = start_sweep(*SWEEP, "--out", str(out), "--dask", cluster.address)
    kill_at_first_progress(sweep, worker)
    killed = time.monotonic()
    code, _, err = finish(sweep)
    waited = time.monotonic() - killed
    assert code == 2, err
    line = one_line(err, "no worker has been left for 1 s")
    arrays = saved(out)
    done = arrays["status"] > 0
    assert 0 < done.sum() < 64
    assert f"{done.sum()} of 64 runs are saved in {out}; run the same command with --resume" in line
    assert_same_runs(arrays, local, done)
    assert WAIT_S <= waited < WAIT_S + 10
    cluster.worker()  # a new machine
    code, _, err = finish(start_sweep(*SWEEP, "--out", str(out), "--resume", "--dask", cluster.address))
    assert code == 0, err
    arrays = saved(out)
    assert np.all(arrays["status"] == 1)
    assert_same_runs(arrays, local, np.ones(64, dtype=bool))


def test_a_lost_scheduler_is_one_line_exit_2_and_the_finished_runs_are_saved(clusters, tmp_path, local):
    cluster = clusters()  # a scheduler of its own: it is killed
    cluster.worker()
    out = tmp_path / "b.npz"
    sweep = start_sweep(*SWEEP, "--out", str(out), "--dask", cluster.address)
    kill_at_first_progress(sweep, cluster.scheduler)
    code, _, err = finish(sweep)
    assert code == 2, err
    line = one_line(err, "the scheduler is gone")
    arrays = saved(out)
    done = arrays["status"] > 0
    assert 0 < done.sum() < 64 and f"{done.sum()} of 64 runs are saved" in line
    assert_same_runs(arrays, local, done)


def test_ctrl_c_while_connecting_to_a_port_that_never_answers_exits_130_at_once(tmp_path):
    silent = socket.socket()
    silent.bind(("127.0.0.1", 0))
    silent.listen(16)  # the kernel accepts connections; nobody ever answers
    silent.settimeout(60)
    env = {**os.environ, "SIPCTL_DASK_TIMEOUT": "5"}  # given up after 10 s: Ctrl-C must not wait for that
    sweep = subprocess.Popen([*SIPCTL, *SWEEP, "--out", str(tmp_path / "b.npz"), "--dask",
                              f"tcp://127.0.0.1:{silent.getsockname()[1]}"], stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True, env=env)
    try:
        conn, _ = silent.accept()  # the client is in its handshake now
        time.sleep(0.3)
        sweep.send_signal(signal.SIGINT)
        interrupted = time.monotonic()
        code, _, err = finish(sweep, 30)
        took = time.monotonic() - interrupted
        conn.close()
    finally:
        if sweep.poll() is None:
            sweep.kill()
            sweep.wait()
        silent.close()
    assert code == 130, err
    assert took < 2, f"exit {took:.1f} s after Ctrl-C"
    one_line(err, "interrupted")


def test_ctrl_c_with_no_worker_left_exits_130_at_once_with_the_finished_runs_saved(cluster, tmp_path):
    worker = cluster.worker()
    out = tmp_path / "b.npz"
    sweep = start_sweep(*SWEEP, "--out", str(out), "--dask", cluster.address, wait_s=60)  # no giving up
    kill_at_first_progress(sweep, worker)
    time.sleep(0.5)  # the sweep waits for a worker
    sweep.send_signal(signal.SIGINT)
    interrupted = time.monotonic()
    code, _, err = finish(sweep)
    assert code == 130, err
    assert time.monotonic() - interrupted < 2
    done = saved(out)["status"] > 0
    assert 0 < done.sum() < 64
    one_line(err, f"interrupted: {done.sum()} of 64 runs are saved in {out}")


def test_a_task_that_kills_every_worker_it_runs_on_is_one_line(clusters):
    """Dask's allowed-failures (0 here: the first death) then KilledWorker: ClusterLost."""
    cluster = clusters({"DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES": "0"})
    cluster.worker()
    cluster.wait_for_workers(1)
    code = ("import os, sys\n"
            "from sipctl.errors import ClusterLost\n"
            "from sipctl.sweeps.cluster import run_tasks\n"
            "try:\n"
            f"    run_tasks({cluster.address!r}, [(os._exit, (3,))], lambda i, r: None)\n"
            "except ClusterLost as err:\n"
            "    print(err)\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60,
                          env={**os.environ, "SIPCTL_DASK_TIMEOUT": "30"})
    assert proc.returncode == 0, proc.stderr
    assert "the workers that ran one chunk of runs died, 1 of them (distributed's allowed-failures)" in \
        proc.stdout, proc.stdout + proc.stderr


class _Future:
    """A stand-in for a ``distributed.Future`` whose status has moved on since its result was taken."""

    def __init__(self, status: str):
        self.status = status


def test_a_result_taken_before_its_worker_died_is_kept_whatever_the_future_says_now(monkeypatch):
    """``as_completed(with_results=True)`` hands over a chunk's result; if the worker that held it
    dies before the loop reads the future, its status is 'lost' (then 'pending': the scheduler
    recomputes it). The result in hand is the chunk's, to keep once: it was taken for an error
    and unpacked as ``(type, exception, traceback)``, a TypeError traceback (exit 1)."""
    import distributed

    from sipctl.sweeps import cluster

    statuses = ["lost", "pending", "cancelled"]  # the last: its scheduler gone since
    futures = [_Future(s) for s in statuses]

    class Client:
        def __init__(self):
            self.made = iter(futures)
            self.closed = False

        def submit(self, fn, *args, pure=True):
            return next(self.made)

        def close(self):
            self.closed = True

    class AsCompleted:
        def __init__(self, fs, with_results, raise_errors):
            self.batch = [(f, f"result of {i}") for i, f in enumerate(fs)]

        def next_batch(self, block=True):
            batch, self.batch = self.batch, []
            return batch

    client = Client()
    monkeypatch.setattr(cluster, "connect", lambda address, stop=None: client)
    monkeypatch.setattr(distributed, "as_completed", AsCompleted)
    got: list[tuple[int, object]] = []
    cluster.run_tasks("tcp://nowhere:1", [(len, ((),))] * 3, lambda i, r: got.append((i, r)))
    assert got == [(0, "result of 0"), (1, "result of 1"), (2, "result of 2")]
    assert client.closed
