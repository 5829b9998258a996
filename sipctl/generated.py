"""Load the functions that ``make derive`` wrote into ``generated/``.

The C library is compiled once (``-O2``) into a cache outside the source tree, keyed by the
manifest's content hash, and reused; with no C compiler on the path the runtime falls back
to CasADi's serialised functions with a one-line warning. Nothing here knows the model:
every number comes from a generated function.

Environment: ``SIPCTL_GENERATED`` (folder with the manifest), ``SIPCTL_CACHE`` (compile
cache, default ``$XDG_CACHE_HOME/sipctl``), ``SIPCTL_BACKEND`` (``c`` or ``serialized``),
``CC`` (the compiler).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
from functools import cache
from pathlib import Path

import casadi as ca

C_FLAGS = ("-O2", "-shared", "-fPIC", "-pthread", "-Wno-int-conversion")


class GeneratedCodeError(RuntimeError):
    """The generated code is missing, stale or cannot be built."""


def generated_dir() -> Path:
    """The folder holding ``manifest.json`` (``SIPCTL_GENERATED`` overrides)."""
    env = os.environ.get("SIPCTL_GENERATED")
    path = Path(env) if env else Path(__file__).resolve().parents[1] / "generated"
    if not (path / "manifest.json").is_file():
        raise GeneratedCodeError(f"no generated code in {path}: run `make derive`")
    return path


@cache
def manifest() -> dict:
    """The manifest written by ``python -m derive``."""
    return json.loads((generated_dir() / "manifest.json").read_text())


def cache_dir() -> Path:
    """Where compiled libraries live (outside the source tree)."""
    env = os.environ.get("SIPCTL_CACHE")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "sipctl"


def find_compiler() -> str | None:
    """``$CC`` if set, else the first of ``cc``, ``gcc``, ``clang`` on the path."""
    candidates = [os.environ["CC"]] if os.environ.get("CC") else ["cc", "gcc", "clang"]
    for name in candidates:
        found = shutil.which(name)
        if found:
            return found
    return None


def compiled_library(compiler: str) -> Path:
    """Compile the generated C once per content hash; return the shared library."""
    man = manifest()
    target = cache_dir() / man["content_hash"][:16] / "libsipctl_generated.so"
    if target.is_file():
        return target
    target.parent.mkdir(parents=True, exist_ok=True)
    source = generated_dir() / man["c_library"]
    print(f"sipctl: compiling generated code once into {target.parent} ...", file=sys.stderr)
    with tempfile.TemporaryDirectory(dir=target.parent) as tmp:
        partial = Path(tmp) / target.name
        proc = subprocess.run([compiler, *C_FLAGS, str(source), "-o", str(partial), "-lm"],
                              capture_output=True, text=True)
        if proc.returncode != 0:
            raise GeneratedCodeError(f"{compiler} failed on {source}:\n{proc.stderr[-2000:]}")
        os.replace(partial, target)  # atomic: concurrent processes never see half a library
    return target


@cache
def backend() -> str:
    """``'c'`` (compiled generated C) or ``'serialized'`` (CasADi's virtual machine)."""
    choice = os.environ.get("SIPCTL_BACKEND", "").lower()
    if choice in ("serialized", "serialised"):
        return "serialized"
    if find_compiler() is None:
        if choice == "c":
            raise GeneratedCodeError("SIPCTL_BACKEND=c but no C compiler (cc, gcc, clang) found")
        print("sipctl: warning: no C compiler found; using the serialised CasADi functions "
              "(slower)", file=sys.stderr)
        return "serialized"
    return "c"


@cache
def _serialized() -> dict[str, ca.Function]:
    man = manifest()
    text = (generated_dir() / man["serialized"]).read_text()
    funcs = ca.StringDeserializer(text).unpack()
    return dict(zip(man["order"], funcs, strict=True))


def load(name: str, which: str) -> ca.Function:
    """Function ``name`` from one backend: ``'c'`` or ``'serialized'``."""
    if name not in manifest()["functions"]:
        raise KeyError(f"no generated function {name!r}")
    if which == "c":
        compiler = find_compiler()
        if compiler is None:
            raise GeneratedCodeError("no C compiler (cc, gcc, clang) found")
        return ca.external(name, str(compiled_library(compiler)))
    return _serialized()[name]


@cache
def function(name: str) -> ca.Function:
    """The generated CasADi function ``name`` (see ``manifest.json`` for the list)."""
    return load(name, backend())


# What derive/quadrature_study.py verified before the manifest recorded it (|theta0| <= 4 pi,
# |theta1| <= 8 pi, moments to 1.4e-15); a manifest with "verified_domain" overrides it.
_DEFAULT_DOMAIN = {"theta0": 4 * 3.141592653589793, "theta1": 8 * 3.141592653589793,
                   "max_abs_error": 1.4e-15, "error_outside": "1e-6 (B, G) and 1e-5 (C) near [24.6, 83.1]"}


def verified_domain() -> dict:
    """The box ``|theta0| <= theta0``, ``|theta1| <= theta1`` on which the generated backbone
    quadrature is verified to round-off, with its error bound (from the manifest)."""
    return {**_DEFAULT_DOMAIN, **manifest().get("quadrature", {}).get("verified_domain", {})}
