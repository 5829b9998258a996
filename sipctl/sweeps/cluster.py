"""Where the runs of a sweep execute: here, or in chunks on a Dask cluster.

:func:`run_pool` hands the runs to :func:`sipctl.simulation.pool.rollout_pool` in this process, or, with
a scheduler address, splits them into chunks of :data:`DASK_CHUNK` runs, one Dask task each,
run by :func:`run_tasks` (as the sampled studies run their jobs); each finished chunk reaches
``on_done`` as it completes. A law of one's own (``FILE.py:NAME``, ``module:NAME``) goes to the
workers as its file's text or its module's name, and each worker loads and compiles it before
its first task (:func:`sipctl.laws.rebuild`). Needs ``pip install 'sipctl[dask]'`` (and
``sipctl`` importable on the workers).

A cluster that loses machines (:func:`run_tasks`): a worker that dies takes its running and
queued tasks with it, and Dask's scheduler runs them again on the workers left (a finished
chunk's result is taken from the cluster at once and released, so it is never run again).
What Dask does not do is give up: with no worker left, its tasks wait for one forever. Here,
a cluster with no worker, or a scheduler that does not answer, for :func:`connect_timeout`
seconds, a scheduler that is gone, or a chunk that has killed every worker that ran it
(distributed's ``allowed-failures``) is :class:`~sipctl.errors.ClusterLost`, in one line; the
sweep keeps the runs finished so far. ``stop`` (a sweep's Ctrl-C, :func:`sipctl.sweeps.store.saving`)
is looked at every :data:`POLL_S` seconds, while connecting too, and after at most
:data:`ASK_S` seconds while the scheduler is asked how many workers it has (a silent one).
"""

from __future__ import annotations

import gc
import math
import os
import threading
import time
from collections.abc import Callable, Sequence

import numpy as np

from sipctl.errors import ClusterLost, ParameterError
from sipctl.model.catalogue import Controller
from sipctl.simulation.pool import PoolResult, rollout_pool

DASK_CHUNK = 512  # runs per Dask task
DASK_CONNECT_TIMEOUT_S = 10.0  # a scheduler that has not answered by then is given up
POLL_S = 0.02  # how often a wait on the cluster looks for results and at Ctrl-C (``stop``)
ASK_S = 1.0  # the longest wait for the scheduler's count of its workers (Ctrl-C waits on it)
LOOK_S = 0.5  # how often it asks the scheduler how many workers it has


def _pool_job(ctrl: Controller, x0: np.ndarray, q_d, params: np.ndarray, model: np.ndarray | None,
              options: dict) -> PoolResult:
    """One chunk of runs, on whichever process executes it (a Dask worker, say)."""
    return rollout_pool(ctrl, x0, q_d, params, model=model, **options)


def _with_laws(laws: tuple, fn: Callable, args: tuple):
    """``fn(*args)`` on a worker once the laws of one's own it runs are loaded and compiled there
    (:func:`sipctl.laws.rebuild`: once per worker process)."""
    from sipctl.laws import rebuild

    for src in laws:
        rebuild(src)
    return fn(*args)


def connect_timeout() -> float:
    """Seconds to wait for a Dask scheduler, or for a worker when it has none
    (``SIPCTL_DASK_TIMEOUT``, default :data:`DASK_CONNECT_TIMEOUT_S`)."""
    env = os.environ.get("SIPCTL_DASK_TIMEOUT", "").strip()
    if not env:
        return DASK_CONNECT_TIMEOUT_S
    try:
        value = float(env)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value > 0):
        raise ParameterError(f"SIPCTL_DASK_TIMEOUT must be a positive number of seconds, got {env!r}")
    return value


def _check_stop(stop: Callable[[], bool] | None) -> None:
    if stop is not None and stop():
        raise KeyboardInterrupt


def _workers(client) -> int | None:
    """How many workers the scheduler has, or ``None`` if it does not say within a second."""
    try:
        return int(client.sync(client.scheduler.identity, n_workers=0, callback_timeout=ASK_S)["n_workers"])
    except Exception:  # noqa: BLE001 - a closed comm, a time-out: no answer
        return None


def connect(address: str, stop: Callable[[], bool] | None = None):
    """A ``distributed.Client`` on ``address`` with at least one worker, or
    :class:`ParameterError` in one line: a malformed address, nothing listening, a port that
    accepts but never answers (the client's handshake has no timeout of its own, so the
    connection is made in a thread that is given up after twice :func:`connect_timeout`), or a
    scheduler with no workers for :func:`connect_timeout`. ``stop()`` true (a Ctrl-C) raises
    ``KeyboardInterrupt`` within :data:`POLL_S`, at any point of the wait."""
    from distributed import Client

    timeout = connect_timeout()
    if not isinstance(address, str) or not address.strip():
        raise ParameterError(f"dask needs a scheduler address such as tcp://127.0.0.1:8786, "
                             f"got {address!r}", "dask")
    box: dict = {}
    lock = threading.Lock()

    def attempt() -> None:
        try:
            client = Client(address, timeout=f"{timeout}s")
        except BaseException as err:  # noqa: BLE001 - relayed to the caller's thread
            with lock:
                if not box.get("abandoned"):
                    box["error"] = err
                    return
            del err
            gc.collect()  # the failed Client's cycle, collected here (see below)
            return
        with lock:
            if not box.get("abandoned"):
                box["client"] = client
                return
        client.close()  # the caller has left (Ctrl-C, its time-out): nobody else will

    thread = threading.Thread(target=attempt, name="sipctl-dask-connect", daemon=True)
    thread.start()
    deadline = time.monotonic() + 2 * timeout
    try:
        while thread.is_alive() and time.monotonic() < deadline:
            _check_stop(stop)
            thread.join(POLL_S)
    finally:
        with lock:
            if "client" not in box and "error" not in box:
                box["abandoned"] = True
    if box.get("abandoned"):
        raise ParameterError(f"the Dask scheduler at {address} did not answer within {2 * timeout:g} s "
                             "(is that port a Dask scheduler? SIPCTL_DASK_TIMEOUT sets the wait)", "dask")
    if "error" in box:
        err = box.pop("error")
        # The failed Client sits in the error's reference cycle: collect it here and now. Left
        # to the garbage collector, its __del__ (close: distributed's loop-runner lock) can run
        # inside a later Client's start, which holds that lock: a deadlock of the process.
        reason = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        if isinstance(err, KeyboardInterrupt):
            raise err
        del err
        gc.collect()
        raise ParameterError(f"cannot reach the Dask scheduler at {address}: {reason}", "dask")
    client = box["client"]
    try:
        deadline = time.monotonic() + timeout
        while not _workers(client):
            _check_stop(stop)
            if time.monotonic() >= deadline:
                raise ParameterError(f"the Dask scheduler at {address} has no workers "
                                     f"(waited {timeout:g} s)", "dask")
            time.sleep(POLL_S)
    except BaseException:
        client.close()
        raise
    return client


class _Watch:
    """Since when the cluster at ``address`` has had no worker or its scheduler no answer;
    :meth:`look` raises :class:`ClusterLost` once that has lasted ``timeout`` seconds."""

    def __init__(self, client, address: str, timeout: float):
        self.client, self.address, self.timeout = client, address, timeout
        self.next_look = time.monotonic() + LOOK_S
        self.since: float | None = None  # the first look of this spell with no worker

    def look(self) -> None:
        now = time.monotonic()
        if now < self.next_look:
            return
        n = _workers(self.client)
        now = time.monotonic()
        self.next_look = now + LOOK_S
        if n:
            self.since = None
            return
        self.since = now if self.since is None else self.since
        if now - self.since >= self.timeout:
            what = ("no worker has been left" if n == 0 else "the scheduler has not answered")
            raise ClusterLost(f"the Dask cluster at {self.address} was lost mid-run: {what} for "
                              f"{self.timeout:g} s (SIPCTL_DASK_TIMEOUT sets the wait)", "dask")


def _erred(result) -> bool:
    """Is ``result`` what ``as_completed(raise_errors=False)`` gives for a task that erred,
    ``(type, exception, traceback)``?"""
    return isinstance(result, tuple) and len(result) == 3 and isinstance(result[1], BaseException)


def _failed(address: str, result) -> BaseException:
    """The exception of a task that erred: its own, or :class:`ClusterLost` for a task that
    killed every worker that ran it."""
    from distributed import KilledWorker

    _typ, exc, tb = result
    if isinstance(exc, KilledWorker):
        return ClusterLost(f"the Dask cluster at {address} was lost mid-run: the workers that ran one "
                           f"chunk of runs died, {exc.allowed_failures + 1} of them (distributed's "
                           "allowed-failures)", "dask")
    return exc.with_traceback(tb)


def run_tasks(address: str, tasks: Sequence[tuple[Callable, tuple]], on_result: Callable[[int, object], None],
              stop: Callable[[], bool] | None = None, laws: Sequence = ()) -> None:
    """Each of ``tasks`` (``(function, args)``, picklable, with ``sipctl`` importable on the
    workers) as one task on the Dask cluster at ``address``; each result to ``on_result(index,
    result)`` as it arrives, in this thread. ``laws`` (:class:`sipctl.laws.LawSource`, from
    :func:`sipctl.laws.shipments`) are loaded on each worker before its first task that needs
    them. Lost workers' tasks run again on the others; a lost cluster is :class:`ClusterLost`, a
    task's own error (a law a worker cannot load, say) is raised here, ``stop()`` true raises
    ``KeyboardInterrupt`` (module docstring)."""
    from distributed import as_completed
    from distributed.utils import CancelledError

    if laws:
        tasks = [(_with_laws, (tuple(laws), fn, args)) for fn, args in tasks]
    timeout = connect_timeout()
    client = connect(address, stop)
    try:
        # pure=False: every task runs, even two with equal arguments; each result is taken
        # (with_results) by the client's own thread as it finishes, never awaited here
        pending = {client.submit(fn, *args, pure=False): i for i, (fn, args) in enumerate(tasks)}
        finished = as_completed(list(pending), with_results=True, raise_errors=False)
        watch = _Watch(client, address, timeout)
        while pending:
            batch = finished.next_batch(block=False)
            while batch:
                fut, result = batch.pop(0)
                i, status = pending.pop(fut), fut.status
                del fut  # released: the scheduler forgets it, a later lost worker does not rerun it
                # What the result is says what happened, not the future's status now: a worker
                # that held a result already taken may die since ('lost', then 'pending' as the
                # scheduler recomputes it), a scheduler gone cancels every future ('cancelled').
                if isinstance(result, CancelledError):  # the client lost its scheduler
                    raise ClusterLost(f"the Dask cluster at {address} was lost mid-run: the scheduler is "
                                      "gone", "dask")
                if status == "error" and _erred(result):
                    raise _failed(address, result)
                on_result(i, result)
                del result
            _check_stop(stop)
            if pending:
                watch.look()
                time.sleep(POLL_S)
    finally:
        client.close()


def run_pool(ctrl: Controller, x0: np.ndarray, q_d: Sequence[float], params: np.ndarray,
             on_done: Callable[[np.ndarray, PoolResult], None], model: np.ndarray | None = None,
             dask: str | None = None, chunk: int | None = None, stop: Callable[[], bool] | None = None,
             **options) -> None:
    """:func:`rollout_pool` here, or, with ``dask`` (a scheduler address such as
    ``tcp://127.0.0.1:8786``), in chunks of ``chunk`` runs on that Dask cluster
    (:func:`run_tasks`, which looks at ``stop``); each finished chunk reaches ``on_done`` as it
    completes: a law of one's own is loaded on the workers (:func:`run_tasks`). Needs ``pip install
    sipctl[dask]`` (and ``sipctl`` importable on the workers)."""
    from sipctl.laws import shipments

    if dask is None:
        rollout_pool(ctrl, x0, q_d, params, model=model, on_done=on_done, **options)
        return
    try:
        import distributed  # noqa: F401 - the extra is there
    except ImportError:
        raise ParameterError("dask needs the optional extra: pip install 'sipctl[dask]'", "dask") from None
    n = len(x0)
    chunk = chunk or DASK_CHUNK
    params = np.tile(params, (n, 1)) if np.ndim(params) == 1 else np.asarray(params)
    model = None if model is None else (np.tile(model, (n, 1)) if np.ndim(model) == 1 else model)
    chunks = [np.arange(c0, min(n, c0 + chunk)) for c0 in range(0, n, chunk)]
    tasks = [(_pool_job, (ctrl, x0[rows], q_d, params[rows], None if model is None else model[rows], options))
             for rows in chunks]
    run_tasks(dask, tasks, lambda i, result: on_done(chunks[i], result), stop, laws=shipments([ctrl]))
