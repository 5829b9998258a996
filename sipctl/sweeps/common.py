"""What the sweeps share: their checks of settings and their recorder of finished runs.

A run of a sweep is a *success* (it *reached* ``q_d``) when it settles within ``tol`` by
``t_final``, as :mod:`sipctl.metrics` defines it for single runs. The default horizon,
:data:`SWEEP_T_FINAL`, is long enough for every run of the paper to settle. Basin and
robustness sweeps report progress through ``progress(done, total)``, save to an NPZ file as
runs finish (:mod:`sipctl.sweeps.store`) and can ``resume`` from it; they run here or on a Dask
cluster (:mod:`sipctl.sweeps.cluster`).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from sipctl import checks
from sipctl.errors import ParameterError
from sipctl.metrics import PAPER_HORIZON_S
from sipctl.model import generated
from sipctl.model.catalogue import Controller, catalogue, model
from sipctl.params import PhysicalParams
from sipctl.simulation.divergence import DIVERGENCE_BOUND
from sipctl.simulation.pool import PoolResult
from sipctl.sweeps import store

Progress = Callable[[int, int], None]
SWEEP_T_FINAL = PAPER_HORIZON_S  # the paper's runs settle within 0.05 rad by 33 s (table1-2, fig5-ida)


def batch_size() -> int:
    """Runs per call of the generated batch driver (the manifest's ``batch.size``)."""
    return generated.manifest()["batch"]["size"]


def check_run_settings(t_final: float, tol: float, dt_out: float) -> None:
    """A sweep's horizon, settling band and sampling (the words of :mod:`sipctl.checks`)."""
    checks.positive("t_final", t_final)
    checks.positive("tol", tol)
    checks.sampling(dt_out, t_final, name="dt_out")


def check_configuration(name: str, values: Sequence[float]) -> np.ndarray:
    """A start configuration (or a range of one coordinate): finite and within the divergence
    bound, a run that starts beyond it having diverged before it starts."""
    return checks.vector(name, values, model().n_q, DIVERGENCE_BOUND)


def recorder(todo: np.ndarray, arrays: dict[str, np.ndarray], q_d, checkpoint: store.Checkpoint,
              progress: Callable[[int, int], None] | None,
              fields: dict[str, Callable[[PoolResult], np.ndarray]],
              ) -> Callable[[np.ndarray, PoolResult], None]:
    """The ``on_done`` of a sweep's pool: the finished runs' ``final_error`` (``max |q(T) -
    q_d|``), ``status`` and each of ``fields`` into ``arrays`` at their rows ``todo[local]``,
    then a checkpoint and the progress (runs done, of all; called once here for those a
    resumed file already holds)."""
    total = len(arrays["status"])
    count = [total - len(todo)]
    if progress:
        progress(count[0], total)

    def on_done(local: np.ndarray, r: PoolResult) -> None:
        g = todo[local]
        arrays["final_error"][g] = np.max(np.abs(r.x_final[:, :len(q_d)] - np.asarray(q_d)), axis=1)
        for name, value in fields.items():
            arrays[name][g] = value(r)
        arrays["status"][g] = r.status
        count[0] += len(local)
        checkpoint()
        if progress:
            progress(count[0], total)

    return on_done


def study_controllers(entries, params: PhysicalParams, dask: str | None = None,
                      sampled: bool = False) -> list[tuple[str, Controller]]:
    """The controllers of a study under limits, each with the name its results go by: a name
    of the catalogue (its paper gains for ``params.k``), ``lqr`` (the generated state feedback
    with the gains of :func:`sipctl.model.linear.lqr` on ``params``), a
    :class:`sipctl.laws.Law` or ``FILE.py:NAME`` / ``module:NAME`` (compiled here; on a Dask
    cluster, loaded from its file or module by each worker, :func:`sipctl.laws.rebuild`) or a
    :class:`Controller` as it is; for a ``sampled`` study (one sampled run of
    :func:`sipctl.simulate` per job), also ``nmpc`` (:class:`sipctl.ocp.nmpc.NMPC` with its
    defaults) or an NMPC. Names must not repeat."""
    from sipctl.laws import Law, compile_law, is_reference, load_law, shipment
    from sipctl.model import linear
    from sipctl.model.catalogue import controller
    from sipctl.ocp.nmpc import NAME as NMPC_NAME
    from sipctl.ocp.nmpc import NMPC

    if isinstance(entries, (str, Law, Controller)):
        entries = [entries]
    entries = list(entries)
    if not entries:
        raise ParameterError("give at least one controller", "controllers")
    model_params = params.without_limit()
    out: list[tuple[str, Controller]] = []
    for e in entries:
        if isinstance(e, NMPC) or (isinstance(e, str) and e.strip() == NMPC_NAME):
            if not sampled:
                raise ParameterError("nmpc solves an optimal control problem per sample: sweep delay and "
                                     "sweep noise run it; this study's batches run generated laws",
                                     "controllers")
            item = (NMPC_NAME, e if isinstance(e, NMPC) else NMPC())
        elif isinstance(e, Controller):
            item = (e.label, e)
        elif isinstance(e, Law) or (isinstance(e, str) and is_reference(e.strip())):  # FILE.py:NAME
            law = e if isinstance(e, Law) else load_law(e.strip())
            if dask:
                shipment(law)  # the workers load it from its file or module: one made in Python is refused
            compile_law(law.validate())
            item = (law.name, controller(law.name, None, model_params))
        elif isinstance(e, str) and e.strip() == linear.LQR:
            item = (linear.LQR, linear.lqr_controller(model_params))
        elif isinstance(e, str):
            try:
                info = catalogue().controller(e.strip())
            except ParameterError:  # the catalogue's choices, and the studies' own lqr
                choices = ", ".join([*catalogue().labels, linear.LQR])
                raise ParameterError(f"unknown controller {e!r}; choose from {choices}",
                                     "controllers") from None
            c = controller(info, None, model_params)
            item = (c.label, c)
        else:
            raise ParameterError(f"a controller is a name, 'lqr', a sipctl.laws.Law or a Controller, "
                                 f"got {e!r}", "controllers")
        if item[0] in [label for label, _ in out]:
            raise ParameterError(f"controller {item[0]} is given twice", "controllers")
        out.append(item)
    return out
