"""Load the functions that ``make derive`` wrote into ``generated/``.

Before anything is used, the generated sources (C, header, CasADi's serialisation) are
checked against the manifest's ``content_hash``: edited or stale code is refused with one
line that says to run ``make derive``.

The C library is compiled once into a cache outside the source tree, in a folder named by
the hash of what is compiled (the C source and header, the compiler command and
:data:`C_FLAGS`); the build records the library's SHA-256 in ``build.json`` beside it, and
every process checks the library against that record before loading it. A library that does
not match (truncated, overwritten, another file) is rebuilt. Concurrent first runs compile
once: the others wait on a lock file. Build folders left by a killed compile are removed.
With no C compiler, a failing compile or an unusable cache folder the runtime falls back to
CasADi's serialised functions with one warning line. Nothing here knows the model: every
number comes from a generated function.

Environment: ``SIPCTL_GENERATED`` (folder with the manifest), ``SIPCTL_CACHE`` (compile
cache, default ``$XDG_CACHE_HOME/sipctl``), ``SIPCTL_BACKEND`` (``c`` or ``serialized``),
``CC`` (the compiler, a command line as for ``make``: ``CC="ccache gcc"``).
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import json
import os
import shlex
import shutil
import subprocess
import tempfile
import time
from collections.abc import Callable, Iterator
from functools import cache
from pathlib import Path

import casadi as ca

from sipctl.errors import CacheUnusable, GeneratedCodeError
from sipctl.io import file_sha256
from sipctl.log import logger

C_FLAGS = ("-O2", "-shared", "-fPIC", "-pthread", "-Wno-int-conversion")
# GCC only: link-time optimisation in parallel jobs, one per core. The generated C is one
# translation unit of 3.5 MB; with -flto=auto GCC optimises and emits it in partitions on all
# cores: 27.8 s instead of 48.8 s on 2 cores here, for a library of the same code (callgrind:
# 69.5 M against 68.7 M instructions for three paper runs). A compiler that refuses it
# compiles again without (the build record keeps the command that worked); the cache key
# (:func:`build_key`) does not depend on it.
PARALLEL_FLAGS = ("-flto=auto",)
LIBRARY = "libsipctl_generated.so"
BUILD_RECORD = "build.json"
BUILD_PREFIX = ".build-"  # temporary build folders inside a cache entry
LOCK_WAIT_S = 900.0  # how long a process waits for another one's compile


def _reason(err: OSError) -> str:
    return err.strerror or str(err)


def generated_dir() -> Path:
    """The folder holding ``manifest.json``: ``SIPCTL_GENERATED`` if set, else the generated code
    an installed sipctl carries (the package data ``sipctl/_generated``, from a wheel), else the
    checkout's ``generated/`` (a source tree or an editable install)."""
    env = os.environ.get("SIPCTL_GENERATED")
    package = Path(__file__).resolve().parents[1]
    candidates = [Path(env)] if env else [package / "_generated", package.parent / "generated"]
    for path in candidates:
        if (path / "manifest.json").is_file():
            return path
    raise GeneratedCodeError(f"no generated code (manifest.json) in {' or '.join(map(str, candidates))}: "
                             "run `make derive`")


@cache
def manifest() -> dict:
    """The manifest written by ``python -m derive``."""
    return _read_manifest(generated_dir())


def _read_manifest(folder: Path) -> dict:
    """``folder/manifest.json``, checked to be a manifest of generated code."""
    path = folder / "manifest.json"
    try:
        man = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise GeneratedCodeError(f"cannot read {path} ({err}): run `make derive`") from None
    if not isinstance(man, dict) or not all(k in man for k in ("content_hash", "c_library", "serialized",
                                                               "order", "functions")):
        raise GeneratedCodeError(f"{path} is not a sipctl manifest: run `make derive`")
    return man


def _sources(folder: Path | None = None, man: dict | None = None) -> list[Path]:
    """The generated files the manifest's ``content_hash`` covers, in its order (C, header,
    serialisation; ``derive/codegen.py``); of ``generated/`` unless ``folder`` (a member's,
    with its manifest ``man``) is given."""
    man, folder = (manifest(), generated_dir()) if folder is None else (man, folder)
    c = folder / man["c_library"]
    return [c, c.with_suffix(".h"), folder / man["serialized"]]


@cache
def verified_sources() -> str:
    """Check ``generated/`` against the manifest's ``content_hash`` (SHA-256 of the C source,
    the header and the serialisation); return the SHA-256 of the C source and header, which
    is what the compiler sees. Edited, stale or missing files raise
    :class:`GeneratedCodeError` ("run `make derive`")."""
    return _verify(generated_dir(), manifest())


def _verify(folder: Path, man: dict) -> str:
    """:func:`verified_sources` for the generated ``folder`` with its manifest ``man``."""
    content, compiled = hashlib.sha256(), hashlib.sha256()
    for i, path in enumerate(_sources(folder, man)):
        try:
            data = path.read_bytes()
        except OSError as err:
            raise GeneratedCodeError(f"cannot read generated file {path} ({_reason(err)}): "
                                     "run `make derive`") from None
        content.update(data)
        if i < 2:
            compiled.update(data)
    if content.hexdigest() != man["content_hash"]:
        raise GeneratedCodeError(f"the generated code in {folder} does not match its manifest "
                                 "(edited or stale): run `make derive`")
    return compiled.hexdigest()


def cache_dir() -> Path:
    """Where compiled libraries live (outside the source tree)."""
    env = os.environ.get("SIPCTL_CACHE")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "sipctl"


def find_compiler() -> list[str] | None:
    """The compiler command: ``$CC`` if set (a command line, split as the shell would:
    ``ccache gcc``, ``gcc -O0``), else the first of ``cc``, ``gcc``, ``clang`` on the path;
    ``None`` if there is none. The program is resolved to its full path."""
    env = os.environ.get("CC", "").strip()
    if env:
        try:
            argv = shlex.split(env)
        except ValueError:
            return None
        candidates = [argv]
    else:
        candidates = [[name] for name in ("cc", "gcc", "clang")]
    for argv in candidates:
        found = shutil.which(argv[0])
        if found:
            return [found, *argv[1:]]
    return None


def build_key(compiler: list[str]) -> str:
    """SHA-256 of what is compiled: the C source and header, the compiler command and the
    flags. The cache folder is named by its first 16 hex digits."""
    record = {"sources": verified_sources(), "command": [*compiler, *C_FLAGS, "-lm"]}
    return hashlib.sha256(json.dumps(record, sort_keys=True).encode()).hexdigest()


def _library_ok(folder: Path, key: str) -> bool:
    """Is ``folder`` holding the library built for ``key``, byte for byte as recorded?"""
    try:
        record = json.loads((folder / BUILD_RECORD).read_text())
        return (isinstance(record, dict) and record.get("key") == key
                and record.get("library_sha256") == file_sha256(folder / LIBRARY))
    except (OSError, ValueError):
        return False


@contextlib.contextmanager
def _locked(path: Path) -> Iterator[None]:
    """Hold an exclusive ``flock`` on ``path`` (created if needed); the kernel releases it when
    the holder exits, even after kill -9, so a lock is never stale."""
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
    try:
        deadline = time.monotonic() + LOCK_WAIT_S
        told = False
        while True:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except BlockingIOError:
                if not told:
                    logger.info("waiting for another process compiling into %s ...", path.parent)
                    told = True
                if time.monotonic() > deadline:
                    raise CacheUnusable(f"another process has held {path} for more than "
                                        f"{LOCK_WAIT_S:g} s") from None
                time.sleep(0.1)
        yield
    finally:
        os.close(fd)  # releases the lock


def _remove_builds(entry: Path) -> None:
    for build in entry.glob(f"{BUILD_PREFIX}*"):
        if build.is_dir() and not build.is_symlink():
            shutil.rmtree(build, ignore_errors=True)


def _remove_stale_builds(folder: Path) -> None:
    """Remove build folders that no live compile owns (a kill -9 during a compile leaves
    one): those in ``folder``, whose lock this process holds, and those of every other cache
    entry whose lock is free."""
    _remove_builds(folder)
    try:
        others = [e for e in folder.parent.iterdir() if e != folder and not e.is_symlink() and e.is_dir()]
    except OSError:
        return
    for entry in others:
        if not any(entry.glob(f"{BUILD_PREFIX}*")):
            continue
        try:
            fd = os.open(entry / ".lock", os.O_RDWR)
        except OSError:
            continue
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            _remove_builds(entry)
        except OSError:
            pass  # a compile is running there
        finally:
            os.close(fd)


def _compile(compiler: list[str], folder: Path, key: str, write_source: Callable[[Path], Path],
             sources_sha256: str) -> None:
    """Compile the source that ``write_source(build)`` names (and may write into ``build``) in a
    fresh build folder, record the library's hash, move both into place.

    One build folder, removed by ``shutil.rmtree`` whatever happens. Not a
    ``TemporaryDirectory``: when the cache turns read-only mid-compile, its cleanup on Python
    3.11 retries the folder it cannot remove without end (``RecursionError``). A folder that
    cannot be removed then is removed by the next compile into this cache
    (:func:`_remove_stale_builds`)."""
    logger.info("compiling generated code once into %s ...", folder)
    build = Path(tempfile.mkdtemp(prefix=BUILD_PREFIX, dir=folder))
    try:
        source = write_source(build)
        lib = build / LIBRARY
        attempts = [PARALLEL_FLAGS, ()] if _is_gcc(compiler) else [()]
        for extra in attempts:
            command = [*compiler, *C_FLAGS, *extra, str(source), "-o", str(lib), "-lm"]
            try:
                proc = subprocess.run(command, capture_output=True, text=True, errors="replace")
            except OSError as err:
                raise CacheUnusable(f"cannot run the C compiler {shlex.join(compiler)}: "
                                    f"{_reason(err)}") from None
            if proc.returncode == 0 and lib.is_file():
                break
        else:
            last = (proc.stderr.strip().splitlines() or ["no output"])[-1][:300]
            raise CacheUnusable(f"the C compiler {shlex.join(compiler)} failed on {source.name} "
                                f"(exit {proc.returncode}: {last})")
        record = {"key": key, "library_sha256": file_sha256(lib), "command": shlex.join(command),
                  "sources_sha256": sources_sha256, "casadi": ca.__version__}
        (build / BUILD_RECORD).write_text(json.dumps(record, indent=1) + "\n")
        # The library first, then its record: a reader that sees the new record before the
        # new library finds a mismatch, waits for the lock and checks again.
        os.replace(lib, folder / LIBRARY)
        os.replace(build / BUILD_RECORD, folder / BUILD_RECORD)
    finally:
        shutil.rmtree(build, ignore_errors=True)


def _is_gcc(compiler: list[str]) -> bool:
    """Does ``compiler`` name GCC (``gcc``, or ``cc`` that links to it, maybe after a wrapper:
    ``ccache cc``)? Told by the names, each looked up on the ``PATH`` and its links followed, not
    by running it; a wrong guess costs one failed attempt (see :data:`PARALLEL_FLAGS`)."""
    names = [name for arg in compiler if not arg.startswith("-")
             for name in (Path(arg).name, Path(os.path.realpath(shutil.which(arg) or arg)).name)]
    return any("gcc" in name for name in names) and not any("clang" in name for name in names)


def _compiler() -> list[str]:
    """:func:`find_compiler`'s command, or :class:`CacheUnusable` saying why there is none."""
    found = find_compiler()
    if found is None:
        cc = os.environ.get("CC", "").strip()
        raise CacheUnusable(f"the compiler of CC={cc!r} was not found" if cc else
                            "no C compiler found (cc, gcc, clang; or set CC)")
    return found


def _backend_choice() -> str:
    """``SIPCTL_BACKEND``: ``'c'``, ``'serialized'`` (also spelt ``serialised``) or ``''``."""
    choice = os.environ.get("SIPCTL_BACKEND", "").lower()
    return "serialized" if choice == "serialised" else choice


def _external(name: str, library: Path) -> ca.Function:
    """Function ``name`` of the compiled ``library``; :class:`CacheUnusable` in one line."""
    try:
        return ca.external(name, str(library))
    except RuntimeError as err:
        first = str(err).strip().splitlines()[0] if str(err).strip() else "unknown error"
        raise CacheUnusable(f"cannot load {name} from {library}: {first}") from None


def _cached_build(folder: Path, key: str, compiler: list[str], write_source: Callable[[Path], Path],
                  sources_sha256: str) -> Path:
    """The library of cache entry ``folder`` built for ``key``: checked against its build
    record, else (re)built under the entry's lock from the source that ``write_source(dir)``
    puts into ``dir``. Raises :class:`CacheUnusable` when the compile fails or the cache
    folder cannot be used."""
    if _library_ok(folder, key):
        return folder / LIBRARY
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with _locked(folder / ".lock"):
            if _library_ok(folder, key):  # another process built it while this one waited
                return folder / LIBRARY
            if (folder / LIBRARY).exists():
                logger.info("the library in %s does not match its build record; rebuilding", folder)
            _remove_stale_builds(folder)
            _compile(compiler, folder, key, write_source, sources_sha256)
    except OSError as err:  # a file where the folder should be, read-only, full, /proc/... (also mid-compile)
        raise CacheUnusable(f"cannot use the compile cache {folder}: {_reason(err)}") from None
    if not _library_ok(folder, key):
        raise CacheUnusable(f"the library compiled into {folder} does not match its build record")
    return folder / LIBRARY


def compiled_library(compiler: list[str] | None = None) -> Path:
    """The shared library of the generated C, compiled on first use (see the module
    docstring): checked against its build record, rebuilt when it does not match.
    Raises :class:`CacheUnusable` when there is no compiler, it fails, or the cache folder
    cannot be used."""
    compiler = compiler or _compiler()
    key = build_key(compiler)
    return _cached_build(cache_dir() / key[:16], key, compiler,
                         lambda _tmp: generated_dir() / manifest()["c_library"], verified_sources())


@cache
def _library() -> Path:
    return compiled_library()


_SET_UP_S = [0.0]  # seconds the first backend() took: sources checked, the C compiled or found


def set_up_time() -> float:
    """How long this process spent making the generated code ready (:func:`backend`'s first
    call: the sources checked, the C compiled or found in the cache), wherever that happened:
    the one-time cost no run's wall time includes."""
    return _SET_UP_S[0]


@cache
def backend() -> str:
    """``'c'`` (compiled generated C) or ``'serialized'`` (CasADi's virtual machine).

    The generated sources are checked first (refused if edited or stale, whatever the
    backend). ``SIPCTL_BACKEND=c`` makes a missing compiler or an unusable cache an error;
    otherwise the serialised functions stand in, with one warning line. Its time is
    :func:`set_up_time`."""
    start = time.perf_counter()
    try:
        return _backend()
    finally:
        _SET_UP_S[0] = time.perf_counter() - start


def _backend() -> str:
    verified_sources()
    choice = _backend_choice()
    if choice == "serialized":
        return "serialized"
    try:
        _library()
    except CacheUnusable as err:
        if choice == "c":
            raise GeneratedCodeError(f"SIPCTL_BACKEND=c but {err}") from None
        logger.warning("%s; using the serialised CasADi functions (slower)", err)
        return "serialized"
    return "c"


@cache
def _serialized() -> dict[str, ca.Function]:
    verified_sources()
    return _deserialize(generated_dir(), manifest())


def _deserialize(folder: Path, man: dict) -> dict[str, ca.Function]:
    text = (folder / man["serialized"]).read_text()
    funcs = ca.StringDeserializer(text).unpack()
    return dict(zip(man["order"], funcs, strict=True))


def load(name: str, which: str) -> ca.Function:
    """Function ``name`` from one backend: ``'c'`` or ``'serialized'``."""
    if name not in manifest()["functions"]:
        raise KeyError(f"no generated function {name!r}")
    if which == "c":
        try:
            return _external(name, _library())
        except CacheUnusable as err:
            raise GeneratedCodeError(str(err)) from None
    return _serialized()[name]


_RUNTIME: dict[str, dict[str, ca.Function]] = {}  # built at run time (sipctl.laws): namespace -> name -> fn
NAMESPACE_SEP = ":"  # in neither a namespace nor a CasADi function name


def qualified(namespace: str, name: str) -> str:
    """The name under which :func:`function` finds run-time function ``name`` of ``namespace``:
    ``<namespace>:<name>``. Neither part may hold a ``:`` (CasADi names never do), so two
    namespaces never share a name, whatever their functions are called, and no run-time name is
    one of ``generated/``."""
    if not namespace or NAMESPACE_SEP in namespace or NAMESPACE_SEP in name:
        raise ValueError(f"a run-time function needs a namespace and a name without {NAMESPACE_SEP!r}, "
                         f"got {namespace!r} and {name!r}")
    return f"{namespace}{NAMESPACE_SEP}{name}"


def register(namespace: str, functions: dict[str, ca.Function]) -> dict[str, str]:
    """Make ``functions`` (built at run time, e.g. by :func:`runtime_library`) answer to
    :func:`function` under ``qualified(namespace, name)``, as the generated ones do under their
    names; returns ``{name: qualified name}``. A namespace holds one set of functions:
    registering it again replaces them all, and leaves every other namespace as it was."""
    names = {name: qualified(namespace, name) for name in functions}
    _RUNTIME[namespace] = dict(functions)
    return names


def function(name: str) -> ca.Function:
    """The CasADi function ``name``: one that ``make derive`` generated (see ``manifest.json``
    for the list); for ``<member>/<name>`` (:func:`member_qualified`) one of a member of the family
    of models, ``generated/<member>/``; or, for ``<namespace>:<name>`` (:func:`qualified`), one
    that :func:`register` added."""
    namespace, sep, local = name.partition(NAMESPACE_SEP)
    if not sep:
        member, slash, own = name.partition(MEMBER_SEP)
        return _member_function(member, own) if slash else _generated_function(name)
    found = _RUNTIME.get(namespace, {}).get(local)
    if found is None:
        raise KeyError(f"no run-time function {local!r} in namespace {namespace!r}")
    return found


@cache
def _generated_function(name: str) -> ca.Function:
    return load(name, backend())


def runtime_library(name: str, functions: list[ca.Function]) -> dict[str, ca.Function]:
    """``functions`` (built at run time, e.g. a user's control law with its integrators) as
    compiled C: generated by ``casadi.CodeGenerator``, compiled once into the compile cache
    under ``<name>-<hash>``, keyed, like the generated library, by the SHA-256 of the C and of
    the compiler command, and checked against its build record at every load. Without a
    compiler, with an unusable cache, or with ``SIPCTL_BACKEND=serialized`` the functions
    are returned as they are (CasADi's virtual machine, slower), with one warning line."""
    if _backend_choice() == "serialized":
        return {f.name(): f for f in functions}
    try:
        try:
            with tempfile.TemporaryDirectory() as tmp:
                gen = ca.CodeGenerator(f"{name}.c", {"with_header": False})
                for f in functions:
                    gen.add(f)
                source = Path(gen.generate(tmp + os.sep))
                text = source.read_bytes()
        except OSError as err:  # a full or read-only temporary folder
            raise CacheUnusable(f"cannot write the C of {name} into {tempfile.gettempdir()}: "
                                f"{_reason(err)}") from None
        compiler = _compiler()
        sha = hashlib.sha256(text).hexdigest()
        key = hashlib.sha256(json.dumps({"source": sha, "command": [*compiler, *C_FLAGS, "-lm"]},
                                        sort_keys=True).encode()).hexdigest()

        def write(tmp_dir: Path) -> Path:
            path = tmp_dir / f"{name}.c"
            path.write_bytes(text)
            return path

        library = _cached_build(cache_dir() / f"{name}-{key[:16]}", key, compiler, write, sha)
        return {f.name(): _external(f.name(), library) for f in functions}
    except CacheUnusable as err:
        if _backend_choice() == "c":
            raise GeneratedCodeError(f"SIPCTL_BACKEND=c but {err}") from None
        logger.warning("%s; running %s on CasADi's virtual machine (slower)", err, name)
        return {f.name(): f for f in functions}


# --- the members of the family of models (issue 21): generated/<member>/ ------------------------

MEMBER_SEP = "/"  # <member>/<function>: in no CasADi function name, no member name


def member_names() -> tuple[str, ...]:
    """The members of the family with a folder of their own in ``generated/`` (each a
    ``generated/<member>/manifest.json`` written by ``python -m derive --model <member>``), sorted.
    An installed wheel carries only ``generated/`` itself, the default model."""
    try:
        found = [p.name for p in generated_dir().iterdir()
                 if p.is_dir() and MEMBER_SEP not in p.name and NAMESPACE_SEP not in p.name
                 and (p / "manifest.json").is_file()]
    except OSError:
        return ()
    return tuple(sorted(found))


def member_qualified(member: str, name: str) -> str:
    """The name under which :func:`function` finds generated function ``name`` of ``member``."""
    return f"{member}{MEMBER_SEP}{name}"


@cache
def member_manifest(member: str) -> dict:
    """``generated/<member>/manifest.json`` (:func:`member_names`)."""
    if member not in member_names():
        raise GeneratedCodeError(f"no generated model {member!r} in {generated_dir()}: run "
                                 f"`make derive MODEL={member}`")
    return _read_manifest(generated_dir() / member)


@cache
def _member_sources(member: str) -> str:
    """The member's folder checked against its manifest's ``content_hash`` (:func:`verified_sources`)."""
    return _verify(generated_dir() / member, member_manifest(member))


@cache
def _member_library(member: str) -> Path:
    """The member's generated C, compiled once into the compile cache under ``<member>-<key>``
    (keyed, like ``generated/``'s, by its C and header and the compiler command)."""
    compiler = _compiler()
    record = {"sources": _member_sources(member), "command": [*compiler, *C_FLAGS, "-lm"]}
    key = hashlib.sha256(json.dumps(record, sort_keys=True).encode()).hexdigest()
    folder, man = generated_dir() / member, member_manifest(member)
    return _cached_build(cache_dir() / f"{member}-{key[:16]}", key, compiler,
                         lambda _tmp: folder / man["c_library"], _member_sources(member))


@cache
def member_backend(member: str) -> str:
    """:func:`backend` for ``member``: its C compiled once, or its serialised functions with one
    warning line (``SIPCTL_BACKEND`` chooses as for ``generated/``)."""
    _member_sources(member)
    choice = _backend_choice()
    if choice == "serialized":
        return "serialized"
    try:
        _member_library(member)
    except CacheUnusable as err:
        if choice == "c":
            raise GeneratedCodeError(f"SIPCTL_BACKEND=c but {err}") from None
        logger.warning("%s; using the serialised CasADi functions of %s (slower)", err, member)
        return "serialized"
    return "c"


@cache
def _member_serialized(member: str) -> dict[str, ca.Function]:
    _member_sources(member)
    return _deserialize(generated_dir() / member, member_manifest(member))


@cache
def _member_function(member: str, name: str) -> ca.Function:
    if name not in member_manifest(member)["functions"]:
        raise KeyError(f"no generated function {name!r} of model {member}")
    if member_backend(member) == "c":
        try:
            return _external(name, _member_library(member))
        except CacheUnusable as err:
            raise GeneratedCodeError(str(err)) from None
    return _member_serialized(member)[name]


# What derive/quadrature_study.py verified before the manifest recorded it (|theta0| <= 4 pi,
# |theta1| <= 8 pi, moments to 1.4e-15); a manifest with "verified_domain" overrides it.
_DEFAULT_DOMAIN = {"theta0": 4 * 3.141592653589793, "theta1": 8 * 3.141592653589793,
                   "max_abs_error": 1.4e-15, "error_outside": "1e-6 (B, G) and 1e-5 (C) near [24.6, 83.1]"}


def verified_domain() -> dict:
    """The box ``|theta0| <= theta0``, ``|theta1| <= theta1`` on which the generated backbone
    quadrature is verified to round-off, with its error bound (from the manifest)."""
    return {**_DEFAULT_DOMAIN, **manifest().get("quadrature", {}).get("verified_domain", {})}
