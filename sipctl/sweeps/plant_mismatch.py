"""Robustness to plant-parameter error: Monte-Carlo over plants with ``m, D, k, beta`` perturbed
by a relative spread while the controller keeps its nominal model (the generated drivers take
plant and model parameters apart).

Each run ends with a *cause* (:data:`sipctl.sweeps.CAUSES`, :func:`failure_causes`): it settled,
or, for a failure, the first of: ``q_d`` is no equilibrium of the closed loop on that plant (no
torque holds the plant there, :func:`sipctl.model.equilibrium.holding`, or the law's torque at
``q_d`` is not the one that does), ``q_d`` is one but not asymptotically stable (the closed loop
linearised at ``(q_d, 0)``, eq. (23), plant and model apart:
:func:`sipctl.model.stability.plant_verdicts`; for IDA-PBC at the vertical, outside the exact
boundary ``k > m g l / 10``, ``K_P > kp_min`` of ``sipctl stability``), the run diverged or its
integrator failed, or it was still outside the settling band at ``t_final``.
"""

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
from sipctl.model.stability import PlantVerdict, plant_verdicts
from sipctl.params import PhysicalParams
from sipctl.sweeps import CAUSES, store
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
DISTRIBUTION = ("each of m, D, k, beta of each plant is its nominal value times 1 + spread * u, with u "
                "uniform on [-1, 1], drawn independently per parameter and plant (numpy's "
                "default_rng(seed)); l, g and the controller's model stay nominal")
SHORT_DISTRIBUTION = "m, D, k, beta each x (1 + spread u), u ~ U(-1, 1) independent per parameter and plant"
RATIO = "k/(m g l)"  # the stiffness against gravity of eq. (3) and of the closed-loop bound k > m g l / 10


@dataclass
class RobustnessResult:
    """Monte-Carlo over mismatched plants (arrays of length ``n``)."""

    plants: np.ndarray  # (n, n_p) plant parameter vectors [m, l, D, g, beta, k, tau_max]
    success: np.ndarray  # the run settled within tol by t_final (sipctl.metrics)
    rmse: np.ndarray  # (n, n_q) RMSE of theta0, theta1 on the output grid (Sec. IV-C)
    cost: np.ndarray  # |int tau dt| (Sec. IV-C)
    final_error: np.ndarray
    status: np.ndarray  # codes into STATUS
    cause: np.ndarray  # codes into sipctl.sweeps.CAUSES: why the run ended as it did
    meta: dict

    def __repr__(self) -> str:
        d = self.status > 0
        return (f"RobustnessResult({int(d.sum())} of {len(self.status)} plants run, spread "
                f"{self.meta['spread']:g}, success {100 * self.success[d].mean() if d.any() else 0:.1f} %, "
                f"failures {self.failures() or 'none'})")

    def failures(self) -> dict[str, int]:
        """The failed runs counted by cause (:data:`sipctl.sweeps.CAUSES`), the causes that occur."""
        counts = np.bincount(self.cause, minlength=len(CAUSES))
        return {CAUSES[c]: int(counts[c]) for c in range(2, len(CAUSES)) if counts[c]}

    def features(self) -> dict[str, np.ndarray]:
        """Per plant, what may explain its outcome: ``k/(m g l)`` (the stiffness ratio of eq. (3)
        and of the closed-loop bound ``k > m g l / 10``) and each perturbed parameter."""
        p = dict(zip(model().parameter_names, self.plants.T, strict=True))
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = p["k"] / (p["m"] * p["g"] * p["l"])
        return {RATIO: ratio, **{name: p[name] for name in self.meta["perturbed"]}}

    def separation(self) -> dict[str, float]:
        """How well each of :meth:`features` separates success from failure, best first: ``|2 AUC
        - 1|`` over the finished runs (AUC: the chance that a success has the larger value than a
        failure, ties half), 1 when one threshold splits them exactly, 0 when it tells nothing."""
        d = self.status > 0
        ok, bad = d & self.success, d & ~self.success
        scores = {name: _separation(v[ok], v[bad]) for name, v in self.features().items()}
        return dict(sorted(scores.items(), key=lambda item: -item[1]))

    def plot(self):
        """The figure of ``sipctl sweep robustness --plot`` (:func:`sipctl.plots.robustness_figure`)."""
        from sipctl import plots

        return plots.robustness_figure(self)

    def stability_grid(self, axis: str, ratios: np.ndarray, values: np.ndarray) -> PlantVerdict:
        """The verdicts (:func:`sipctl.model.stability.plant_verdicts`) of this sweep's controller
        and target on the plants of the grid ``ratios x values`` (flat, ``values``-major, as
        ``np.meshgrid(ratios, values)``): ``k/(m g l)`` there, the perturbed parameter ``axis``
        at each of ``values``, the other parameters nominal but for the one of ``m, k`` that
        the ratio fixes (``m`` when ``axis`` is ``k``, else ``k``). Neither ``D`` nor ``beta``
        enters the linearisation's stiffness, so over ``(k/(m g l), k)`` or ``(k/(m g l), m)``
        its zero level set is the exact boundary for every sampled plant."""
        from sipctl.model.catalogue import controller

        names = list(model().parameter_names)
        rr, vv = (a.ravel() for a in np.meshgrid(np.asarray(ratios, float), np.asarray(values, float)))
        nominal = PhysicalParams(**self.meta["nominal"]).vector()
        plants = np.tile(nominal, (rr.size, 1))
        plants[:, names.index(axis)] = vv
        col = dict(zip(names, plants.T, strict=True))
        if axis == "k":
            plants[:, names.index("m")] = col["k"] / (rr * col["g"] * col["l"])
        else:
            plants[:, names.index("k")] = rr * col["m"] * col["g"] * col["l"]
        ctrl = controller(self.meta["controller"], tuple(self.meta["gains"]))
        return plant_verdicts(ctrl, plants, nominal, self.meta["q_d"])

    def k_min_ratio(self) -> float | None:
        """IDA-PBC at the vertical: the generated bound ``k_min / (m g l)`` (``stability_boundary``,
        ``sipctl stability``: no ``K_P`` stabilises a plant with ``k <= k_min``); ``None`` for
        another controller or target, which that bound does not describe."""
        if self.meta["controller"] != "ida_pbc" or any(v != 0 for v in self.meta["q_d"]):
            return None
        params = PhysicalParams(**self.meta["nominal"])
        _, _, k_min = model().function("stability_boundary")(params.vector(), np.asarray(self.meta["gains"]))
        return float(k_min) / (params.m * params.g * params.l)

    def to_dict(self) -> dict:
        d = self.status > 0

        def q(a: np.ndarray) -> dict:
            a = a[np.isfinite(a)]
            if not a.size:
                return {}
            return {"median": float(np.median(a)), "p05": float(np.quantile(a, 0.05)),
                    "p95": float(np.quantile(a, 0.95))}

        return {**self.meta, "runs": int(d.sum()), "distribution": SHORT_DISTRIBUTION,
                "success_rate": float(self.success[d].mean()) if d.any() else 0.0,
                "failures": self.failures(),
                "separation": {name: round(v, 3) for name, v in self.separation().items()},
                **{f"rmse_{name}": q(self.rmse[d, i]) for i, name in enumerate(model().configuration)},
                "cost": q(self.cost[d])}


def _separation(a: np.ndarray, b: np.ndarray) -> float:
    """``|2 AUC - 1|`` of the samples ``a`` against ``b`` (:meth:`RobustnessResult.separation`)."""
    a, b = a[np.isfinite(a)], b[np.isfinite(b)]
    if not (a.size and b.size):
        return 0.0
    greater = (a[:, None] > b[None, :]).sum() + 0.5 * (a[:, None] == b[None, :]).sum()
    return float(abs(2 * greater / (a.size * b.size) - 1))


def failure_causes(success: np.ndarray, status: np.ndarray, verdict: PlantVerdict) -> np.ndarray:
    """The code in :data:`sipctl.sweeps.CAUSES` of each run (module docstring): ``settled`` for a
    success; else the first of "no equilibrium at q_d" (``not verdict.held``), "q_d not
    stabilised" (``not verdict.stable``), "diverged or failed" (``status >= 2``) and "not
    settled by t_final"; ``pending`` for a run not finished (``status == 0``)."""
    code = {name: np.int8(i) for i, name in enumerate(CAUSES)}
    out = np.select([status == 0, success, ~verdict.held, ~verdict.stable, status >= 2],
                    [code["pending"], code["settled"], code["no equilibrium at q_d"],
                     code["q_d not stabilised"], code["diverged or failed"]], code["not settled by t_final"])
    return out.astype(np.int8)


def perturbed_plants(nominal: PhysicalParams, spread: float, n: int, seed: int = 0) -> np.ndarray:
    """``n`` plant vectors with ``m, D, k, beta`` each scaled by ``1 + spread * U(-1, 1)``:
    :data:`DISTRIBUTION` (one ``rng.uniform(-1, 1, n)`` per parameter, in the order of
    :data:`PERTURBED`)."""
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
    output grid. Each run's ``cause`` says why it ended so (module docstring; the verdicts
    of :func:`sipctl.model.stability.plant_verdicts` for each plant, before it runs).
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
              "status": np.zeros(n, dtype=np.int8), "cause": np.zeros(n, dtype=np.int8)}
    verdict = plant_verdicts(ctrl, plants, nominal.vector(), q_d)
    path = Path(out) if out is not None else None
    with store.holding(path):  # a second sweep on this file fails at once
        store.resume_into(path, resume, meta, arrays, inputs=("plants",), force=force)
        checkpoint = store.Checkpoint(path, meta, arrays)
        todo = np.flatnonzero(arrays["status"] == 0)
        x0 = np.tile(np.r_[q0, np.zeros(len(q0))], (len(todo), 1))  # from rest
        rows = [todo]  # the rows of the pool's batch being recorded, for the cause

        def cause(r) -> np.ndarray:
            g = rows[0]
            return failure_causes(np.isfinite(r.settle_time), r.status,
                                  PlantVerdict(*(a[g] for a in (verdict.acceleration, verdict.held,
                                                                verdict.max_real_eig, verdict.stable))))

        record = recorder(todo, arrays, q_d, checkpoint, progress, {
            "success": lambda r: np.isfinite(r.settle_time), "rmse": lambda r: r.rmse,
            "cost": lambda r: r.control_cost, "cause": cause})

        def on_done(local: np.ndarray, r) -> None:
            rows[0] = todo[local]
            record(local, r)

        with store.saving(checkpoint):  # saved at the end, on error and on Ctrl-C
            if len(todo):
                run_pool(ctrl, x0, q_d, plants[todo], on_done, model=nominal.vector(), dask=dask,
                         stop=checkpoint.stop, t_final=t_final, tol=tol, rtol=rtol, atol=atol, dt_out=dt_out)
    return RobustnessResult(meta=meta, **arrays)
