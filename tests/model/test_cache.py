"""The compile cache of the generated code (sipctl.generated) heals itself (issue 9).

Most tests use a tiny generated folder (one CasADi function, compiled in a fraction of a
second) in place of ``generated/`` and run the runtime in a subprocess, so that a crash
(SIGBUS, SIGSEGV) fails the test instead of the test run, and each has its own cache.
"""

import json
import os
import shutil
import signal
import stat
import subprocess
import sys
import time
from pathlib import Path

import pytest

from sipctl.model import generated
from tests.helpers import ROOT, write_tiny_generated

GCC = shutil.which("gcc") or shutil.which("cc")
needs_cc = pytest.mark.skipif(GCC is None, reason="no C compiler")
# Prints the backend and 3 sin(0.5): the value proves the function ran.
PROBE = ("from sipctl.model import generated\n"
         "f = generated.function('sip_tiny')\n"
         "print(generated.backend(), round(float(f([0.5, 1.0])[0]), 12))")
EXPECTED = f"{round(3 * 0.479425538604203, 12)}"


@pytest.fixture(scope="module")
def tiny(tmp_path_factory) -> Path:
    return write_tiny_generated(tmp_path_factory.mktemp("tiny") / "generated")


def env_for(cache, generated_folder, **extra) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in ("CC", "SIPCTL_BACKEND")}
    env.update(SIPCTL_CACHE=str(cache), SIPCTL_GENERATED=str(generated_folder), **extra)
    return env


def probe(cache, generated_folder, code=PROBE, **extra) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT,
                          env=env_for(cache, generated_folder, **extra), timeout=120)


def libraries(cache: Path) -> list[Path]:
    return sorted(cache.rglob(generated.LIBRARY))


@pytest.fixture(scope="module")
def built(tiny, tmp_path_factory) -> Path:
    """A cache holding the tiny library, built once by the runtime."""
    cache = tmp_path_factory.mktemp("built") / "cache"
    proc = probe(cache, tiny, CC=GCC or "")
    assert proc.returncode == 0 and proc.stdout.split() == ["c", EXPECTED], proc.stderr
    return cache


def _truncate(lib: Path) -> None:
    lib.write_bytes(lib.read_bytes()[:4096])


def _flip(lib: Path) -> None:
    data = bytearray(lib.read_bytes())
    for i in range(64, len(data), 97):
        data[i] ^= 0xFF
    lib.write_bytes(bytes(data))


def _empty(lib: Path) -> None:
    lib.write_bytes(b"")


def _random(lib: Path) -> None:
    lib.write_bytes(os.urandom(lib.stat().st_size))


def _other_library(lib: Path) -> None:
    libm = next((p for p in ("/lib/x86_64-linux-gnu/libm.so.6", "/usr/lib/x86_64-linux-gnu/libm.so.6",
                             "/lib64/libm.so.6", "/usr/lib64/libm.so.6") if Path(p).is_file()), None)
    if libm is None:
        pytest.skip("no libm.so.6 to plant")
    shutil.copyfile(libm, lib)


@needs_cc
@pytest.mark.parametrize("corrupt", [_truncate, _flip, _empty, _random, _other_library],
                         ids=["truncated", "flipped-bytes", "empty", "random", "libm"])
def test_a_corrupt_cached_library_is_rebuilt(built, tmp_path, tiny, corrupt):
    cache = tmp_path / "cache"
    shutil.copytree(built, cache)
    [lib] = libraries(cache)
    good = lib.read_bytes()
    corrupt(lib)
    proc = probe(cache, tiny, CC=GCC)
    assert proc.returncode == 0, (proc.returncode, proc.stderr[-800:])  # not SIGBUS, SIGSEGV or an error
    assert proc.stdout.split() == ["c", EXPECTED]
    assert "rebuilding" in proc.stderr
    assert lib.read_bytes() == good  # healed: the same library as the first build


@pytest.mark.parametrize("where", ["file", "proc", "read-only"])
def test_an_unusable_cache_falls_back_to_the_serialised_functions_with_one_warning(tmp_path, tiny, where):
    if where == "file":
        cache = tmp_path / "cache"
        cache.write_text("a file where the cache folder should be\n")
    elif where == "proc":
        cache = Path("/proc/x")
    else:
        cache = tmp_path / "ro"
        cache.mkdir()
        mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", "ro,size=64k", "tmpfs", str(cache)],
                                 capture_output=True)
        if mounted.returncode != 0:
            cache.chmod(0o555)
            if os.access(cache, os.W_OK):
                pytest.skip("cannot make a read-only folder here (root without mount)")
    try:
        proc = probe(cache, tiny, CC=GCC or "cc")
    finally:
        if where == "read-only":
            subprocess.run(["umount", str(cache)], capture_output=True)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split() == ["serialized", EXPECTED]
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "warning" in lines[0] and "serialised" in lines[0], proc.stderr


def test_an_unusable_cache_is_an_error_when_the_c_backend_is_demanded(tmp_path, tiny):
    (tmp_path / "cache").write_text("not a folder\n")
    proc = probe(tmp_path / "cache", tiny, CC=GCC or "cc", SIPCTL_BACKEND="c")
    assert proc.returncode != 0 and "SIPCTL_BACKEND=c" in proc.stderr


@pytest.mark.parametrize("backend", ["c", "serialized"])
def test_edited_generated_code_is_refused_with_one_line_that_says_make_derive(tmp_path, tiny, backend):
    edited = tmp_path / "generated"
    shutil.copytree(tiny, edited)
    name = "sipctl_generated.c" if backend == "c" else "sipctl_generated.casadi"
    text = (edited / name).read_text()
    (edited / name).write_text(text.replace("3.", "4.", 1) if "3." in text else text + " ")  # one edit
    proc = probe(tmp_path / "cache", edited, CC=GCC or "cc", SIPCTL_BACKEND=backend)
    assert proc.returncode != 0 and EXPECTED not in proc.stdout  # nothing ran
    assert "does not match its manifest" in proc.stderr and "make derive" in proc.stderr
    assert not libraries(tmp_path / "cache")  # and nothing was compiled


def test_the_cli_refuses_edited_generated_code_with_exit_2(tmp_path):
    edited = tmp_path / "generated"
    shutil.copytree(ROOT / "generated", edited)
    with open(edited / "sipctl_generated.c", "r+b") as fh:  # a one-byte edit
        fh.seek(1000)
        byte = fh.read(1)
        fh.seek(1000)
        fh.write(b"X" if byte != b"X" else b"Y")
    proc = subprocess.run([sys.executable, "-m", "sipctl", "equilibria", "--json"], capture_output=True,
                          text=True, cwd=ROOT, env=env_for(tmp_path / "cache", edited), timeout=120)
    assert proc.returncode == 2, proc.stderr
    [line] = proc.stderr.strip().splitlines()
    assert "make derive" in line and proc.stdout == ""


@needs_cc
def test_cc_may_be_a_command_line_and_keys_the_cache(tmp_path, tiny):
    log = tmp_path / "cc.log"
    wrapper = tmp_path / "logcc"
    wrapper.write_text(f'#!/bin/sh\necho "$@" >> {log}\nexec "$@"\n')
    wrapper.chmod(0o755)
    cache = tmp_path / "cache"
    for cc in (f"{wrapper} {GCC} -O0", f"{GCC} -O1"):
        proc = probe(cache, tiny, CC=cc)
        assert proc.returncode == 0 and proc.stdout.split() == ["c", EXPECTED], proc.stderr
    assert "-O0" in log.read_text()  # the wrapper ran the compiler with the extra flag
    assert len(libraries(cache)) == 2  # two commands, two cache entries


@needs_cc
def test_gcc_compiles_in_parallel_and_a_compiler_that_refuses_it_compiles_without(tmp_path, tiny):
    """GCC gets -flto=auto (its partitions on every core); a GCC-named compiler that fails
    with it is run again without it, and the library works either way."""
    if not generated._is_gcc([GCC]):
        pytest.skip(f"{GCC} is not GCC")
    proc = probe(tmp_path / "lto", tiny, CC=GCC)
    assert proc.returncode == 0 and proc.stdout.split() == ["c", EXPECTED], proc.stderr
    [record] = (tmp_path / "lto").rglob(generated.BUILD_RECORD)
    assert "-flto=auto" in json.loads(record.read_text())["command"]
    refusing = tmp_path / "old-gcc"  # as an old GCC: "unrecognized option"
    refusing.write_text(f'#!/bin/sh\nfor a; do [ "$a" = -flto=auto ] && {{ echo "error: -flto=auto" >&2; '
                        f'exit 1; }}; done\nexec {GCC} "$@"\n')
    refusing.chmod(0o755)
    proc = probe(tmp_path / "plain", tiny, CC=str(refusing))
    assert proc.returncode == 0 and proc.stdout.split() == ["c", EXPECTED], proc.stderr
    assert "warning" not in proc.stderr  # the fallback is silent: nothing the user must do
    [record] = (tmp_path / "plain").rglob(generated.BUILD_RECORD)
    assert "-flto" not in json.loads(record.read_text())["command"]


def test_the_cache_key_is_the_hash_of_source_command_and_flags(monkeypatch):
    key = generated.build_key(["/usr/bin/gcc"])
    assert key != generated.build_key(["/usr/bin/gcc", "-O0"])
    monkeypatch.setattr(generated, "C_FLAGS", (*generated.C_FLAGS, "-march=native"))
    assert key != generated.build_key(["/usr/bin/gcc"])


def _slow_compiler(tmp_path: Path, seconds: float) -> tuple[Path, Path]:
    """A compiler that logs each call, marks that it started, and takes ``seconds``."""
    log, wrapper = tmp_path / "calls.log", tmp_path / "slowcc"
    wrapper.write_text(f'#!/bin/sh\necho call >> {log}\nsleep {seconds}\nexec {GCC} "$@"\n')
    wrapper.chmod(0o755)
    return wrapper, log


@needs_cc
@pytest.mark.parametrize("next_compiler", ["same", "other"])
def test_a_compile_killed_with_sigkill_leaves_no_build_folder_behind(tmp_path, tiny, next_compiler):
    wrapper, log = _slow_compiler(tmp_path, 30)
    cache = tmp_path / "cache"
    victim = subprocess.Popen([sys.executable, "-c", PROBE], cwd=ROOT,
                              env=env_for(cache, tiny, CC=str(wrapper)),
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                              start_new_session=True)
    try:
        deadline = time.monotonic() + 60
        while not log.exists() and time.monotonic() < deadline:
            time.sleep(0.05)
        assert log.exists(), "the compile never started"
    finally:
        os.killpg(victim.pid, signal.SIGKILL)
        victim.wait()
    leftovers = [p for p in cache.rglob("*") if p.is_dir() and p.parent != cache]
    assert leftovers  # the kill did leave a build folder
    if next_compiler == "same":
        _slow_compiler(tmp_path, 0)  # the same command (the same cache entry), now quick
    proc = probe(cache, tiny, CC=str(wrapper) if next_compiler == "same" else GCC)
    assert proc.returncode == 0 and proc.stdout.split() == ["c", EXPECTED], proc.stderr
    assert [p for p in cache.rglob("*") if p.is_dir() and p.parent != cache] == []


@needs_cc
def test_concurrent_first_runs_compile_once_and_the_others_wait(tmp_path, tiny):
    wrapper, log = _slow_compiler(tmp_path, 1.5)
    cache = tmp_path / "cache"
    procs = [subprocess.Popen([sys.executable, "-c", PROBE], cwd=ROOT, text=True,
                              env=env_for(cache, tiny, CC=str(wrapper)), stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE) for _ in range(3)]
    results = [(p.wait(timeout=120), p.stdout.read(), p.stderr.read()) for p in procs]
    for code, out, err in results:
        assert code == 0 and out.split() == ["c", EXPECTED], err
    assert log.read_text().count("call") == 1
    assert len(libraries(cache)) == 1


def test_the_cached_library_is_read_only_for_a_verified_warm_cache(built, tmp_path, tiny):
    """A warm, verified cache is used without writing to it (a read-only cache works)."""
    cache = tmp_path / "cache"
    shutil.copytree(built, cache)
    before = {p: p.stat().st_mtime_ns for p in cache.rglob("*")}
    proc = probe(cache, tiny, CC=GCC or "cc")
    assert proc.returncode == 0 and proc.stdout.split()[0] == ("c" if GCC else "serialized"), proc.stderr
    assert proc.stderr == ""
    assert {p: p.stat().st_mtime_ns for p in cache.rglob("*")} == before
    assert all(not stat.S_ISDIR(p.stat().st_mode) or p.parent == cache for p in cache.rglob("*"))
