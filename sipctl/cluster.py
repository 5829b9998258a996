"""Where the runs of a sweep execute: here, or in chunks on a Dask cluster.

:func:`run_pool` hands the runs to :func:`sipctl.pool.rollout_pool` in this process, or, with
a scheduler address, splits them into chunks of :data:`DASK_CHUNK` runs, one Dask task each;
each finished chunk reaches ``on_done`` as it completes. Needs ``pip install 'sipctl[dask]'``
(and ``sipctl`` importable on the workers).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from sipctl.controllers import Controller
from sipctl.params import ParameterError
from sipctl.pool import PoolResult, rollout_pool

DASK_CHUNK = 512  # runs per Dask task


def _pool_job(ctrl: Controller, x0: np.ndarray, q_d, params: np.ndarray, model: np.ndarray | None,
              options: dict) -> PoolResult:
    """One chunk of runs, on whichever process executes it (a Dask worker, say)."""
    return rollout_pool(ctrl, x0, q_d, params, model=model, **options)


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
        from distributed import Client, as_completed
    except ImportError:
        raise ParameterError("--dask needs the optional extra: pip install 'sipctl[dask]'") from None
    n = len(x0)
    chunk = chunk or DASK_CHUNK
    params = np.tile(params, (n, 1)) if np.ndim(params) == 1 else np.asarray(params)
    model = None if model is None else (np.tile(model, (n, 1)) if np.ndim(model) == 1 else model)
    try:
        client = Client(dask, timeout="5s")
    except OSError as err:
        raise ParameterError(f"cannot reach the Dask scheduler at {dask}: {err}") from None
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
