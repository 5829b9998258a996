"""The basin of attraction of ``q_d``: a grid of start configurations at rest, each run to
``t_final`` with the closed loop of eq. (1) under one controller (eq. (21), or the PD / FL laws
of Sec. IV-B), batched through :func:`sipctl.simulation.pool.rollout_pool`."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sipctl import checks, limits
from sipctl.angles import parse_integer
from sipctl.errors import ParameterError
from sipctl.metrics import SETTLE_TOL
from sipctl.model.catalogue import Controller
from sipctl.params import PhysicalParams
from sipctl.simulation.divergence import DIVERGENCE_BOUND
from sipctl.sweeps import store
from sipctl.sweeps.cluster import run_pool
from sipctl.sweeps.common import SWEEP_T_FINAL, Progress, batch_size, check_run_settings, recorder


@dataclass
class BasinResult:
    """Per start configuration (arrays of shape ``grid``): did the loop reach ``q_d``?"""

    th0: np.ndarray  # (N0,) start theta0 values
    th1: np.ndarray  # (N1,) start theta1 values
    reached: np.ndarray  # bool: the run settled within tol by t_final (sipctl.metrics)
    time_to_reach: np.ndarray  # its settling time [s] (NaN if not reached)
    peak_torque: np.ndarray  # max |tau| over the run (over [0, t_stop] if it stopped early: a lower bound)
    final_error: np.ndarray  # |q(t_final) - q_d|_inf (NaN for a run stopped early: not computed, < tol)
    status: np.ndarray  # codes into STATUS ("pending" for runs not done)
    meta: dict
    t_stop: np.ndarray | None = None  # where a run stopped early, certified; NaN: it ran to t_final

    @property
    def done(self) -> np.ndarray:
        return self.status > 0

    def plot(self, starts: Sequence[tuple[Sequence[float], str]] | None = None):
        """The basin as ``sipctl sweep basin --plot`` draws it (:func:`sipctl.plots.basin_figure`),
        Table I's starts marked by default."""
        from sipctl import plots
        from sipctl.presets import table1_starts

        marks = table1_starts(PhysicalParams(**self.meta["params"])) if starts is None else starts
        return plots.basin_figure(self, starts=marks)

    def to_dict(self) -> dict:
        """A JSON-ready summary."""
        d = self.done
        return {**self.meta, "runs": int(d.sum()), "reached": int(self.reached[d].sum()),
                "reached_fraction": float(self.reached[d].mean()) if d.any() else 0.0,
                "diverged": int((self.status == 2).sum()), "failed": int((self.status == 3).sum()),
                "median_time_to_reach_s": _nanmedian(self.time_to_reach[d & self.reached]),
                "max_peak_torque": float(self.peak_torque[d].max()) if d.any() else 0.0,
                **({} if self.t_stop is None else self.early_stop_summary())}

    def early_stop_summary(self) -> dict:
        """How many runs stopped early (certified, :mod:`sipctl.simulation.certificate`) and the
        simulated time they did not integrate; for those runs ``final_error`` is not computed
        (NaN; it is < ``tol``) and ``peak_torque`` is over ``[0, t_stop]`` only (a lower bound,
        so ``max_peak_torque`` is one too when any stopped)."""
        stopped = np.isfinite(self.t_stop) & self.done
        horizon = float(self.meta["t_final"])
        saved = float(np.sum(horizon - self.t_stop[stopped]))
        total = horizon * int(self.done.sum())
        return {"stopped_early": int(stopped.sum()), "simulated_s_saved": saved,
                "simulated_fraction_saved": saved / total if total else 0.0,
                "max_peak_torque_is_lower_bound": bool(stopped.any())}


def _nanmedian(a: np.ndarray) -> float | None:
    return float(np.median(a)) if a.size else None


def basin(ctrl: Controller, params: PhysicalParams, grid: tuple[int, int] = (100, 100),
          th0_range: tuple[float, float] = (-2 * math.pi, 2 * math.pi),
          th1_range: tuple[float, float] = (-6 * math.pi, 6 * math.pi),
          q_d: Sequence[float] = (0.0, 0.0), t_final: float = SWEEP_T_FINAL, tol: float = SETTLE_TOL,
          out: str | Path | None = None, resume: bool = False, force: bool = False,
          progress: Progress | None = None,
          rtol: float = 1e-6, atol: float = 1e-6, dt_out: float = 0.01,
          dask: str | None = None, early_stop: bool = True) -> BasinResult:
    """Basin of attraction of ``q_d`` on a ``grid`` of start configurations at rest.

    Each start ``(theta0, theta1, 0, 0)`` runs the closed loop (eq. (1) with the controller's
    law, eq. (21) for IDA-PBC) to ``t_final``; it *reached* ``q_d`` when it settled within
    ``tol`` (:mod:`sipctl.metrics`), and its time to reach is that settling time. The
    slowest closed-loop mode of Table I's gains is about 0.12 1/s (eq. (23)), so the default
    horizon is long (:data:`SWEEP_T_FINAL`).
    With ``out``, results are saved as they finish (``resume=True`` continues that file);
    with ``dask`` (a scheduler address) the runs go to that cluster in chunks (:func:`run_pool`).
    ``early_stop`` (default): a run that has entered a region it provably never leaves inside
    ``tol`` stops there (:mod:`sipctl.simulation.certificate`; IDA-PBC without a torque limit):
    ``reached``, ``time_to_reach`` and ``status`` are those of the full run; its ``t_stop`` is
    finite, its ``final_error`` NaN (not computed) and its ``peak_torque`` over ``[0, t_stop]``.
    ``early_stop=False`` runs every start to ``t_final``.
    """
    if len(grid) != 2:
        raise ParameterError(f"grid must be two positive integers, got {grid}", "grid")
    n0, n1 = (parse_integer(v, "grid", minimum=1) for v in grid)
    check_run_settings(t_final, tol, dt_out)
    for name, r in (("th0_range", th0_range), ("th1_range", th1_range)):
        checks.vector(name, r, 2, DIVERGENCE_BOUND)  # a range of starts, which must not have diverged
    limits.check_sweep(float(n0) * n1, t_final, dt_out, batch_size())
    th0 = np.linspace(*th0_range, n0)
    th1 = np.linspace(*th1_range, n1)
    Q0, Q1 = np.meshgrid(th0, th1, indexing="ij")
    n = n0 * n1
    meta = {"sweep": "basin", "controller": ctrl.name, "gains": list(ctrl.gains.values),
            "params": params.to_dict(), "grid": [n0, n1], "th0_range": list(th0_range),
            "th1_range": list(th1_range), "q_d": [float(v) for v in q_d], "t_final": t_final,
            "tol": tol, "rtol": rtol, "atol": atol, "dt_out": dt_out, "early_stop": bool(early_stop)}
    if early_stop:
        from sipctl.simulation import certificate

        level, why = certificate.level_for(ctrl, params.vector(), q_d, tol)
        meta["certificate"] = level.to_dict() if level is not None else f"none: {why}"
    arrays = {"th0": th0, "th1": th1, "reached": np.zeros(n, dtype=bool),
              "time_to_reach": np.full(n, np.nan), "peak_torque": np.full(n, np.nan),
              "final_error": np.full(n, np.nan), "status": np.zeros(n, dtype=np.int8),
              "t_stop": np.full(n, np.nan)}
    path = Path(out) if out is not None else None
    with store.holding(path):  # a second sweep on this file fails at once
        store.resume_into(path, resume, meta, arrays, inputs=("th0", "th1"), force=force)
        todo = np.flatnonzero(arrays["status"] == 0)
        x0 = np.column_stack([Q0.ravel()[todo], Q1.ravel()[todo], np.zeros((len(todo), 2))])
        checkpoint = store.Checkpoint(path, meta, arrays)
        on_done = recorder(todo, arrays, q_d, checkpoint, progress, {
            "reached": lambda r: np.isfinite(r.settle_time),  # finite only for completed runs
            "time_to_reach": lambda r: r.settle_time, "peak_torque": lambda r: r.peak_torque,
            "t_stop": lambda r: r.t_stop,  # final_error: not computed for a run stopped early
            "final_error": lambda r: np.where(r.stopped_early, np.nan, np.max(np.abs(
                r.x_final[:, :len(q_d)] - np.asarray(q_d)), axis=1))})

        with store.saving(checkpoint):  # saved at the end, on error and on Ctrl-C
            if len(todo):
                run_pool(ctrl, x0, q_d, params.vector(), on_done, dask=dask, stop=checkpoint.stop,
                         t_final=t_final, tol=tol, rtol=rtol, atol=atol, dt_out=dt_out, early_stop=early_stop)
    shape = (n0, n1)
    return BasinResult(th0=th0, th1=th1, meta=meta, t_stop=arrays["t_stop"].reshape((n0, n1)),
                       **{k: arrays[k].reshape(shape) for k in
                          ("reached", "time_to_reach", "peak_torque", "final_error", "status")})
