"""Robustness to plant-parameter error: Monte-Carlo over plants with ``m, D, k, beta`` perturbed
by a relative spread while the controller keeps its nominal model (the generated drivers take
plant and model parameters apart)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sipctl import limits
from sipctl.angles import parse_integer
from sipctl.errors import ParameterError
from sipctl.metrics import SETTLE_TOL
from sipctl.model.catalogue import Controller, model
from sipctl.model.equilibrium import side_equilibrium
from sipctl.params import PhysicalParams
from sipctl.sweeps import store
from sipctl.sweeps.cluster import run_pool
from sipctl.sweeps.common import (
    SWEEP_T_FINAL,
    Progress,
    batch_size,
    check_configuration,
    check_run_settings,
    recorder,
)

PERTURBED = ("m", "D", "k", "beta")


@dataclass
class RobustnessResult:
    """Monte-Carlo over mismatched plants (arrays of length ``n``)."""

    plants: np.ndarray  # (n, n_p) plant parameter vectors [m, l, D, g, beta, k, tau_max]
    success: np.ndarray  # the run settled within tol by t_final (sipctl.metrics)
    rmse: np.ndarray  # (n, n_q) RMSE of theta0, theta1 on the output grid (Sec. IV-C)
    cost: np.ndarray  # |int tau dt| (Sec. IV-C)
    final_error: np.ndarray
    status: np.ndarray  # codes into STATUS
    meta: dict

    def plot(self):
        """The figure of ``sipctl sweep robustness --plot`` (:func:`sipctl.plots.robustness_figure`)."""
        from sipctl import plots

        return plots.robustness_figure(self)

    def to_dict(self) -> dict:
        d = self.status > 0

        def q(a: np.ndarray) -> dict:
            a = a[np.isfinite(a)]
            if not a.size:
                return {}
            return {"median": float(np.median(a)), "p05": float(np.quantile(a, 0.05)),
                    "p95": float(np.quantile(a, 0.95))}

        return {**self.meta, "runs": int(d.sum()),
                "success_rate": float(self.success[d].mean()) if d.any() else 0.0,
                **{f"rmse_{name}": q(self.rmse[d, i]) for i, name in enumerate(model().configuration)},
                "cost": q(self.cost[d])}


def perturbed_plants(nominal: PhysicalParams, spread: float, n: int, seed: int = 0) -> np.ndarray:
    """``n`` plant vectors with ``m, D, k, beta`` each scaled by ``1 + spread * U(-1, 1)``."""
    if not (0 <= spread < 1):
        raise ParameterError(f"spread must be in [0, 1), got {spread}", "spread")
    rng = np.random.default_rng(seed)
    names = list(nominal.to_dict())
    plants = np.tile(nominal.vector(), (n, 1))
    for name in PERTURBED:
        plants[:, names.index(name)] *= 1 + spread * rng.uniform(-1, 1, n)
    return plants


def robustness(ctrl: Controller, nominal: PhysicalParams, spread: float = 0.1, n: int = 100,
               seed: int = 0, q0: Sequence[float] | None = None,
               q_d: Sequence[float] = (0.0, 0.0), t_final: float = SWEEP_T_FINAL, dt_out: float = 0.01,
               tol: float = SETTLE_TOL, rtol: float = 1e-6, atol: float = 1e-6,
               out: str | Path | None = None, resume: bool = False, force: bool = False,
               progress: Progress | None = None, dask: str | None = None) -> RobustnessResult:
    """Monte-Carlo robustness: the controller keeps ``nominal``, the plant is perturbed.

    ``n`` plants from :func:`perturbed_plants`; each starts at ``(q0, 0)`` (default: the
    left equilibrium ``q_sv`` of the nominal plant, as in Table I / Fig. 5) and runs to ``t_final`` through
    :func:`rollout_pool` with the plant's parameters in eq. (1) and ``nominal`` in the control
    law (the generated drivers take the two apart). Success means the run settled within
    ``tol`` by ``t_final`` (:mod:`sipctl.metrics`); RMSE and cost as in Sec. IV-C, on the
    output grid.
    """
    n = parse_integer(n, "n", minimum=1)
    seed = parse_integer(seed, "seed", minimum=0, maximum=2**64 - 1)
    check_run_settings(t_final, tol, dt_out)
    limits.check_sweep(n, t_final, dt_out, batch_size())
    if q0 is None:
        q0 = side_equilibrium(nominal)
    check_configuration("q0", q0)
    plants = perturbed_plants(nominal, spread, n, seed)
    meta = {"sweep": "robustness", "controller": ctrl.name, "gains": list(ctrl.gains.values),
            "nominal": nominal.to_dict(), "spread": spread, "perturbed": list(PERTURBED), "n": n,
            "seed": seed, "q0": [float(v) for v in q0], "q_d": [float(v) for v in q_d],
            "t_final": t_final, "dt_out": dt_out, "tol": tol, "rtol": rtol, "atol": atol}
    arrays = {"plants": plants, "success": np.zeros(n, dtype=bool), "rmse": np.full((n, len(q_d)), np.nan),
              "cost": np.full(n, np.nan), "final_error": np.full(n, np.nan),
              "status": np.zeros(n, dtype=np.int8)}
    path = Path(out) if out is not None else None
    with store.holding(path):  # a second sweep on this file fails at once
        store.resume_into(path, resume, meta, arrays, inputs=("plants",), force=force)
        checkpoint = store.Checkpoint(path, meta, arrays)
        todo = np.flatnonzero(arrays["status"] == 0)
        x0 = np.tile(np.r_[q0, np.zeros(len(q0))], (len(todo), 1))  # from rest
        on_done = recorder(todo, arrays, q_d, checkpoint, progress, {
            "success": lambda r: np.isfinite(r.settle_time), "rmse": lambda r: r.rmse,
            "cost": lambda r: r.control_cost})

        with store.saving(checkpoint):  # saved at the end, on error and on Ctrl-C
            if len(todo):
                run_pool(ctrl, x0, q_d, plants[todo], on_done, model=nominal.vector(), dask=dask,
                         stop=checkpoint.stop, t_final=t_final, tol=tol, rtol=rtol, atol=atol, dt_out=dt_out)
    return RobustnessResult(meta=meta, **arrays)
