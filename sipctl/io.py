"""Output files, written atomically and only where a file belongs.

- Every file is written to a unique temporary file in the destination's folder (created
  with ``O_EXCL``, so nothing planted there is followed), flushed to disk and moved into
  place with :func:`os.replace`; on any failure (a full disk, Ctrl-C) the temporary file is
  removed and the old file is left as it was.
- Only regular files are replaced: a path that names a device, a FIFO, a socket or a folder
  is refused. A symbolic link is followed on purpose: the file it points to is replaced and
  the link stays a link.
- A new file gets the permissions the user's umask allows; a replaced file keeps its mode.
- A trajectory and its parameters are a pair: both temporary files are complete before
  either is moved, the two moves happen under the file's lock (:func:`exclusive`), and the
  parameters record the SHA-256 of the data file (``data_sha256``), so a reader can check
  that the two belong together.

Trajectories go to CSV (header ``t,theta0,theta1,dtheta0,dtheta1,tau``) or NPZ (one array per
column, and the parameters as JSON text under ``params``), with the resolved parameters in a
JSON file alongside (``traj.csv`` -> ``traj.params.json``).
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import io as _io
import json
import os
import secrets
import stat
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Protocol

import numpy as np

from sipctl.errors import OutputError

TRAJECTORY_SUFFIXES = (".csv", ".npz")
IMAGE_SUFFIXES = (".png", ".pdf", ".svg", ".eps", ".ps", ".jpg", ".jpeg", ".tif", ".tiff", ".webp")
ANIMATION_SUFFIXES = (".gif", ".mp4")  # .mp4 needs ffmpeg (sipctl.plots.check_animation_path)
ANIMATION_WIDTH_PX = 800  # an animation's default width: 800 x 707 px for the paper's runs (a 720 p slide)


def animation_width(size: int | str | None) -> int:
    """The width of an animation's frames [px] for ``size`` (``None``: :data:`ANIMATION_WIDTH_PX`),
    made even (as H.264 needs), from 160 to 3840; :class:`ParameterError` naming ``size`` otherwise."""
    from sipctl.angles import parse_integer

    if size is None:
        return ANIMATION_WIDTH_PX
    width = parse_integer(size, "size", minimum=160, maximum=3840)
    return width + width % 2
LOCK_WAIT_S = 30.0  # how long a trajectory write waits for another writer of the same file


def _reason(err: OSError) -> str:
    return err.strerror or str(err)


_KINDS = {stat.S_ISDIR: "a directory", stat.S_ISCHR: "a character device", stat.S_ISBLK: "a block device",
          stat.S_ISFIFO: "a FIFO", stat.S_ISSOCK: "a socket"}


def _kind(mode: int) -> str | None:
    """What a non-regular file is, or ``None`` for a regular file."""
    if stat.S_ISREG(mode):
        return None
    return next((name for test, name in _KINDS.items() if test(mode)), "not a regular file")


def target_of(path: str | Path) -> Path:
    """The file a write to ``path`` replaces: ``path`` itself, or, for a symbolic link, the
    file the link points to (followed through every link). The same for a folder that is
    written whole (``sipctl export``) or into (:func:`make_folder`): a link is never replaced."""
    path = Path(path)
    return Path(os.path.realpath(path)) if path.is_symlink() else path


def _target_mode(path: Path) -> tuple[Path, int | None]:
    """``path``'s target (symlinks resolved) and its mode (``None`` if it does not exist);
    :class:`OutputError` if it exists and is not a regular file, or cannot be examined."""
    target = target_of(path)
    try:
        mode = target.stat().st_mode
    except FileNotFoundError:
        return target, None
    except OSError as err:
        raise OutputError(f"cannot write {path}: {_reason(err)}") from None
    if _kind(mode):
        raise OutputError(f"cannot write {path}: it is {_kind(mode)}" +
                          ("" if stat.S_ISDIR(mode) else ", not a regular file"))
    return target, mode


def make_folder(path: str | Path) -> Path:
    """The output folder ``path``, created with its parents if missing; :class:`OutputError` if
    it is something else or cannot be created (``reproduce``, ``assess``, ``yardstick``). A
    symbolic link is that folder (:func:`target_of`; a link to a folder not yet there: the
    folder is created where it points), and stays a link."""
    path = Path(path)
    target = target_of(path)
    if target.exists() and not target.is_dir():
        raise OutputError(f"cannot write into {path}: it is not a directory")
    try:
        target.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise OutputError(f"cannot create {path}: {err.strerror or err}") from None
    return path


def check_suffix(path: str | Path, suffixes: tuple[str, ...]) -> Path:
    """``path`` as a :class:`Path` if its name ends in one of ``suffixes`` (the format it is
    written in), :class:`OutputError` saying which otherwise: the command line's and the Python
    API's one rule (``out="x.txt"`` is not written as an NPZ named ``x.txt``)."""
    path = Path(path)
    if path.suffix.lower() not in suffixes:
        raise OutputError(f"cannot write {path}: the file name must end in {', '.join(suffixes[:-1])}"
                          f"{' or ' if len(suffixes) > 1 else ''}{suffixes[-1]}")
    return path


def check_writable(path: str | Path, suffixes: tuple[str, ...] | None = None) -> Path:
    """``path`` as a :class:`Path` if a regular file can be written there (before any work
    is done), with a name ending in one of ``suffixes`` if given (:func:`check_suffix`);
    :class:`OutputError` with the reason otherwise."""
    path = Path(path)
    target, mode = _target_mode(path)
    if suffixes is not None:
        check_suffix(path, suffixes)
    parent = target.parent if str(target.parent) else Path(".")
    if not parent.is_dir():
        raise OutputError(f"cannot write {path}: folder {parent} does not exist")
    if not os.access(parent, os.W_OK | os.X_OK) or (mode is not None and not os.access(target, os.W_OK)):
        raise OutputError(f"cannot write {path}: permission denied")
    return path


def _stage(path: Path, write: Callable[[Path], None]) -> tuple[Path, Path]:
    """Write a complete temporary file next to ``path``'s target; return ``(tmp, target)``."""
    target, mode = _target_mode(path)  # checked again: the path may have changed since
    folder = target.parent if str(target.parent) else Path(".")
    tmp = folder / f".{target.name}.{secrets.token_hex(6)}.tmp{target.suffix}"
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)  # the umask applies
    except OSError as err:
        raise OutputError(f"cannot write {path}: {_reason(err)}") from None
    os.close(fd)
    try:
        write(tmp)
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        if mode is not None:
            os.chmod(tmp, stat.S_IMODE(mode))  # a replaced file keeps its permissions
    except BaseException as err:
        tmp.unlink(missing_ok=True)
        if isinstance(err, OSError) and not isinstance(err, OutputError):
            raise OutputError(f"cannot write {path}: {_reason(err)}") from None
        raise
    return tmp, target


def _commit(path: Path, tmp: Path, target: Path) -> None:
    try:
        os.replace(tmp, target)
    except OSError as err:
        tmp.unlink(missing_ok=True)
        raise OutputError(f"cannot write {path}: {_reason(err)}") from None


def atomic_write(path: str | Path, write: Callable[[Path], None]) -> Path:
    """Call ``write(tmp)`` on a new temporary file next to ``path`` (same suffix, so writers
    that infer the format from it work), flush it to disk, then move it onto ``path`` (the
    rules are in the module docstring). Returns ``path``."""
    path = Path(path)
    tmp, target = _stage(path, write)
    _commit(path, tmp, target)
    return path


@contextlib.contextmanager
def exclusive(path: str | Path, wait_s: float = 0.0, what: str = "writing") -> Iterator[None]:
    """Hold the lock of output file ``path`` (an ``flock`` on ``.<name>.lock`` beside it,
    removed on release; a lock left by a killed process is free). Waits up to ``wait_s``
    seconds for another holder, then raises :class:`OutputError` naming the file."""
    path = Path(path)
    target = target_of(path)
    lock = (target.parent if str(target.parent) else Path(".")) / f".{target.name}.lock"
    deadline = time.monotonic() + wait_s
    while True:
        try:
            fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o666)
        except OSError as err:
            raise OutputError(f"cannot lock {path}: {_reason(err)}") from None
        try:
            while True:
                try:
                    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                    break
                except BlockingIOError:
                    if time.monotonic() >= deadline:
                        raise OutputError(f"another sipctl process is {what} {path} (lock {lock}); "
                                          "wait for it to finish or choose another output") from None
                    time.sleep(0.005)
            held, now = os.fstat(fd), None
            with contextlib.suppress(FileNotFoundError):
                now = os.stat(lock)
        except BaseException:
            os.close(fd)
            raise
        if now is not None and (now.st_ino, now.st_dev) == (held.st_ino, held.st_dev):
            break  # the lock file is still the one this process locked
        os.close(fd)  # its holder removed it meanwhile: take the new one
    try:
        yield
    finally:
        with contextlib.suppress(OSError):
            os.unlink(lock)
        os.close(fd)


def write_text(path: str | Path, text: str) -> Path:
    return atomic_write(path, lambda tmp: tmp.write_text(text))


def write_json(path: str | Path, obj) -> Path:
    return write_text(path, json.dumps(obj, indent=2, allow_nan=False) + "\n")


def params_path(path: str | Path) -> Path:
    """Where the parameters of a trajectory file go: ``traj.csv`` -> ``traj.params.json``."""
    path = Path(path)
    return path.with_name(f"{path.stem}.params.json")


class Samples(Protocol):
    """What a trajectory file is written from (a :class:`sipctl.simulation.trajectory.Trajectory`):
    its table, the names of the table's columns, and how the run ended."""

    status: str
    message: str

    @property
    def columns(self) -> tuple[str, ...]: ...

    def table(self) -> np.ndarray: ...


def trajectory_table(traj: Samples) -> np.ndarray:
    """``(n, len(columns))``: the columns :attr:`Trajectory.columns`, ``t, theta0, theta1,
    dtheta0, dtheta1, tau`` (and ``tau_law`` for a limited actuator)."""
    return traj.table()


def file_sha256(path: Path) -> str:
    """The SHA-256 of the file at ``path``, read in blocks."""
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def write_trajectory(path: str | Path, traj: Samples, params: dict) -> tuple[Path, Path]:
    """Write ``traj`` to ``path`` (``.csv`` or ``.npz``) and ``params`` next to it as JSON,
    as a pair: either both files are new or neither is (module docstring)."""
    path = check_writable(path, TRAJECTORY_SUFFIXES)
    side = check_writable(params_path(path))
    table = trajectory_table(traj)
    meta = {**params, "status": traj.status, "message": traj.message}
    if path.suffix.lower() == ".csv":
        def write(tmp: Path) -> None:
            buf = _io.StringIO()
            np.savetxt(buf, table, fmt="%.17g", delimiter=",", header=",".join(traj.columns), comments="")
            tmp.write_text(buf.getvalue())
    else:
        cols = dict(zip(traj.columns, table.T, strict=True))
        text = np.array(json.dumps(meta, allow_nan=False))

        def write(tmp: Path) -> None:
            with open(tmp, "wb") as fh:  # a file object: savez adds no suffix
                np.savez(fh, params=text, **cols)
    data_tmp, data_target = _stage(path, write)
    try:
        sidecar = {**meta, "data_file": path.name, "data_sha256": file_sha256(data_tmp)}
        side_text = json.dumps(sidecar, indent=2, allow_nan=False) + "\n"
        side_tmp, side_target = _stage(side, lambda tmp: tmp.write_text(side_text))
    except BaseException:
        data_tmp.unlink(missing_ok=True)
        raise
    try:
        with exclusive(path, wait_s=LOCK_WAIT_S):  # concurrent writers: the last pair wins whole
            _commit(path, data_tmp, data_target)
            _commit(side, side_tmp, side_target)
    finally:
        data_tmp.unlink(missing_ok=True)
        side_tmp.unlink(missing_ok=True)
    return path, side


def read_trajectory(path: str | Path) -> np.ndarray:
    """The table of a file written by :func:`write_trajectory`, its columns in the file's order
    (the CSV header; the NPZ's arrays after ``params``: ``t, theta0, theta1, dtheta0, dtheta1, tau``
    and, for a limited actuator, ``tau_law``)."""
    path = Path(path)
    if path.suffix.lower() == ".csv":
        return np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    with np.load(path) as data:
        return np.column_stack([data[c] for c in data.files if c != "params"])


def pair_matches(path: str | Path) -> bool:
    """Do the trajectory file ``path`` and its ``.params.json`` belong together (the data
    file's SHA-256 is the one its parameters recorded)?"""
    try:
        side = json.loads(params_path(path).read_text())
        return isinstance(side, dict) and side.get("data_sha256") == file_sha256(Path(path))
    except (OSError, ValueError):
        return False
