"""Helpers that more than one test module uses; tests import them from here, never from
another test module.

``sipctl(...)`` runs :func:`sipctl.cli.commands.main`, the function the ``sipctl`` script and
``python -m sipctl`` call, in this process with its stdout, stderr and exit code captured (a
subprocess would spend 0.3 s importing NumPy and CasADi each time); ``process=True`` runs
``python -m sipctl`` in a subprocess instead, for what only a process shows (the interpreter's
exit and output, signals, the environment, a command as the README writes it).

``main(...)`` is ``sipctl(...)`` with warnings as errors (RuntimeWarnings, or with
``errors=Warning`` every warning), as ``(exit code, stdout, stderr)``; ``main_every_warning``
is the latter. ``ROOT`` is the checkout (where ``pyproject.toml``, ``README.md``,
``generated/`` and ``sipctl/`` are). ``write_tiny_generated(folder)`` writes a generated folder
of one function (``sip_tiny``, compiled in a fraction of a second) for tests of the compile
cache (``SIPCTL_GENERATED``).
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import os
import subprocess
import sys
import warnings
from pathlib import Path

import casadi as ca

from sipctl.cli import commands as cli

ROOT = Path(__file__).resolve().parents[1]


def sipctl(*args, cwd=None, process: bool = False) -> subprocess.CompletedProcess:
    """``sipctl ARGS`` (in ``cwd``): its exit code, stdout and stderr; see the module docstring."""
    argv = [str(a) for a in args]
    if process:
        return subprocess.run([sys.executable, "-m", "sipctl", *argv], capture_output=True, text=True,
                              cwd=cwd, timeout=120)
    out, err = io.StringIO(), io.StringIO()
    with (contextlib.chdir(cwd or os.getcwd()), contextlib.redirect_stdout(out),
          contextlib.redirect_stderr(err)):
        try:
            code = cli.main(argv)
        except SystemExit as stop:  # argparse: --help, --version (0) and its own errors (2)
            code = stop.code if isinstance(stop.code, int) else 0 if stop.code is None else 1
    return subprocess.CompletedProcess(["sipctl", *argv], code, out.getvalue(), err.getvalue())


def python(code: str, env: dict | None = None, timeout: float | None = None) -> subprocess.CompletedProcess:
    """``python -c CODE`` in a fresh interpreter in the checkout, its output captured: for what
    only a new process shows (what an import loads, the logger's and matplotlib's set-up)."""
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, env=env,
                          timeout=timeout)


def json_of(proc):
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout)  # exactly one JSON object, nothing else on stdout


def assert_one_line_error(proc, fragment, code=2):
    assert proc.returncode == code, (proc.returncode, proc.stdout, proc.stderr)
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert "Traceback" not in proc.stderr and fragment in lines[0], lines[0]


def main(*args, errors: type[Warning] = RuntimeWarning) -> tuple[int, str, str]:
    """``sipctl ARGS`` in this process, with every warning of class ``errors`` (by default every
    RuntimeWarning) an error."""
    with warnings.catch_warnings():
        warnings.simplefilter("error", errors)
        proc = sipctl(*args)
    return proc.returncode, proc.stdout, proc.stderr


def main_every_warning(*args) -> tuple[int, str, str]:
    """``sipctl ARGS`` in this process, with every warning an error (so none can slip out)."""
    return main(*args, errors=Warning)


def write_tiny_generated(folder: Path) -> Path:
    """A generated folder as ``make derive`` writes it (C, header, serialisation, manifest
    with the content hash of ``derive/codegen.py``), holding one function."""
    folder.mkdir(parents=True, exist_ok=True)
    x = ca.SX.sym("x", 2)
    fn = ca.Function("sip_tiny", [x], [3 * ca.sin(x)])
    cg = ca.CodeGenerator("sipctl_generated.c", {"with_header": True})
    cg.add(fn)
    cg.generate(str(folder) + "/")
    serializer = ca.StringSerializer()
    serializer.pack([fn])
    (folder / "sipctl_generated.casadi").write_text(serializer.encode())
    digest = hashlib.sha256()
    for name in ("sipctl_generated.c", "sipctl_generated.h", "sipctl_generated.casadi"):
        digest.update((folder / name).read_bytes())
    manifest = {"content_hash": digest.hexdigest(), "c_library": "sipctl_generated.c",
                "serialized": "sipctl_generated.casadi", "order": ["sip_tiny"],
                "functions": {"sip_tiny": {}}}
    (folder / "manifest.json").write_text(json.dumps(manifest))
    return folder


def load_member(name: str) -> dict[str, ca.Function]:
    """The generated functions of the family's member ``name`` (``generated/<name>/``, issue 21)
    by name, from CasADi's serialisation (no compiler needed)."""
    text = (ROOT / "generated" / name / "sipctl_generated.casadi").read_text()
    return {f.name(): f for f in ca.StringDeserializer(text).unpack()}


def member_manifest(name: str) -> dict:
    """``generated/<name>/manifest.json``."""
    return json.loads((ROOT / "generated" / name / "manifest.json").read_text())
