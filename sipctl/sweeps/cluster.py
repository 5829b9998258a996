"""Where the runs of a sweep execute: here, or in chunks on a Dask cluster.

:func:`run_pool` hands the runs to :func:`sipctl.simulation.pool.rollout_pool` in this process, or, with
a scheduler address, splits them into chunks of :data:`DASK_CHUNK` runs, one Dask task each;
each finished chunk reaches ``on_done`` as it completes. Needs ``pip install 'sipctl[dask]'``
(and ``sipctl`` importable on the workers).
"""

from __future__ import annotations

import gc
import math
import os
import threading
from collections.abc import Callable, Sequence

import numpy as np

from sipctl.errors import ParameterError
from sipctl.model.catalogue import Controller
from sipctl.simulation.pool import PoolResult, rollout_pool

DASK_CHUNK = 512  # runs per Dask task
DASK_CONNECT_TIMEOUT_S = 10.0  # a scheduler that has not answered by then is given up


def _pool_job(ctrl: Controller, x0: np.ndarray, q_d, params: np.ndarray, model: np.ndarray | None,
              options: dict) -> PoolResult:
    """One chunk of runs, on whichever process executes it (a Dask worker, say)."""
    return rollout_pool(ctrl, x0, q_d, params, model=model, **options)


def connect_timeout() -> float:
    """Seconds to wait for a Dask scheduler (``SIPCTL_DASK_TIMEOUT``, default
    :data:`DASK_CONNECT_TIMEOUT_S`)."""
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


def connect(address: str):
    """A ``distributed.Client`` on ``address``, or :class:`ParameterError` in one line: a
    malformed address, nothing listening, or a port that accepts but never answers (the
    client's handshake has no timeout of its own, so the connection is made in a thread
    that is given up after twice :func:`connect_timeout`), or a scheduler with no workers."""
    from distributed import Client

    timeout = connect_timeout()
    if not isinstance(address, str) or not address.strip():
        raise ParameterError(f"dask needs a scheduler address such as tcp://127.0.0.1:8786, "
                             f"got {address!r}", "dask")
    box: dict = {}

    def attempt() -> None:
        try:
            box["client"] = Client(address, timeout=f"{timeout}s")
        except BaseException as err:  # noqa: BLE001 - relayed to the caller's thread
            box["error"] = err

    thread = threading.Thread(target=attempt, name="sipctl-dask-connect", daemon=True)
    thread.start()
    thread.join(2 * timeout)
    if thread.is_alive():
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
        client.wait_for_workers(1, timeout=timeout)
    except Exception:  # noqa: BLE001 - distributed raises TimeoutError (or its own) here
        client.close()
        raise ParameterError(f"the Dask scheduler at {address} has no workers "
                             f"(waited {timeout:g} s)", "dask") from None
    return client


def run_pool(ctrl: Controller, x0: np.ndarray, q_d: Sequence[float], params: np.ndarray,
             on_done: Callable[[np.ndarray, PoolResult], None], model: np.ndarray | None = None,
             dask: str | None = None, chunk: int | None = None, **options) -> None:
    """:func:`rollout_pool` here, or, with ``dask`` (a scheduler address such as
    ``tcp://127.0.0.1:8786``), in chunks of ``chunk`` runs on that Dask cluster; each
    finished chunk reaches ``on_done`` as it completes. Needs ``pip install sipctl[dask]``
    (and ``sipctl`` importable on the workers)."""
    if dask is None:
        rollout_pool(ctrl, x0, q_d, params, model=model, on_done=on_done, **options)
        return
    try:
        from distributed import as_completed
    except ImportError:
        raise ParameterError("dask needs the optional extra: pip install 'sipctl[dask]'", "dask") from None
    n = len(x0)
    chunk = chunk or DASK_CHUNK
    params = np.tile(params, (n, 1)) if np.ndim(params) == 1 else np.asarray(params)
    model = None if model is None else (np.tile(model, (n, 1)) if np.ndim(model) == 1 else model)
    client = connect(dask)
    try:
        futures = {}
        for c0 in range(0, n, chunk):
            rows = np.arange(c0, min(n, c0 + chunk))
            fut = client.submit(_pool_job, ctrl, x0[rows], q_d, params[rows],
                                None if model is None else model[rows], options, pure=False)
            futures[fut] = rows
        for fut in as_completed(futures):
            on_done(futures[fut], fut.result())
    finally:
        client.close()
