"""Output files, written atomically: each is written to a temporary file in the destination's
folder and moved into place with :func:`os.replace`, so a crash never leaves half a file.

Trajectories go to CSV (header ``t,theta0,theta1,dtheta0,dtheta1,tau``) or NPZ (one array per
column, and the parameters as JSON text under ``params``), with the resolved parameters in a
JSON file alongside (``traj.csv`` -> ``traj.params.json``).
"""

from __future__ import annotations

import io as _io
import json
import os
import tempfile
from collections.abc import Callable
from pathlib import Path

import numpy as np

from sipctl.trajectory import Trajectory

CSV_HEADER = "t,theta0,theta1,dtheta0,dtheta1,tau"
TRAJECTORY_SUFFIXES = (".csv", ".npz")


class OutputError(OSError):
    """An output path cannot be written."""


def check_writable(path: str | Path, suffixes: tuple[str, ...] | None = None) -> Path:
    """``path`` as a :class:`Path` if a file can be created there (before any work is done);
    :class:`OutputError` with the reason otherwise."""
    path = Path(path)
    if path.is_dir():
        raise OutputError(f"cannot write {path}: it is a directory")
    if suffixes is not None and path.suffix.lower() not in suffixes:
        raise OutputError(f"cannot write {path}: the file name must end in {' or '.join(suffixes)}")
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        raise OutputError(f"cannot write {path}: folder {parent} does not exist")
    if not os.access(parent, os.W_OK | os.X_OK) or (path.exists() and not os.access(path, os.W_OK)):
        raise OutputError(f"cannot write {path}: permission denied")
    return path


def atomic_write(path: str | Path, write: Callable[[Path], None]) -> Path:
    """Call ``write(tmp)`` on a temporary file next to ``path`` (same suffix, so writers that
    infer the format from it work), flush it to disk, then move it onto ``path``."""
    path = Path(path)
    try:
        fd, tmp_name = tempfile.mkstemp(dir=path.parent if str(path.parent) else ".",
                                        prefix=f".{path.name}.", suffix=f".tmp{path.suffix}")
    except OSError as err:
        raise OutputError(f"cannot write {path}: {err.strerror or err}") from None
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        write(tmp)
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException as err:
        tmp.unlink(missing_ok=True)
        if isinstance(err, OSError) and not isinstance(err, OutputError):
            raise OutputError(f"cannot write {path}: {err.strerror or err}") from None
        raise
    return path


def write_text(path: str | Path, text: str) -> Path:
    return atomic_write(path, lambda tmp: tmp.write_text(text))


def write_json(path: str | Path, obj) -> Path:
    return write_text(path, json.dumps(obj, indent=2, allow_nan=False) + "\n")


def params_path(path: str | Path) -> Path:
    """Where the parameters of a trajectory file go: ``traj.csv`` -> ``traj.params.json``."""
    path = Path(path)
    return path.with_name(f"{path.stem}.params.json")


def trajectory_table(traj: Trajectory) -> np.ndarray:
    """``(n, 6)``: ``t, theta0, theta1, dtheta0, dtheta1, tau``."""
    return np.column_stack([traj.t, traj.x, traj.tau]) if len(traj.t) else np.zeros((0, 6))


def write_trajectory(path: str | Path, traj: Trajectory, params: dict) -> tuple[Path, Path]:
    """Write ``traj`` to ``path`` (``.csv`` or ``.npz``) and ``params`` next to it as JSON."""
    path = check_writable(path, TRAJECTORY_SUFFIXES)
    table = trajectory_table(traj)
    meta = {**params, "status": traj.status, "message": traj.message}
    if path.suffix.lower() == ".csv":
        buf = _io.StringIO()
        np.savetxt(buf, table, fmt="%.17g", delimiter=",", header=CSV_HEADER, comments="")
        write_text(path, buf.getvalue())
    else:
        cols = dict(zip(CSV_HEADER.split(","), table.T, strict=True))
        text = np.array(json.dumps(meta, allow_nan=False))
        atomic_write(path, lambda tmp: np.savez(tmp, params=text, **cols))
    side = write_json(params_path(path), meta)
    return path, side


def read_trajectory(path: str | Path) -> np.ndarray:
    """The ``(n, 6)`` table of a file written by :func:`write_trajectory`."""
    path = Path(path)
    if path.suffix.lower() == ".csv":
        return np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    with np.load(path) as data:
        return np.column_stack([data[c] for c in CSV_HEADER.split(",")])
