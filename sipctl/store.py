"""Sweep results on disk: one NPZ file with a JSON ``meta`` entry, saved as runs finish.

Every save goes through :func:`sipctl.io.atomic_write` (a unique temporary file in the
target's folder, removed on failure; a reader, or a resume after Ctrl-C, never sees half a
file), and a sweep holds its file's lock while it runs (:func:`holding`): a second sweep on
the same file fails at once with one line. A sweep started with ``resume=True`` fills its
arrays from a file written with the same settings.
"""

from __future__ import annotations

import contextlib
import json
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from sipctl import io
from sipctl.params import ParameterError


def save(path: Path, meta: dict, arrays: dict[str, np.ndarray]) -> None:
    """Write atomically: a reader (or a resume after Ctrl-C) never sees half a file."""
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise io.OutputError(f"cannot write {path}: {err.strerror or err}") from None
    text = np.array(json.dumps(meta, sort_keys=True))

    def write(tmp: Path) -> None:
        with open(tmp, "wb") as fh:  # a file object: savez adds no suffix
            np.savez(fh, meta=text, **arrays)

    io.atomic_write(path, write)


@contextlib.contextmanager
def holding(path: Path | None) -> Iterator[None]:
    """Hold the lock of sweep file ``path`` for the whole sweep (nothing for ``None``): a
    second sweep on the same file fails at once (:class:`sipctl.io.OutputError`)."""
    if path is None:
        yield
        return
    try:
        Path(path).parent.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise io.OutputError(f"cannot write {path}: {err.strerror or err}") from None
    with io.exclusive(path, wait_s=0.0, what="running a sweep into"):
        yield


def load(path: str | Path) -> tuple[dict, dict[str, np.ndarray]]:
    """Read a sweep file written by :func:`basin` or :func:`robustness`: ``(meta, arrays)``."""
    with np.load(path, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files if k != "meta"}
        meta = json.loads(str(z["meta"]))
    return meta, arrays


def resume_into(path: Path | None, resume: bool, meta: dict, arrays: dict[str, np.ndarray]) -> None:
    """Fill ``arrays`` in place from a previous file with the same ``meta``."""
    if not (resume and path is not None and Path(path).is_file()):
        return
    old_meta, old = load(path)
    if old_meta != meta:
        diff = sorted(k for k in set(meta) | set(old_meta) if meta.get(k) != old_meta.get(k))
        raise ParameterError(f"cannot resume {path}: it was written with different settings "
                             f"({', '.join(diff)})")
    for k, v in arrays.items():
        v[...] = old[k]


class Checkpoint:
    """Save at most every ``every_s`` seconds, and always at the end."""

    def __init__(self, path: Path | None, meta: dict, arrays: dict[str, np.ndarray], every_s: float = 2.0):
        self.path, self.meta, self.arrays, self.every_s = path, meta, arrays, every_s
        self.last = time.perf_counter()

    def __call__(self, force: bool = False) -> None:
        if self.path is None:
            return
        if force or time.perf_counter() - self.last >= self.every_s:
            save(self.path, self.meta, self.arrays)
            self.last = time.perf_counter()
