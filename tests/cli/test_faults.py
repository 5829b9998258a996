"""Runs and sweeps that diverge, fail or are interrupted say so (issue 9): every integrator
stops at divergence and within the attempt limit (no false "ok"), Ctrl-C keeps the finished
runs and says how to resume, a file to resume from is checked before it is used, and a
Dask address that does not work is one line, in bounded time."""

import json
import math
import os
import signal
import socket
import subprocess
import sys
import time
import zipfile

import numpy as np
import pytest

from sipctl.cli import commands as cli
from sipctl.model.catalogue import controller
from sipctl.params import PhysicalParams
from sipctl.simulation import divergence
from sipctl.simulation import runner as simulation
from sipctl.simulation.divergence import DIVERGENCE_BOUND
from sipctl.sweeps import basin_of_attraction, store
from tests.helpers import ROOT, main

P = PhysicalParams()
Q0 = (math.pi / 4, -math.pi / 4)
SCIPY = ("scipy-radau", "scipy-bdf", "scipy-lsoda")


def one_line(err: str, fragment: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1 and fragment in lines[0], err
    return lines[0]


# --- no false "ok" ----------------------------------------------------------------------------


def test_every_scipy_integrator_stops_where_the_state_crosses_the_divergence_bound():
    ctrl = controller("ida-pbc", (10.0, -100.0, 1.0))  # unstable: blows up within 0.02 s
    hits = []
    for name in SCIPY:
        tr = simulation.simulate(ctrl, P, Q0, t_final=2.0, integrator=name)
        assert tr.status == "diverged" and tr.message.startswith("diverged at t = "), (name, tr.message)
        hits.append(float(tr.message.split("t = ")[1].split(" s")[0]))
        assert np.all(np.abs(tr.x) <= DIVERGENCE_BOUND) and tr.t[-1] < hits[-1]  # kept what came before
    assert max(hits) - min(hits) < 1e-5  # the same event, located inside the step


def test_lsoda_with_a_negative_gain_exits_3_diverged_not_0_ok():
    start = time.perf_counter()
    code, out, err = main("simulate", "--integrator", "scipy-lsoda", "--KP", "-1", "--t-final", "6",
                          "--json")
    assert code == 3, err
    res = json.loads(out)
    assert res["status"] == "diverged" and 0.8 < res["t_end"] < 0.9, res["message"]
    assert "diverged at t = 0.8662" in err  # where the default integrator says it (test_divergence)
    assert time.perf_counter() - start < 30  # was 97 s to an "ok" with |state| 1.9e6


@pytest.mark.parametrize("name", SCIPY)
def test_scipy_integrators_keep_the_attempt_limit(monkeypatch, name):
    monkeypatch.setattr(divergence, "MAX_ATTEMPTS", 20)
    tr = simulation.simulate(controller("pd"), P, Q0, t_final=10.0, integrator=name)
    assert tr.status == "failed" and "more than 20 step attempts" in tr.message
    assert tr.stats["steps"] == 20 and len(tr.t) == len(tr.x) >= 1


def test_t_final_auto_with_a_scipy_integrator_stops_once_settled_and_held():
    args = (controller("ida-pbc"), P, (0.3, -0.2))
    auto = simulation.simulate(*args, t_final="auto", hold=2.0, integrator="scipy-lsoda", early_stop=False)
    assert auto.ok and auto.reached and auto.stats["stopped"] == "held"
    early = simulation.simulate(*args, t_final="auto", hold=2.0, integrator="scipy-lsoda")  # issue 23
    assert early.stats["stopped"] == "certified" and early.settle_time == auto.settle_time
    assert auto.t[-1] == pytest.approx(auto.settle_time + 2.0, abs=0.011)
    fixed = simulation.simulate(*args, t_final=float(auto.t[-1]), integrator="scipy-lsoda")
    np.testing.assert_allclose(auto.x, fixed.x, atol=1e-4)  # LSODA's steps depend on the horizon


# --- Ctrl-C -------------------------------------------------------------------------------------

BASIN = ["sweep", "basin", "--controller", "pd", "--grid", "4", "2", "--th0-range", "-1", "1",
         "--th1-range", "-2", "2", "--t-final", "0.5"]


def test_a_ctrl_c_that_casadi_wrapped_keeps_the_finished_runs_and_says_how_to_resume(tmp_path,
                                                                                      monkeypatch):
    out = tmp_path / "basin.npz"
    real = basin_of_attraction.run_pool

    def interrupted_pool(ctrl, x0, q_d, params, on_done, **kwargs):
        real(ctrl, x0[:3], q_d, params, on_done, **kwargs)  # three runs finish, then Ctrl-C lands in CasADi
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt as ki:
            raise SystemError("<built-in method __array__ of DM> returned a result with an exception set") \
                from ki

    monkeypatch.setattr(basin_of_attraction, "run_pool", interrupted_pool)
    code, _, err = main(*BASIN, "--out", out)
    assert code == 130
    line = one_line(err.strip().splitlines()[-1], "--resume")
    assert "3 of 8 runs are saved in" in line and "SystemError" not in err
    assert np.count_nonzero(store.load(out)[1]["status"] > 0) == 3
    monkeypatch.setattr(basin_of_attraction, "run_pool", real)
    code, resumed, err = main(*BASIN, "--out", out, "--resume", "--json")
    assert code == 0, err
    code, fresh, err = main(*BASIN, "--json")
    assert json.loads(resumed)["reached"] == json.loads(fresh)["reached"] and json.loads(resumed)["runs"] == 8


def test_sigint_during_a_basin_sweep_saves_and_says_how_to_resume(tmp_path):
    out = tmp_path / "basin.npz"
    # 1,600 runs of 60 s (about 25 s here): the first save (after 2 s) comes long before the end,
    # so the signal lands mid-sweep (256 runs finished in 4 s on a quiet machine, before it)
    # SIGINT's default action in the child: a suite started in the background by a
    # non-interactive shell (as CI may) has SIGINT ignored, and a child inherits that
    proc = subprocess.Popen([sys.executable, "-m", "sipctl", "sweep", "basin", "--grid", "40", "40",
                             "--out", str(out)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.monotonic() + 60
    while not out.exists() and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.05)  # the first save: runs are being finished
    time.sleep(0.3)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "SystemError" not in err and "internal error" not in err
    assert "runs are saved in" in err.strip().splitlines()[-1] and "--resume" in err
    meta, arrays = store.load(out)  # a whole file
    assert meta["grid"] == [40, 40] and 1 <= np.count_nonzero(arrays["status"] > 0) < 1600


# --- --resume checks the file --------------------------------------------------------------------

SMALL = ["sweep", "basin", "--controller", "pd", "--grid", "2", "1", "--t-final", "0.1"]


@pytest.fixture(scope="module")
def finished(tmp_path_factory) -> bytes:
    out = tmp_path_factory.mktemp("resume") / "b.npz"
    assert cli.main([*SMALL, "--out", str(out)]) == 0
    return out.read_bytes()


def _rewrite(path, **changes) -> None:
    """Write the sweep file at ``path`` again with entries replaced (``None``: removed)."""
    with np.load(path, allow_pickle=False) as z:
        entries = {k: z[k] for k in z.files}
    for k, v in changes.items():
        if v is None:
            entries.pop(k)
        else:
            entries[k] = v
    with open(path, "wb") as fh:
        np.savez(fh, **entries)


def _meta(path) -> dict:
    with np.load(path) as z:
        return json.loads(str(z["meta"]))


CORRUPTIONS = {
    "truncated": lambda p: p.write_bytes(p.read_bytes()[: len(p.read_bytes()) // 2]),
    "empty": lambda p: p.write_bytes(b""),
    "zeroed": lambda p: p.write_bytes(b"\0" * len(p.read_bytes())),
    "text": lambda p: p.write_text("status,reached\n1,1\n"),
    "wrong-shape": lambda p: _rewrite(p, status=np.ones(5, dtype=np.int8)),
    "wrong-dtype": lambda p: _rewrite(p, status=np.ones((2, 1), dtype=np.float64)),
    "flat-in-a-shaped-file": lambda p: _rewrite(p, status=np.ones(2, dtype=np.int8)),
    "missing-key": lambda p: _rewrite(p, time_to_reach=None),
    "extra-key": lambda p: _rewrite(p, surprise=np.zeros(2)),
    "no-meta": lambda p: _rewrite(p, meta=None),
    "meta-not-json": lambda p: _rewrite(p, meta=np.array("{not json")),
    "meta-a-list": lambda p: _rewrite(p, meta=np.array("[1, 2]")),
    "meta-numbers": lambda p: _rewrite(p, meta=np.arange(3)),
    "other-settings": lambda p: _rewrite(p, meta=np.array(json.dumps({**_meta(p), "t_final": 9.0}))),
    "status-7": lambda p: _rewrite(p, status=np.array([[7], [1]], dtype=np.int8)),
    "other-code-table": lambda p: _rewrite(p, status_codes=np.array(["pending", "diverged", "ok", "failed"])),
    "no-code-table": lambda p: _rewrite(p, status_codes=None),
    "other-format-version": lambda p: _rewrite(p, format_version=np.array(3)),
    "other-axes": lambda p: _rewrite(p, axes=np.array(["th1", "th0"])),
    "other-grid": lambda p: _rewrite(p, th0=np.array([-5.0, 5.0])),
    "reached-but-diverged": lambda p: _rewrite(p, status=np.array([[2], [1]], dtype=np.int8),
                                               reached=np.array([[True], [True]])),
    "nan-result": lambda p: _rewrite(p, final_error=np.array([[np.nan], [0.1]])),
}


@pytest.mark.parametrize("corrupt", CORRUPTIONS.values(), ids=CORRUPTIONS.keys())
def test_resume_from_a_bad_file_is_one_line_and_exit_2(tmp_path, finished, corrupt):
    out = tmp_path / "b.npz"
    out.write_bytes(finished)
    corrupt(out)
    before = out.read_bytes()
    code, _, err = main(*SMALL, "--out", out, "--resume")
    assert code == 2, err
    line = one_line(err, "sipctl: error: ")
    assert "cannot resume" in line or "is not a sweep file" in line
    assert out.read_bytes() == before  # left as it was


def test_a_good_file_resumes(tmp_path, finished):
    out = tmp_path / "b.npz"
    out.write_bytes(finished)
    code, res, err = main(*SMALL, "--out", out, "--resume", "--json")
    assert code == 0 and json.loads(res)["runs"] == 2, err
    assert zipfile.is_zipfile(out)


# Every study's file, finished, small: what a resume checks the results of
STUDIES = {"basin": SMALL,
           "robustness": ["sweep", "robustness", "--controller", "pd", "--n", "2", "--t-final", "0.1"],
           "noise": ["sweep", "noise", "--controllers", "pd", "--n", "2", "--t-final", "0.1",
                     "--workers", "1"],
           "delay": ["sweep", "delay", "--controllers", "pd", "--q0", "0.1 0", "--t-final", "0.1",
                     "--d-max", "0.02", "--resolution", "0.01", "--workers", "1"],
           "budget": ["sweep", "budget", "--controllers", "pd", "--tau-max", "1", "--grid", "2", "1",
                      "--t-final", "0.1"]}


@pytest.fixture(scope="module")
def finished_study(tmp_path_factory):
    """``finished_study(kind)``: the bytes of a finished file of study ``kind`` (made once)."""
    made = {}

    def make(kind: str) -> bytes:
        if kind not in made:
            out = tmp_path_factory.mktemp(kind) / f"{kind}.npz"
            assert cli.main([*STUDIES[kind], "--out", str(out)]) == 0
            made[kind] = out.read_bytes()
        return made[kind]

    return make


def _set(path, **changes) -> None:
    """Write the sweep file at ``path`` again with elements replaced: ``entry=(index, value)``,
    the index into the stored array (flat: ``0`` is its first element)."""
    with np.load(path, allow_pickle=False) as z:
        arrays = {k: z[k].copy() for k in changes}
    for k, (i, v) in changes.items():
        arrays[k].flat[i] = v
    _rewrite(path, **arrays)


# (study, the elements changed, what the one line must name: the first bad entry and its value).
# The finished files: no run reached q_d (0.1 s), all ok; the delay study's start settles at no delay
BAD_RESULTS = {
    "reached-nan-time": ("basin", {"reached": (0, True)}, "'time_to_reach'[0, 0] is nan"),
    "reached-negative-time": ("basin", {"reached": (0, True), "time_to_reach": (0, -1.0)},
                              "'time_to_reach'[0, 0] is -1"),
    "reached-beyond-horizon": ("basin", {"reached": (1, True), "time_to_reach": (1, 0.5)},
                               "'time_to_reach'[1, 0] is 0.5"),
    "time-but-not-reached": ("basin", {"time_to_reach": (1, 0.05)}, "'time_to_reach'[1, 0] is 0.05"),
    "negative-peak-torque": ("basin", {"peak_torque": (1, -1.0)}, "'peak_torque'[1, 0] is -1"),
    "nan-peak-torque": ("basin", {"peak_torque": (0, np.nan)}, "'peak_torque'[0, 0] is nan"),
    "negative-final-error": ("basin", {"final_error": (1, -0.5)}, "'final_error'[1, 0] is -0.5"),
    "stopped-but-not-reached": ("basin", {"t_stop": (0, 0.05)}, "'t_stop'[0, 0] is 0.05"),
    "stopped-beyond-horizon": ("basin", {"reached": (1, True), "time_to_reach": (1, 0.05),
                                         "t_stop": (1, 0.5)}, "'t_stop'[1, 0] is 0.5"),
    "the-first-of-two": ("basin", {"peak_torque": (1, -1.0), "final_error": (0, -1.0)},
                         "'final_error'[0, 0] is -1"),
    "peak-above-tau-max": ("budget", {"peak_torque": (1, 2.0)}, "'peak_torque'[0, 0, 1, 0] is 2"),
    "budget-reached-nan-time": ("budget", {"reached": (0, True)}, "'time_to_reach'[0, 0, 0, 0] is nan"),
    "negative-cost": ("robustness", {"cost": (1, -1.0)}, "'cost'[1] is -1"),
    "nan-rmse": ("robustness", {"rmse": (3, np.nan)}, "'rmse'[1, 1] is nan"),
    "success-but-diverged": ("robustness", {"success": (0, True), "status": (0, 2)}, "'success'[0] is True"),
    "noise-inf-peak-torque": ("noise", {"peak_torque": (1, np.inf)}, "'peak_torque'[0, 1] is inf"),
    "noise-negative-rmse": ("noise", {"rmse": (0, -1.0)}, "'rmse'[0, 0, 0] is -1"),
    "noise-reached-nan-time": ("noise", {"reached": (1, True)}, "'time_to_reach'[0, 1] is nan"),
    "margin-beyond-d-max": ("delay", {"margin": (0, 0.5), "failing": (0, np.inf)}, "'margin'[0, 0] is 0.5"),
    "margin-not-tried": ("delay", {"margin": (0, 0.01), "failing": (0, 0.02)}, "'margin'[0, 0] is 0.01"),
    "failing-without-margin": ("delay", {"failing": (0, 0.01)}, "'failing'[0, 0] is 0.01"),
    "delay-negative": ("delay", {"tried": (1, -0.01)}, "'tried'[0, 0, 1] is -0.01"),
    "settled-untried": ("delay", {"settled": (2, True)}, "'settled'[0, 0, 2] is True"),
    "delay-status-diverged": ("delay", {"status": (0, 2)}, "'status'[0, 0] is 2"),
}


@pytest.mark.parametrize("kind, changes, named", BAD_RESULTS.values(), ids=BAD_RESULTS.keys())
def test_resume_refuses_results_that_break_their_invariants_naming_the_first(tmp_path, finished_study, kind,
                                                                             changes, named):
    """Issue 24, point 6: shapes and dtypes right, a result wrong (reached <=> a settling time in
    [0, t_final]; peak torque finite, >= 0, within tau_max; errors, RMSE, cost finite and >= 0;
    the delay study's bracket): one line, exit 2, the file as it was."""
    out = tmp_path / f"{kind}.npz"
    out.write_bytes(finished_study(kind))
    _set(out, **changes)
    before = out.read_bytes()
    code, _, err = main(*STUDIES[kind], "--out", out, "--resume")
    assert code == 2, err
    line = one_line(err, "cannot resume")
    assert named in line, line
    assert out.read_bytes() == before


@pytest.mark.parametrize("kind", STUDIES)
def test_every_finished_study_resumes(tmp_path, finished_study, kind):
    out = tmp_path / f"{kind}.npz"
    out.write_bytes(finished_study(kind))
    code, _, err = main(*STUDIES[kind], "--out", out, "--resume")
    assert code == 0, err


# --- Dask -------------------------------------------------------------------------------------


MALFORMED = ["foo://bar", "::::", "tcp://127.0.0.1:notaport", "tcp://[::1", " "]


@pytest.fixture(scope="module")
def malformed_runs() -> dict[str, list]:
    """``sipctl SMALL --dask ADDRESS`` for each of :data:`MALFORMED`, in one process of its own:
    a failed Dask Client left in this one can deadlock distributed's loop lock when it is
    collected (a later LocalCluster in the same worker then hung 600 s). There each command runs
    as ``tests.helpers.sipctl`` runs it (its stdout, stderr and exit code captured); whatever
    reaches the process's own stderr besides (distributed's loggers, say) fails every test."""
    pytest.importorskip("distributed")
    code = ("import json, sys\n"
            "from tests.helpers import sipctl\n"
            "done = {a: sipctl(*sys.argv[1:-1], '--dask', a) for a in json.loads(sys.argv[-1])}\n"
            "print(json.dumps({a: [p.returncode, p.stderr] for a, p in done.items()}))\n")
    proc = subprocess.run([sys.executable, "-c", code, *SMALL, json.dumps(MALFORMED)], capture_output=True,
                          text=True, timeout=120, cwd=ROOT)
    assert proc.returncode == 0 and proc.stderr == "", proc.stderr
    return json.loads(proc.stdout)


@pytest.mark.parametrize("address", MALFORMED)
def test_a_malformed_dask_address_is_one_line_and_exit_2(malformed_runs, address):
    code, err = malformed_runs[address]
    assert code == 2, err
    one_line(err, "scheduler")


def test_a_port_that_accepts_but_never_answers_times_out_in_one_line():
    pytest.importorskip("distributed")
    silent = socket.socket()
    silent.bind(("127.0.0.1", 0))
    silent.listen(16)  # the kernel accepts connections; nobody ever answers
    try:
        start = time.monotonic()
        proc = subprocess.run([sys.executable, "-m", "sipctl", *SMALL, "--dask",
                               f"tcp://127.0.0.1:{silent.getsockname()[1]}"], capture_output=True, text=True,
                              timeout=90, env={**os.environ, "SIPCTL_DASK_TIMEOUT": "0.25"})
    finally:
        silent.close()
    assert proc.returncode == 2, proc.stderr
    one_line(proc.stderr, "did not answer within 0.5 s")
    assert time.monotonic() - start < 30


def test_a_ctrl_c_that_a_wrapper_swallows_still_stops_the_sweep():
    """Inside ``store.saving`` Ctrl-C marks the checkpoint, and the next checkpoint raises it:
    a KeyboardInterrupt caught and cleared on its way (as CasADi's wrappers can) is not lost."""
    import os

    before = signal.signal(signal.SIGINT, signal.default_int_handler)  # as in an interactive shell
    try:
        cp = store.Checkpoint(None, {}, {"status": np.zeros(4, dtype=np.int8)})
        with pytest.raises(store.Interrupted):
            with store.saving(cp):
                try:
                    os.kill(os.getpid(), signal.SIGINT)
                    time.sleep(0.05)  # the handler runs here
                except KeyboardInterrupt:
                    pass  # what a wrapper that clears the error does
                cp()  # the next runs finish
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # restored
    finally:
        signal.signal(signal.SIGINT, before)
