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
from sipctl.pool import STATUS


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
    """Read a sweep file written by :func:`basin` or :func:`robustness`: ``(meta, arrays)``.
    A file that is not one (truncated, empty, zeroed, text, no ``meta``, a ``meta`` that is
    not a JSON object) raises :class:`ParameterError` saying so."""
    try:
        with np.load(path, allow_pickle=False) as z:
            if "meta" not in z.files:
                raise ValueError("it has no 'meta' entry")
            arrays = {k: z[k] for k in z.files if k != "meta"}
            text = z["meta"]
            if text.dtype.kind != "U" or text.shape != ():
                raise ValueError("its 'meta' entry is not JSON text")
            meta = json.loads(str(text))
    except FileNotFoundError:
        raise ParameterError(f"sweep file {path} does not exist") from None
    except Exception as err:  # noqa: BLE001 - whatever np.load, zipfile or json make of a bad file
        reason = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        if "pickle" in reason:  # what np.load says of a file that is neither NPZ nor NPY
            reason = "not an NPZ archive"
        raise ParameterError(f"{path} is not a sweep file written by sipctl ({reason})") from None
    if not isinstance(meta, dict):
        raise ParameterError(f"{path} is not a sweep file written by sipctl (its 'meta' is not an object)")
    return meta, arrays


def resume_into(path: Path | None, resume: bool, meta: dict, arrays: dict[str, np.ndarray],
                inputs: tuple[str, ...] = ()) -> None:
    """Fill ``arrays`` in place from a previous file with the same ``meta``: the runs it
    finished keep their results, the others run again.

    The file is checked first, and refused in one line (:class:`ParameterError`) unless it
    has the same settings (``meta``), exactly the entries of ``arrays`` with their shapes and
    dtypes, the same ``inputs`` (the grid of starts, the plants), ``status`` codes of
    :data:`sipctl.pool.STATUS`, and results consistent with them."""
    if not (resume and path is not None and Path(path).is_file()):
        return
    old_meta, old = load(path)

    def refuse(reason: str) -> ParameterError:
        return ParameterError(f"cannot resume {path}: {reason}; delete it or run without --resume")

    if old_meta != meta:
        diff = sorted(str(k) for k in set(meta) | set(old_meta) if meta.get(k) != old_meta.get(k))
        raise refuse(f"it was written with different settings ({', '.join(diff)})")
    if set(old) != set(arrays):
        missing, extra = sorted(set(arrays) - set(old)), sorted(set(old) - set(arrays))
        raise refuse("its entries differ" + (f", missing {', '.join(missing)}" if missing else "")
                     + (f", unexpected {', '.join(extra)}" if extra else ""))
    for k, v in arrays.items():
        if old[k].shape != v.shape or old[k].dtype != v.dtype:
            raise refuse(f"'{k}' is {old[k].dtype}{list(old[k].shape)}, expected {v.dtype}{list(v.shape)}")
    for k in inputs:
        if not np.array_equal(old[k], arrays[k]):
            raise refuse(f"its '{k}' differ from this sweep's")
    status = old["status"]
    if np.any((status < 0) | (status >= len(STATUS))):
        raise refuse(f"'status' holds codes outside 0..{len(STATUS) - 1} ({', '.join(STATUS)})")
    done = status > 0
    if not np.all(np.isfinite(old["final_error"][done])):
        raise refuse("finished runs without a finite 'final_error'")
    for flag in ("reached", "success"):
        if flag in old and np.any(old[flag][done] & (status[done] != 1)):
            raise refuse(f"'{flag}' is set for runs that diverged or failed")
    for k, v in arrays.items():
        if k not in inputs:
            v[done] = old[k][done]  # pending runs keep their initial values and run again


class Checkpoint:
    """Save at most every ``every_s`` seconds, and always at the end; ``saved`` is how many
    runs the file on disk holds."""

    def __init__(self, path: Path | None, meta: dict, arrays: dict[str, np.ndarray], every_s: float = 2.0):
        self.path, self.meta, self.arrays, self.every_s = path, meta, arrays, every_s
        self.last = time.perf_counter()
        self.saved = self.done() if path is not None and Path(path).is_file() else 0

    def done(self) -> int:
        return int(np.count_nonzero(self.arrays["status"] > 0))

    def __call__(self, force: bool = False) -> None:
        if self.path is None:
            return
        if force or time.perf_counter() - self.last >= self.every_s:
            done = self.done()
            save(self.path, self.meta, self.arrays)
            self.last, self.saved = time.perf_counter(), done


class Interrupted(KeyboardInterrupt):
    """Ctrl-C during a sweep: ``saved`` of ``total`` runs are in ``path`` (``None``: no file)."""

    def __init__(self, path: Path | None, saved: int, total: int):
        super().__init__(path, saved, total)
        self.path, self.saved, self.total = path, saved, total


def caused_by_interrupt(err: BaseException | None) -> bool:
    """Is ``err`` a Ctrl-C, or an error a Ctrl-C caused? CasADi's Python wrappers turn a
    KeyboardInterrupt raised inside them into ``SystemError: DM.__array__ returned a result
    with an exception set``, with the KeyboardInterrupt as its cause."""
    seen = set()
    while err is not None and id(err) not in seen:
        if isinstance(err, KeyboardInterrupt):
            return True
        seen.add(id(err))
        err = err.__cause__ or err.__context__
    return False


@contextlib.contextmanager
def saving(checkpoint: Checkpoint) -> Iterator[None]:
    """Run a sweep's runs inside: whatever ends them (the end, an error, Ctrl-C), the finished
    runs are saved; a Ctrl-C, however wrapped, leaves as :class:`Interrupted`."""
    try:
        yield
    except BaseException as err:
        interrupted = caused_by_interrupt(err)
        try:
            checkpoint(force=True)
        except (KeyboardInterrupt, io.OutputError):  # a second Ctrl-C, or a full disk: the last save stands
            if not interrupted:
                raise err from None
        if interrupted:
            raise Interrupted(checkpoint.path, checkpoint.saved, len(checkpoint.arrays["status"])) from None
        raise
    checkpoint(force=True)
