"""Sweep results on disk: one NPZ file with a JSON ``meta`` entry, saved as runs finish.

Every save goes through :func:`sipctl.io.atomic_write` (a unique temporary file in the
target's folder, removed on failure; a reader, or a resume after Ctrl-C, never sees half a
file), and a sweep holds its file's lock while it runs (:func:`holding`): a second sweep on
the same file fails at once with one line. A sweep started with ``resume=True`` fills its
arrays from a file written with the same settings.

A file describes itself (format version :data:`FORMAT_VERSION`; the README's "Files" section):

- ``meta``: the sweep's settings as JSON text (the keys of the sweep's ``to_dict``);
- the results, per run; a basin's are shaped like its grid, ``(N0, N1)``, element ``[i, j]``
  being the start ``(th0[i], th1[j])`` (the order of ``numpy.meshgrid(..., indexing="ij")``);
- ``axes``: the names of the entries that index those shapes (``th0``, ``th1``; ``k``, ``K_P``);
- ``<name>_codes`` for every integer code: ``status_codes[c]`` is what ``status == c`` means,
  so ``status_codes[status]`` reads the whole array;
- ``<name>_columns`` for every array with named columns (``plants``: ``m l D g beta k``;
  ``rmse``: ``theta0 theta1``), and ``gain_names`` for ``meta["gains"]``;
- ``format_version``: :data:`FORMAT_VERSION`. Files without it (written before version 2)
  hold flat arrays of ``N0 * N1`` runs in the same order; :func:`load` returns them as stored
  and ``--resume`` accepts them.
"""

from __future__ import annotations

import contextlib
import json
import math
import signal
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from sipctl import io
from sipctl.errors import ClusterLost, ParameterError
from sipctl.model.catalogue import catalogue
from sipctl.simulation.pool import STATUS
from sipctl.sweeps import CAUSES

FORMAT_VERSION = 2
SUFFIXES = (".npz",)  # what a sweep file's name ends in (io.check_suffix)
CODES = {"status": STATUS, "cause": CAUSES}  # integer codes -> meaning, stored as "<name>_codes"


def columns() -> dict[str, tuple[str, ...]]:
    """The names of the columns of the arrays that have them: ``plants`` (the model's parameters),
    ``rmse`` (its configuration), as the catalogue names them."""
    model = catalogue().model
    return {"plants": model.parameter_names, "rmse": model.configuration}


AXES = {"basin": ("th0", "th1"), "gains": ("k", "K_P"),  # what indexes a sweep's shaped results
        "budget": ("controllers", "tau_max", "th0", "th1"), "delay": ("controllers", "starts"),
        "noise": ("controllers", "seeds")}
SHAPED = ("basin", "budget", "delay", "noise")  # per-run results stored in the shape of their axes
DESCRIPTIVE = ("axes", "gain_names", "format_version")  # + "<name>_codes", "<name>_columns"


def _is_descriptive(key: str) -> bool:
    return key in DESCRIPTIVE or key.endswith(("_codes", "_columns"))


def _grid(meta: dict) -> tuple[int, ...] | None:
    """The shape a sweep's per-run results are stored in (``None``: stored as they are): a
    basin's grid; a torque budget's ``(controllers, tau_max, N0, N1)``; a delay study's
    ``(controllers, starts)``; a noise study's ``(controllers, draws)``."""
    kind = meta.get("sweep")
    if kind not in SHAPED:
        return None
    if kind in ("delay", "noise"):
        count = len(meta.get("starts", [])) if kind == "delay" else meta.get("n")
        shape = [len(meta.get("controllers", [])), count]
    else:
        grid = meta.get("grid")
        if not isinstance(grid, list):
            return None
        lead = [len(meta.get("controllers", [])), len(meta.get("tau_max", []))] if kind == "budget" else []
        shape = lead + grid
    return tuple(shape) if all(isinstance(v, int) and v > 0 for v in shape) else None


def to_file(meta: dict, arrays: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The entries as stored: a basin's per-run arrays (flat, ``N0 * N1`` runs in the grid's
    C order) reshaped to the grid's shape; already shaped ones and the axes as they are."""
    grid = _grid(meta)
    if grid is None:
        return dict(arrays)
    n, axes = math.prod(grid), AXES[meta["sweep"]]
    out = {}
    for k, a in arrays.items():
        a = np.asarray(a)
        shaped = a.shape[:len(grid)] == grid
        out[k] = a.reshape(grid + a.shape[1:]) if k not in axes and not shaped and a.ndim and \
            a.shape[0] == n else a
    return out


def from_file(meta: dict, arrays: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The inverse of :func:`to_file`: a basin's per-run arrays flat again (``N0 * N1`` runs)."""
    grid = _grid(meta)
    if grid is None:
        return dict(arrays)
    n, axes = math.prod(grid), AXES[meta["sweep"]]
    return {k: a.reshape((n,) + a.shape[len(grid):]) if k not in axes and a.shape[:len(grid)] == grid else a
            for k, a in arrays.items()}


def describe(meta: dict, arrays: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The entries that say what the others mean: code tables, column names, axes, gain names
    and the format version (module docstring)."""
    out: dict[str, np.ndarray] = {"format_version": np.array(FORMAT_VERSION, dtype=np.int64)}
    if meta.get("sweep") in AXES:
        out["axes"] = np.array(AXES[meta["sweep"]])
    for name, codes in CODES.items():
        if name in arrays:
            out[f"{name}_codes"] = np.array(codes)
    for name, cols in columns().items():
        if name in arrays and np.ndim(arrays[name]) >= 2 and np.shape(arrays[name])[-1] == len(cols):
            out[f"{name}_columns"] = np.array(cols)
    info = catalogue().controllers.get(str(meta.get("controller")))
    names = None if info is None else info.gain_names
    if names is not None and isinstance(meta.get("gains"), list) and len(meta["gains"]) == len(names):
        out["gain_names"] = np.array(names) if names else np.zeros(0, dtype="<U1")
    return out


def save(path: Path, meta: dict, arrays: dict[str, np.ndarray]) -> None:
    """Write atomically (a reader, or a resume after Ctrl-C, never sees half a file), shaped
    and described as the module docstring says; ``arrays`` may be flat or shaped."""
    path = io.check_suffix(path, SUFFIXES)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise io.OutputError(f"cannot write {path}: {err.strerror or err}") from None
    text = np.array(json.dumps(meta, sort_keys=True))
    data = {k: v for k, v in arrays.items() if not _is_descriptive(k)}
    entries = {**to_file(meta, data), **describe(meta, data)}

    def write(tmp: Path) -> None:
        with open(tmp, "wb") as fh:  # a file object: savez adds no suffix
            np.savez(fh, meta=text, **entries)

    io.atomic_write(path, write)


@contextlib.contextmanager
def holding(path: Path | None) -> Iterator[None]:
    """Hold the lock of sweep file ``path`` for the whole sweep (nothing for ``None``): a
    second sweep on the same file fails at once (:class:`sipctl.io.OutputError`), as does a
    name that does not end in ``.npz`` (:data:`SUFFIXES`), before anything runs."""
    if path is None:
        yield
        return
    path = io.check_suffix(path, SUFFIXES)
    try:
        Path(path).parent.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise io.OutputError(f"cannot write {path}: {err.strerror or err}") from None
    with io.exclusive(path, wait_s=0.0, what="running a sweep into"):
        yield


def _without_actuator_limit(meta: dict, entries: dict[str, np.ndarray]) -> None:
    """A file written before the actuator limit (issue 19) read as what it is, a run without
    one: ``tau_max`` none in the parameters of its ``meta``, ``inf`` in its ``plants``."""
    for key in ("params", "nominal"):  # basin and gain map; robustness
        params = meta.get(key)
        if isinstance(params, dict) and "tau_max" not in params:
            params["tau_max"] = None
    plants, names = entries.get("plants"), entries.get("plants_columns")
    if plants is not None and np.ndim(plants) == 2 and plants.shape[1] == len(columns()["plants"]) - 1:
        entries["plants"] = np.hstack([plants, np.full((len(plants), 1), np.inf)])
        if names is not None and len(names) == plants.shape[1]:
            entries["plants_columns"] = np.r_[names, ["tau_max"]]


def _read(path: str | Path) -> tuple[dict, dict[str, np.ndarray], dict[str, np.ndarray]]:
    """``(meta, results, descriptive entries)`` of a sweep file; :class:`ParameterError` for a
    file that is not one."""
    try:
        with np.load(path, allow_pickle=False) as z:
            if "meta" not in z.files:
                raise ValueError("it has no 'meta' entry")
            entries = {k: z[k] for k in z.files if k != "meta"}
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
    _without_actuator_limit(meta, entries)
    described = {k: v for k, v in entries.items() if _is_descriptive(k)}
    return meta, {k: v for k, v in entries.items() if k not in described}, described


def load(path: str | Path) -> tuple[dict, dict[str, np.ndarray]]:
    """Read a sweep file written by :func:`basin`, :func:`robustness` or ``sweep gains``:
    ``(meta, arrays)``, the arrays as stored (a basin's shaped like its grid; flat in files
    before format version 2), without the entries that describe them (:func:`describe`). A
    file that is not one (truncated, empty, zeroed, text, no ``meta``, a ``meta`` that is not
    a JSON object) raises :class:`ParameterError` saying so."""
    meta, arrays, _ = _read(path)
    return meta, arrays


def _changed(meta: dict, old: dict) -> str:
    """The settings two ``meta`` differ in, named."""
    return ", ".join(sorted(str(k) for k in set(meta) | set(old) if meta.get(k) != old.get(k)))


def check_overwrite(path: Path | None, meta: dict, force: bool = False) -> None:
    """Refuse, in one line, to start a sweep afresh over a file that holds unfinished work: a
    sweep file with pending runs or written with other settings, or a file that is not a sweep
    file at all (``force`` overwrites; ``--resume`` continues a sweep). A finished file of the
    same settings is simply written again."""
    if force or path is None or not Path(path).exists():
        return
    try:
        old_meta, old, _ = _read(path)
    except ParameterError:
        raise ParameterError(f"{path} exists and is not a sweep file; --force overwrites it",
                             "out", "force") from None
    status = old.get("status")
    pending = 0 if status is None else int(np.count_nonzero(np.asarray(status) == 0))
    if pending:
        raise ParameterError(f"{path} holds a sweep with {pending} runs not done; --resume continues it, "
                             "--force overwrites it", "out", "resume", "force")
    if old_meta != meta:
        raise ParameterError(f"{path} holds a finished sweep with other settings "
                             f"({_changed(meta, old_meta)}); "
                             "--force overwrites it, or choose another --out", "out", "force")


def resume_into(path: Path | None, resume: bool, meta: dict, arrays: dict[str, np.ndarray],
                inputs: tuple[str, ...] = (), force: bool = False) -> None:
    """Fill ``arrays`` in place from a previous file with the same ``meta``: the runs it
    finished keep their results, the others run again. Without ``resume``, a file of
    unfinished work is refused unless ``force`` (:func:`check_overwrite`).

    The file is checked first, and refused in one line (:class:`ParameterError`) unless it
    has the same settings (``meta``), exactly the entries of ``arrays`` with their shapes and
    dtypes, the same ``inputs`` (the grid of starts, the plants), ``status`` codes of
    :data:`sipctl.simulation.pool.STATUS`, and results that hold :func:`invariants` (the first
    entry that does not is named: ``its 'time_to_reach'[3, 0] is nan, expected ...``)."""
    if not resume:
        check_overwrite(path, meta, force)
        return
    if path is None or not Path(path).is_file():
        return
    old_meta, old, described = _read(path)

    def refuse(reason: str) -> ParameterError:
        return ParameterError(f"cannot resume {path}: {reason}; delete it, or start afresh without resuming")

    if old_meta != meta:
        raise refuse(f"it was written with different settings ({_changed(meta, old_meta)})")
    if described:  # format version 2: shaped, with the entries that describe them
        expected = describe(meta, arrays)
        bad = sorted(k for k in set(described) | set(expected)
                     if k not in described or k not in expected
                     or described[k].dtype.kind != expected[k].dtype.kind
                     or not np.array_equal(described[k], expected[k]))
        if bad:
            raise refuse(f"its {', '.join(repr(k) for k in bad)} differ from what format version "
                         f"{FORMAT_VERSION} writes (code tables, column names, axes)")
        shapes = to_file(meta, arrays)
    else:  # written before format version 2: flat arrays
        shapes = arrays
    if set(old) != set(arrays):
        missing, extra = sorted(set(arrays) - set(old)), sorted(set(old) - set(arrays))
        raise refuse("its entries differ" + (f", missing {', '.join(missing)}" if missing else "")
                     + (f", unexpected {', '.join(extra)}" if extra else ""))
    for k, v in shapes.items():
        if old[k].shape != v.shape or old[k].dtype != v.dtype:
            raise refuse(f"'{k}' is {old[k].dtype}{list(old[k].shape)}, expected {v.dtype}{list(v.shape)}")
    old = from_file(meta, old) if described else old
    for k in inputs:
        if not np.array_equal(old[k], arrays[k]):
            raise refuse(f"its '{k}' differ from this sweep's")
    for key, bad, expected in invariants(meta, old):
        if np.any(bad):
            first = tuple(int(i) for i in np.argwhere(bad)[0])
            stored = (np.unravel_index(first[0], _grid(meta)) if described and _grid(meta) else first[:1])
            where = ", ".join(str(int(i)) for i in (*stored, *first[1:]))
            raise refuse(f"its '{key}'[{where}] is {_shown(old[key][first])}, expected {expected}")
    done = old["status"] > 0
    for k, v in arrays.items():
        if k not in inputs:
            v[done] = old[k][done]  # pending runs keep their initial values and run again


def _shown(value) -> str:
    return f"{value:g}" if isinstance(value, (float, np.floating)) else str(value)


def _finite_nonnegative(a: np.ndarray) -> np.ndarray:
    return np.isfinite(a) & (a >= 0)


def _run_limits(meta: dict, results: dict[str, np.ndarray], n: int) -> np.ndarray:
    """The actuator limit of each of the ``n`` runs (``inf``: none): a torque budget's row of
    ``tau_max`` per run, else the plant's of ``meta``."""
    if "tau_max" in results and meta.get("sweep") == "budget":
        starts = math.prod(meta["grid"])
        return np.asarray(results["tau_max"], dtype=float)[(np.arange(n) // starts) % len(results["tau_max"])]
    limit = (meta.get("params") or {}).get("tau_max")
    return np.full(n, math.inf if limit is None else float(limit))


def invariants(meta: dict, results: dict[str, np.ndarray]) -> Iterator[tuple[str, np.ndarray, str]]:
    """What the results of a sweep file (flat: one row per run, as :func:`from_file` gives them)
    must hold for its finished runs (``status > 0``), one check at a time: ``(entry, its
    elements that break it, what was expected)``. Each check may assume the ones before it held.

    ``status`` is a code of :data:`sipctl.simulation.pool.STATUS` (a delay study's only 0 or 1:
    pending, done); ``final_error``, ``rmse``, ``cost`` and ``peak_torque`` are finite and
    ``>= 0``, the peak torque at most the run's ``tau_max`` (the applied torque is clipped to
    it); ``reached`` and ``success`` only for runs that are ok; ``time_to_reach`` within ``[0,
    t_final]`` exactly when ``reached``, else NaN; a ``t_stop`` (stopped early) only for a run that
    reached q_d, from its settling time to ``t_final``; a robustness sweep's ``cause`` is one of
    :data:`sipctl.sweeps.CAUSES`, ``settled`` exactly when ``success``; a delay study's bracket
    is one a bisection on ``[0, d_max]`` ends with (:func:`sipctl.sweeps.sampled.bisect_delay`)."""
    status = results["status"]
    codes = (0, 1) if meta.get("sweep") == "delay" else tuple(range(len(STATUS)))
    yield "status", ~np.isin(status, codes), "a code of " + ", ".join(f"{c} ({STATUS[c]})" for c in codes)
    done, ok = status > 0, status == 1

    def per_run(mask: np.ndarray, key: str) -> np.ndarray:  # rows of done runs, every column
        return mask & done.reshape(-1, *[1] * (results[key].ndim - 1))

    # a run stopped early (t_stop finite, sipctl.simulation.certificate) has no final error
    stopped = np.isfinite(results["t_stop"]) if "t_stop" in results else np.zeros(status.shape, bool)
    for key in ("final_error", "rmse", "cost", "peak_torque"):
        if key in results:
            bad = ~_finite_nonnegative(results[key])
            if key == "final_error":
                bad = bad & ~(stopped & np.isnan(results[key]))
            yield key, per_run(bad, key), \
                "finite and >= 0 for a finished run (final_error: NaN if stopped early)"
    if "t_stop" in results:
        yield "t_stop", done & stopped & ~(status == 1), "NaN for a run that did not stop early, certified"
    if "peak_torque" in results:
        limit = _run_limits(meta, results, len(status))
        yield "peak_torque", done & (results["peak_torque"] > limit), "at most the run's tau_max"
    for flag in ("reached", "success"):
        if flag in results:
            yield flag, results[flag] & done & ~ok, "False for a run that diverged or failed"
    if "time_to_reach" in results:
        t, reached = results["time_to_reach"], results["reached"]
        horizon = meta.get("t_final")
        horizon = float(horizon) if isinstance(horizon, (int, float)) else math.inf
        with np.errstate(invalid="ignore"):
            yield "time_to_reach", done & reached & ~((t >= 0) & (t <= horizon)), \
                f"a settling time within [0, {horizon:g}] s for a run that reached q_d"
        yield "time_to_reach", done & ~reached & ~np.isnan(t), "NaN for a run that did not reach q_d"
        if "t_stop" in results:  # the certificate stops a run inside the band: it has reached q_d there
            with np.errstate(invalid="ignore"):
                yield "t_stop", done & stopped & ~(reached & (results["t_stop"] >= t) &
                                                   (results["t_stop"] <= horizon)), \
                    f"a stop within [settling time, {horizon:g}] s, for a run that reached q_d"
    if "cause" in results and "success" in results:  # a robustness sweep: why each run ended so
        cause = results["cause"]
        yield "cause", done & ~np.isin(cause, range(1, len(CAUSES))), "a cause of a finished run"
        yield "cause", done & ((cause == 1) != results["success"]), \
            "'settled' exactly for a run that succeeded"
    if meta.get("sweep") == "delay":
        yield from _delay_invariants(float(meta["d_max"]), results, done)


def _delay_invariants(d_max: float, results: dict[str, np.ndarray],
                      done: np.ndarray) -> Iterator[tuple[str, np.ndarray, str]]:
    """A delay study's bisection (:func:`invariants`): the delays tried (NaN: unused) within
    ``[0, d_max]``, settled only where tried; the margin a delay tried that settled (NaN: none
    did at 0), the failing delay one tried that did not, above the margin (0 when there is no
    margin; inf when the run settled at ``d_max``, the margin)."""
    tried, settled = results["tried"], results["settled"]
    margin, failing = results["margin"], results["failing"]
    span = f"[0, {d_max:g}] s"
    with np.errstate(invalid="ignore"):
        in_span = (tried >= 0) & (tried <= d_max)
        yield "tried", done[:, None] & ~(np.isnan(tried) | in_span), f"NaN or a delay in {span}"
        yield "settled", done[:, None] & settled & np.isnan(tried), "False where no delay was tried"
        hit = (tried == margin[:, None]) & settled
        yield "margin", done & ~(np.isnan(margin) | np.any(hit, axis=1)), \
            f"NaN or a delay in {span} that was tried and settled"
        missed = np.any((tried == failing[:, None]) & ~settled, axis=1)
        fits = np.where(np.isinf(failing), margin == d_max,
                        missed & np.where(np.isnan(margin), failing == 0, failing > margin))
        yield "failing", done & ~fits, ("a delay tried that did not settle, above the margin (0 without "
                                        "one; inf if the margin is d_max)")


class Checkpoint:
    """Save at most every ``every_s`` seconds, and always at the end; ``saved`` is how many
    runs the file on disk holds."""

    def __init__(self, path: Path | None, meta: dict, arrays: dict[str, np.ndarray], every_s: float = 2.0):
        self.path, self.meta, self.arrays, self.every_s = path, meta, arrays, every_s
        self.last = time.perf_counter()
        self.saved = self.done() if path is not None and Path(path).is_file() else 0
        self.interrupted = False  # set by the Ctrl-C handler of :func:`saving`

    def done(self) -> int:
        return int(np.count_nonzero(self.arrays["status"] > 0))

    def stop(self) -> bool:
        """Has a Ctrl-C asked the sweep to stop? (For a wait that can give up at once: on a
        Dask cluster, :func:`sipctl.sweeps.cluster.run_tasks`.)"""
        return self.interrupted

    def __call__(self, force: bool = False) -> None:
        """Save if due (or ``force``); after a Ctrl-C (:func:`saving`), raise
        ``KeyboardInterrupt`` here, in sipctl's own code, once the finished runs are in."""
        if self.interrupted and not force:
            raise KeyboardInterrupt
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
    runs are saved; a Ctrl-C, however wrapped, leaves as :class:`Interrupted`, and a lost Dask
    cluster (:class:`~sipctl.errors.ClusterLost`) says how many runs are saved where.

    While inside, Ctrl-C (SIGINT, when Python's default handler has it) only marks the
    checkpoint; the next checkpoint (after the next finished runs) raises it. A
    ``KeyboardInterrupt`` raised by the default handler while a CasADi call is on the stack can
    be lost in its wrappers: a sweep then ran on to its end and exited 0."""
    previous = None
    if (threading.current_thread() is threading.main_thread()
            and signal.getsignal(signal.SIGINT) is signal.default_int_handler):
        def interrupt(_signum, _frame) -> None:
            checkpoint.interrupted = True

        previous = signal.signal(signal.SIGINT, interrupt)
    try:
        yield
        if checkpoint.interrupted:  # Ctrl-C after the last runs finished
            raise KeyboardInterrupt
    except BaseException as err:
        interrupted = caused_by_interrupt(err)
        try:
            checkpoint(force=True)
        except (KeyboardInterrupt, io.OutputError):  # a second Ctrl-C, or a full disk: the last save stands
            if not interrupted:
                if isinstance(err, io.OutputError) and checkpoint.saved:  # mid-run: say what is kept
                    raise io.OutputError(f"{err} ({checkpoint.saved} of {len(checkpoint.arrays['status'])} "
                                         "runs are saved there; resume once it can be written)") from None
                raise err from None
        if interrupted:
            raise Interrupted(checkpoint.path, checkpoint.saved, len(checkpoint.arrays["status"])) from None
        if isinstance(err, ClusterLost):  # says what is kept, as a Ctrl-C does
            err.path, err.saved = checkpoint.path, checkpoint.saved
            err.total = len(checkpoint.arrays["status"])
        raise
    finally:
        if previous is not None:
            signal.signal(signal.SIGINT, previous)
    checkpoint(force=True)
