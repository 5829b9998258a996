"""Faults that arrive in the middle of a run, injected (issue 24, points 1 and 7).

What is checked before a run starts (a writable cache, an output folder, a destination
nobody else writes) can change while it runs. Each case here makes it change mid-run and
checks the README's promise: one line (a warning, or an error with the right exit code: 2
for the environment, 130 for Ctrl-C, 143 for SIGTERM), nothing partial left behind, and the
finished work kept where the promise says so.

The faults are made by patching the ``os``/``open`` calls of this process (or of a child
that imports these helpers), not with ``chmod``: the suite may run as root (CI here does,
``id -u`` is 0), and root writes into a folder whatever its mode. Extend this module with
new cases; the helpers:

- :func:`read_only` -- every write under a folder fails with ``PermissionError`` (as after
  ``chmod -R a-w``, a read-only remount or another user's folder) once ``when()`` is true;
  :func:`once_exists` and :func:`after` make ``when``;
- :func:`disk_full` -- writes to files under a folder fail with ``ENOSPC`` after ``n`` bytes;
- :func:`signal_once_exists` -- send a signal to a process once a file matching a pattern
  appears;
- :func:`after_call` -- make a fault arrive when a function (the run) returns;
- :func:`marking_compiler` -- a C compiler that creates a file when it starts (the moment
  "the first compile runs"), for :func:`once_exists`.
"""

from __future__ import annotations

import builtins
import errno
import io
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from sipctl.errors import OutputError
from sipctl.export import cexport
from sipctl.model import generated
from tests.helpers import ROOT, main, write_tiny_generated

GCC = shutil.which("gcc") or shutil.which("cc")
needs_cc = pytest.mark.skipif(GCC is None, reason="no C compiler")


# --- helpers: faults ----------------------------------------------------------------------------

_WRITE_FLAGS = os.O_WRONLY | os.O_RDWR | os.O_CREAT | os.O_TRUNC | os.O_APPEND


def once_exists(path: Path) -> Callable[[], bool]:
    """``when`` for the helpers: true from the moment ``path`` exists."""
    return lambda: os.path.lexists(path)


def after(seconds: float) -> Callable[[], bool]:
    """``when`` for the helpers: true ``seconds`` after this call."""
    deadline = time.monotonic() + seconds
    return lambda: time.monotonic() >= deadline


def _absolute(path, dir_fd: int | None = None) -> str:
    path = os.fsdecode(path)
    if dir_fd is not None and not os.path.isabs(path):
        return os.path.normpath(os.path.join(os.readlink(f"/proc/self/fd/{dir_fd}"), path))
    return os.path.abspath(path)


def _inside(root: str) -> Callable[..., bool]:
    def inside(path, dir_fd: int | None = None) -> bool:
        if isinstance(path, int):  # a file descriptor
            return False
        full = _absolute(path, dir_fd)
        return full == root or full.startswith(root + os.sep)
    return inside


class _ReadOnly:
    """What ``chmod -R a-w root`` does to the calls of its owner (without root), from the moment
    ``when()`` is true: the folders and files under ``root`` then present are read-only; a
    ``chmod`` of one of them makes it writable again (as for its owner), except with
    ``EROFS`` (a read-only file system)."""

    def __init__(self, root: Path, when: Callable[[], bool], err: int):
        self.root, self.when, self.err = os.path.realpath(root), when, err
        self.frozen: set[str] | None = None
        self.real = {name: getattr(os, name) for name in (*self.ONE_PATH, *self.TWO_PATHS, "symlink", "open",
                                                          "chmod")}
        self.real_open = io.open

    ONE_PATH = ("mkdir", "rmdir", "unlink", "remove")
    TWO_PATHS = ("rename", "replace", "link")

    def _frozen(self) -> set[str]:
        if self.frozen is None and self.when():
            self.frozen = {self.root}
            for top, dirs, files in os.walk(self.root):
                self.frozen.update(os.path.join(top, n) for n in (*dirs, *files))
        return self.frozen or set()

    def refuse(self, path) -> None:
        raise OSError(self.err, os.strerror(self.err), os.fsdecode(path))

    def check_entry(self, path, dir_fd=None) -> None:
        """Creating, removing or renaming ``path``: refused in a read-only folder."""
        if not isinstance(path, int) and os.path.dirname(_absolute(path, dir_fd)) in self._frozen():
            self.refuse(path)

    def check_write(self, path, creates: bool, dir_fd=None) -> None:
        if isinstance(path, int):
            return
        full = _absolute(path, dir_fd)
        if full in self._frozen() or (creates and not os.path.lexists(full)):
            self.check_entry(full) if full not in self._frozen() else self.refuse(path)

    def install(self, monkeypatch: pytest.MonkeyPatch) -> None:
        real = self.real

        def one_path(name):
            def call(path, *args, dir_fd=None, **kwargs):
                self.check_entry(path, dir_fd)
                return real[name](path, *args, dir_fd=dir_fd, **kwargs)
            return call

        def two_paths(name):
            def call(src, dst, *args, src_dir_fd=None, dst_dir_fd=None, **kwargs):
                self.check_entry(src, src_dir_fd)
                self.check_entry(dst, dst_dir_fd)
                return real[name](src, dst, *args, src_dir_fd=src_dir_fd, dst_dir_fd=dst_dir_fd, **kwargs)
            return call

        def symlink(src, dst, *args, dir_fd=None, **kwargs):
            self.check_entry(dst, dir_fd)
            return real["symlink"](src, dst, *args, dir_fd=dir_fd, **kwargs)

        def os_open(path, flags, mode=0o777, *, dir_fd=None):
            if flags & _WRITE_FLAGS:
                self.check_write(path, bool(flags & os.O_CREAT), dir_fd)
            return real["open"](path, flags, mode, dir_fd=dir_fd)

        def file_open(file, mode="r", *args, **kwargs):
            if set(mode) & set("wax+"):
                self.check_write(file, bool(set(mode) & set("wax")))
            return self.real_open(file, mode, *args, **kwargs)

        def chmod(path, mode, *, dir_fd=None, follow_symlinks=True):
            if not isinstance(path, int) and _absolute(path, dir_fd) in self._frozen():
                if self.err == errno.EROFS:
                    self.refuse(path)
                self._frozen().discard(_absolute(path, dir_fd))  # the owner may
            return real["chmod"](path, mode, dir_fd=dir_fd, follow_symlinks=follow_symlinks)

        for name in self.ONE_PATH:
            monkeypatch.setattr(os, name, one_path(name))
        for name in self.TWO_PATHS:
            monkeypatch.setattr(os, name, two_paths(name))
        monkeypatch.setattr(os, "symlink", symlink)
        monkeypatch.setattr(os, "open", os_open)
        monkeypatch.setattr(os, "chmod", chmod)
        monkeypatch.setattr(io, "open", file_open)
        monkeypatch.setattr(builtins, "open", file_open)


def read_only(monkeypatch: pytest.MonkeyPatch, root: Path, when: Callable[[], bool] = lambda: True,
              err: int = errno.EACCES) -> None:
    """From the first call at which ``when()`` is true, ``root`` and everything then under it is
    read-only for this process, as after ``chmod -R a-w root`` for a user without root
    (``PermissionError``; the owner's ``chmod`` of a folder makes it writable again, as Python's
    ``TemporaryDirectory`` cleanup tries) or, with ``err=errno.EROFS``, a read-only remount.
    Reading still works; a child process (the compiler) is not affected."""
    _ReadOnly(root, when, err).install(monkeypatch)


class _Filling:
    """A file object whose writes count against a shared budget of bytes."""

    def __init__(self, fh, budget: list[int], when: Callable[[], bool]):
        self._fh, self._budget, self._when = fh, budget, when

    def write(self, data):
        size = len(data.encode() if isinstance(data, str) else data)
        if not self._when():
            return self._fh.write(data)
        if size > self._budget[0]:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        self._budget[0] -= size
        return self._fh.write(data)

    def __getattr__(self, name):
        return getattr(self._fh, name)

    def __iter__(self):
        return iter(self._fh)

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self._fh.close()


def disk_full(monkeypatch: pytest.MonkeyPatch, root: Path, n: int = 0,
              when: Callable[[], bool] = lambda: True) -> None:
    """Files under ``root`` opened for writing by this process (``open``, ``Path.write_*``,
    ``os.write`` to a descriptor ``os.open`` gave) take ``n`` bytes in all; the write that
    would go beyond fails with ``OSError(ENOSPC)``, as on a full disk; so does a new folder
    there (it needs a block) once ``when()`` is true. Removing files still works."""
    inside, budget, fds = _inside(os.path.realpath(root)), [n], set()
    real_open, real_os_open, real_write, real_mkdir = io.open, os.open, os.write, os.mkdir

    def full() -> OSError:
        return OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    def mkdir(path, *args, dir_fd=None, **kwargs):
        if inside(path, dir_fd) and when():
            raise full()
        return real_mkdir(path, *args, dir_fd=dir_fd, **kwargs)

    def file_open(file, mode="r", *args, **kwargs):
        fh = real_open(file, mode, *args, **kwargs)
        if not isinstance(file, int) and set(mode) & set("wax+") and inside(file):
            return _Filling(fh, budget, when)
        return fh

    def os_open(path, flags, mode=0o777, *, dir_fd=None):
        fd = real_os_open(path, flags, mode, dir_fd=dir_fd)
        if flags & _WRITE_FLAGS and inside(path, dir_fd):
            fds.add(fd)
        return fd

    def os_write(fd, data):
        if fd in fds and when():
            if len(data) > budget[0]:
                raise full()
            budget[0] -= len(data)
        return real_write(fd, data)

    monkeypatch.setattr(io, "open", file_open)
    monkeypatch.setattr(builtins, "open", file_open)
    monkeypatch.setattr(os, "open", os_open)
    monkeypatch.setattr(os, "write", os_write)
    monkeypatch.setattr(os, "mkdir", mkdir)


def signal_once_exists(proc: subprocess.Popen, folder: Path, pattern: str, sig: int = signal.SIGTERM,
                       timeout: float = 60.0) -> Path:
    """Send ``sig`` to ``proc`` as soon as a file matching ``pattern`` appears in ``folder``;
    return that file. Fails the test if none appears within ``timeout`` s or ``proc`` ends first."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and proc.poll() is None:
        found = sorted(folder.glob(pattern))
        if found:
            proc.send_signal(sig)
            return found[0]
        time.sleep(0.01)
    proc.kill()
    pytest.fail(f"no {pattern} appeared in {folder} (exit {proc.poll()}): {proc.communicate()}")


def after_call(monkeypatch: pytest.MonkeyPatch, owner, name: str, fault: Callable[[], None]) -> None:
    """Make ``owner.name`` call ``fault()`` after it returns (once): a fault that arrives once
    the work is done, before its results are written."""
    real, fired = getattr(owner, name), []

    def call(*args, **kwargs):
        result = real(*args, **kwargs)
        if not fired:
            fired.append(True)
            fault()
        return result

    monkeypatch.setattr(owner, name, call)


def marking_compiler(folder: Path) -> tuple[Path, Path]:
    """A compiler that creates ``started`` when it runs, then runs the real one:
    ``(compiler, started)``."""
    started, wrapper = folder / "compiler-started", folder / "markcc"
    wrapper.write_text(f'#!/bin/sh\ntouch {started}\nexec {GCC} "$@"\n')
    wrapper.chmod(0o755)
    return wrapper, started


def one_line(err: str, fragment: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1 and fragment in lines[0] and "Traceback" not in err, err
    return lines[0]


def leftovers(folder: Path, *patterns: str) -> list[Path]:
    """Files or folders under ``folder`` matching any of ``patterns`` (recursively)."""
    return sorted(p for pattern in patterns for p in folder.rglob(pattern))


# --- the compile cache made read-only while the first compile runs ---------------------------

def _tiny_function() -> ca.Function:
    x = ca.SX.sym("x", 2)
    return ca.Function("fault_tiny", [x], [3 * ca.sin(x)])


@needs_cc
@pytest.mark.parametrize("fault", ["permission-denied", "read-only-filesystem", "disk-full"])
def test_a_cache_unusable_mid_compile_runs_a_law_on_the_vm_with_one_warning(tmp_path, monkeypatch, caplog,
                                                                            fault):
    """``runtime_library`` (a ``sipctl.Law``'s compile): was ``RecursionError`` from
    ``TemporaryDirectory``'s cleanup on Python 3.11, a 6,620-line traceback."""
    cache = tmp_path / "cache"
    compiler, started = marking_compiler(tmp_path)
    monkeypatch.setenv("SIPCTL_CACHE", str(cache))
    monkeypatch.setenv("CC", str(compiler))
    monkeypatch.delenv("SIPCTL_BACKEND", raising=False)
    with caplog.at_level("WARNING", logger="sipctl"), pytest.MonkeyPatch.context() as faults:
        if fault == "disk-full":
            disk_full(faults, cache, when=once_exists(started))
        else:
            read_only(faults, cache, when=once_exists(started),
                      err=errno.EACCES if fault == "permission-denied" else errno.EROFS)
        generated.logger.propagate = True
        try:
            funcs = generated.runtime_library("law_fault_tiny", [_tiny_function()])
        finally:
            generated.logger.propagate = False
    assert started.exists()  # the fault did arrive mid-compile
    [warning] = [r.getMessage() for r in caplog.records if r.levelname == "WARNING"]
    assert "cannot use the compile cache" in warning and "virtual machine" in warning, warning
    assert float(funcs["fault_tiny"]([0.5, 1.0])[0]) == pytest.approx(3 * np.sin(0.5))
    assert len(leftovers(cache, f"{generated.BUILD_PREFIX}*")) <= 1  # one build folder, not two
    # the next run with a usable cache compiles, and removes what the fault left
    funcs = generated.runtime_library("law_fault_tiny", [_tiny_function()])
    assert "fault_tiny" in funcs and leftovers(cache, f"{generated.BUILD_PREFIX}*") == []
    assert len(leftovers(cache, generated.LIBRARY)) == 1




# The generated library's compile, in a child (its backend is chosen once per process); the
# fault is installed there by the helpers above.
_PROBE = """
import sys
from pathlib import Path
import pytest
from tests.test_faults import once_exists, read_only
read_only(pytest.MonkeyPatch(), Path(sys.argv[1]), when=once_exists(Path(sys.argv[2])))
from sipctl.model import generated
print(generated.backend(), round(float(generated.function("sip_tiny")([0.5, 1.0])[0]), 12))
"""


@needs_cc
def test_a_cache_made_read_only_mid_compile_falls_back_to_the_serialised_functions_with_one_warning(
        tmp_path):
    tiny, cache = write_tiny_generated(tmp_path / "generated"), tmp_path / "cache"
    compiler, started = marking_compiler(tmp_path)
    env = {k: v for k, v in os.environ.items() if k != "SIPCTL_BACKEND"}
    env.update(SIPCTL_CACHE=str(cache), SIPCTL_GENERATED=str(tiny), CC=str(compiler))
    proc = subprocess.run([sys.executable, "-c", _PROBE, str(cache), str(started)], capture_output=True,
                          text=True, cwd=ROOT, env=env, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert started.exists() and proc.stdout.split() == ["serialized", f"{3 * np.sin(0.5):.12f}".rstrip("0")]
    lines = [line for line in proc.stderr.strip().splitlines() if "compiling" not in line]
    assert len(lines) == 1 and "warning: cannot use the compile cache" in lines[0] \
        and "serialised" in lines[0], proc.stderr


# --- outputs: the folder removed or made read-only, the disk full, after the run -------------

OUTPUT_FAULTS = {
    "folder-removed": lambda mp, folder: shutil.rmtree(folder),
    "folder-read-only": lambda mp, folder: read_only(mp, folder),
    "read-only-filesystem": lambda mp, folder: read_only(mp, folder, err=errno.EROFS),
    "disk-full": lambda mp, folder: disk_full(mp, folder, n=4096),
}


@pytest.mark.parametrize("fault", OUTPUT_FAULTS.values(), ids=OUTPUT_FAULTS.keys())
def test_simulate_whose_output_folder_fails_after_the_run_is_one_line_exit_2_and_leaves_the_old_files(
        tmp_path, monkeypatch, fault):
    from sipctl import settings

    folder = tmp_path / "out"
    folder.mkdir()
    old = {name: f"old {name}\n" for name in ("traj.csv", "traj.params.json", "fig.png")}
    for name, text in old.items():
        (folder / name).write_text(text)
    after_call(monkeypatch, settings, "run", lambda: fault(monkeypatch, folder))
    code, _, err = main("simulate", "--scenario", "table1-2", "--t-final", "2", "--out", folder / "traj.csv",
                        "--plot", folder / "fig.png")
    monkeypatch.undo()
    assert code == 2, err
    one_line(err, "sipctl: error: cannot ")
    if folder.exists():
        assert {p.name: p.read_text() for p in folder.iterdir()} == old  # no temporary file, the old pair


SWEEP = ["sweep", "basin", "--controller", "pd", "--grid", "4", "2", "--th0-range", "-1", "1",
         "--th1-range", "-2", "2", "--t-final", "0.5"]


@pytest.mark.parametrize("fault", ["folder-read-only", "disk-full"])
def test_a_sweep_whose_saves_fail_mid_run_is_one_line_exit_2_and_keeps_its_last_save(tmp_path, monkeypatch,
                                                                                    fault):
    from sipctl.sweeps import basin_of_attraction, store

    folder, out = tmp_path / "out", tmp_path / "out" / "basin.npz"
    folder.mkdir()
    monkeypatch.setattr(store.Checkpoint.__init__, "__defaults__", (0.0,))  # a save whenever runs finish
    real = basin_of_attraction.run_pool

    def one_at_a_time(ctrl, x0, q_d, params, on_done, **kwargs):  # each run finishes on its own
        def each(local, r):
            for i in range(len(local)):
                on_done(local[i:i + 1], r.take(np.array([i])))
        return real(ctrl, x0, q_d, params, each, **kwargs)

    monkeypatch.setattr(basin_of_attraction, "run_pool", one_at_a_time)
    if fault == "disk-full":
        disk_full(monkeypatch, folder, when=once_exists(out))
    else:
        read_only(monkeypatch, folder, when=once_exists(out))
    code, _, err = main("-q", *SWEEP, "--out", out)
    monkeypatch.undo()
    assert code == 2, err
    one_line(err, f"cannot write {out}")
    lock = [".basin.npz.lock"] if fault == "folder-read-only" else []  # not removable there; free
    assert sorted(p.name for p in folder.iterdir()) == [*lock, "basin.npz"]  # no temporary file
    saved = np.count_nonzero(store.load(out)[1]["status"] > 0)  # a whole file: the last save
    assert saved == 1 and "1 of 8 runs are saved" in err
    code, res, err = main("-q", *SWEEP, "--out", out, "--resume", "--json")
    assert code == 0 and json.loads(res)["runs"] == 8, err


# --- export: SIGTERM, two exports into one folder, a folder that fills up, symbolic links -----

EXPORT = ["export", "--controller", "pd"]


def _is_export(folder: Path) -> bool:
    return folder.is_dir() and (folder / cexport.MARKER).is_file() and (folder / "sip_pd.c").is_file()


@pytest.mark.parametrize("moment", ["staging", "self-test"])
def test_sigterm_during_export_removes_its_staging_folder_and_temporary_files(tmp_path, moment):
    scratch = tmp_path / "tmp"  # the child's TMPDIR: where its self-test builds the package
    scratch.mkdir()
    out = tmp_path / "pkg"
    proc = subprocess.Popen([sys.executable, "-m", "sipctl", *EXPORT, "--out", str(out)], cwd=ROOT,
                            env={**os.environ, "TMPDIR": str(scratch)}, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    if moment == "staging":
        signal_once_exists(proc, tmp_path, ".pkg.tmp-*")
    else:
        signal_once_exists(proc, scratch, "sipctl-export-check-*/pkg/Makefile")
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 143, err
    one_line(err, "sipctl: terminated")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["tmp"] and list(scratch.iterdir()) == []


def test_two_concurrent_exports_into_one_new_folder_one_wins_the_other_refuses_in_one_line(tmp_path):
    out = tmp_path / "pkg"
    procs = [subprocess.Popen([sys.executable, "-m", "sipctl", *EXPORT, "--out", str(out)], cwd=ROOT,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for _ in range(2)]
    results = sorted((p.wait(timeout=120), p.stderr.read()) for p in procs)
    assert [code for code, _ in results] == [0, 2], results
    line = one_line(results[1][1], "sipctl: error: ")
    assert "is exporting to" in line or "not empty" in line  # at once, or once the first one finished
    assert _is_export(out) and sorted(p.name for p in tmp_path.iterdir()) == ["pkg"]


def test_an_export_started_while_another_is_assembling_refuses_at_once(tmp_path, monkeypatch):
    out, refused = tmp_path / "pkg", []

    def second_export() -> None:
        with pytest.raises(OutputError, match="another sipctl process is exporting to") as caught:
            cexport.export("pd", out, check=False)
        refused.append(str(caught.value))

    after_call(monkeypatch, cexport, "_manifest", second_export)
    result = cexport.export("pd", out, check=False)
    assert refused and result.out == out and _is_export(out)


def test_an_export_whose_folder_filled_up_meanwhile_refuses_and_keeps_what_is_there(tmp_path, monkeypatch):
    out = tmp_path / "pkg"
    after_call(monkeypatch, cexport, "_manifest", lambda: (out.mkdir(), (out / "mine.txt").write_text("x")))
    code, _, err = main(*EXPORT, "--out", out)
    assert code == 2, err
    one_line(err, "the folder is not empty")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["pkg"] and os.listdir(out) == ["mine.txt"]


def test_a_symbolic_link_to_a_folder_is_that_folder_and_stays_a_link(tmp_path):
    real, link = tmp_path / "real", tmp_path / "link"
    real.mkdir()
    link.symlink_to(real)
    for force in (False, True):  # an empty folder, then (--force) a previous export behind the link
        cexport.export("pd", link, force=force, check=False)
        assert link.is_symlink() and os.readlink(link) == str(real) and _is_export(real)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["link", "real"]  # no staging, no old copy
    with pytest.raises(OutputError, match="the folder is not empty"):
        cexport.export("pd", link, check=False)  # without --force, as for the folder itself


@pytest.mark.parametrize("there", [True, False], ids=["folder", "not-yet"])
def test_make_folder_treats_a_symbolic_link_as_the_folder_it_points_to(tmp_path, there):
    from sipctl import io as sipctl_io

    real, link = tmp_path / "real", tmp_path / "link"
    if there:
        real.mkdir()
    link.symlink_to(real)
    assert sipctl_io.make_folder(link) == link and real.is_dir() and link.is_symlink()


def test_an_export_whose_disk_fills_up_mid_run_is_one_line_exit_2_and_leaves_nothing(tmp_path, monkeypatch):
    out = tmp_path / "pkg"
    after_call(monkeypatch, cexport, "_manifest", lambda: disk_full(monkeypatch, tmp_path))
    code, _, err = main(*EXPORT, "--out", out)
    monkeypatch.undo()
    assert code == 2, err
    one_line(err, "No space left on device")
    assert list(tmp_path.iterdir()) == []
