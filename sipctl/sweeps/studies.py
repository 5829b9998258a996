"""Studies over thousands of closed-loop runs: basins of attraction, the Fig. 3 gain map, and
robustness to plant-parameter error.

- :func:`basin`: a grid of start configurations ``q0`` at rest, each run to ``t_final`` with
  the closed loop of eq. (1) under one controller (eq. (21), or the PD / FL laws of
  Sec. IV-B), batched through :func:`sipctl.pool.rollout_pool`.
- :func:`gains`: closed-loop stability of ``q = 0`` over a ``k x K_P`` grid from the
  generated linearisation (the Jacobian of ``closed_loop_ida_pbc`` at the origin, eq. (23))
  next to the exact boundary ``stability_boundary`` of the derivation (Fig. 3).
- :func:`robustness`: Monte-Carlo over plant parameters ``m, D, k, beta`` perturbed by a
  relative spread while the controller keeps its nominal model (the generated drivers take
  plant and model parameters apart).

A run is a *success* (it *reached* ``q_d``) when it settles within ``tol`` by ``t_final``,
as :mod:`sipctl.metrics` defines it for single runs. The default horizon,
:data:`SWEEP_T_FINAL`, is long enough for every run of the paper to settle. Basin and
robustness sweeps report progress through ``progress(done, total)``, save to an NPZ file as
runs finish (:mod:`sipctl.store`) and can ``resume`` from it; they run here or on a Dask
cluster (:mod:`sipctl.cluster`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sipctl import limits
from sipctl.angles import parse_integer
from sipctl.metrics import PAPER_HORIZON_S, SETTLE_TOL
from sipctl.model import stability as analysis
from sipctl.model.controllers import Controller
from sipctl.model.equilibrium import side_equilibrium
from sipctl.params import MAX_GAIN, MAX_PARAMETER, ParameterError, PhysicalParams
from sipctl.simulation.pool import STATUS, PoolResult
from sipctl.simulation.runner import DIVERGENCE_BOUND
from sipctl.sweeps import store
from sipctl.sweeps.cluster import run_pool

Progress = Callable[[int, int], None]
SWEEP_T_FINAL = PAPER_HORIZON_S  # the paper's runs settle within 0.05 rad by 33 s (table1-2, fig5-ida)

__all__ = ["STATUS", "SWEEP_T_FINAL", "basin", "gains", "robustness", "perturbed_plants"]


GAIN_MAP_BYTES_PER_POINT = 1000  # the 4 x 4 Jacobian, its eigenvalues and the grid, with copies


def _check_run_settings(t_final: float, tol: float, dt_out: float) -> None:
    for name, v in (("t_final", t_final), ("tol", tol), ("dt_out", dt_out)):
        try:
            ok = math.isfinite(float(v)) and float(v) > 0
        except (TypeError, ValueError):
            ok = False
        if not ok:
            raise ParameterError(f"{name} must be a positive number, got {v!r}")
    if dt_out > t_final:
        raise ParameterError(f"dt_out ({dt_out:g}) must not exceed t_final ({t_final:g})")


def _check_states(name: str, values: Sequence[float]) -> None:
    """Start configurations (or their ranges) must be finite and within the divergence bound:
    a run that starts beyond it has diverged before it starts."""
    v = np.asarray(values, dtype=float)
    if v.shape != (2,) or not np.all(np.isfinite(v) & (np.abs(v) <= DIVERGENCE_BOUND)):
        raise ParameterError(f"{name} must be two finite numbers within +-{DIVERGENCE_BOUND:g}, got {values}")


# --- basins of attraction ---------------------------------------------------------------------


@dataclass
class BasinResult:
    """Per start configuration (arrays of shape ``grid``): did the loop reach ``q_d``?"""

    th0: np.ndarray  # (N0,) start theta0 values
    th1: np.ndarray  # (N1,) start theta1 values
    reached: np.ndarray  # bool: the run settled within tol by t_final (sipctl.metrics)
    time_to_reach: np.ndarray  # its settling time [s] (NaN if not reached)
    peak_torque: np.ndarray  # max |tau| over the run
    final_error: np.ndarray  # |q(t_final) - q_d|_inf
    status: np.ndarray  # codes into STATUS ("pending" for runs not done)
    meta: dict

    @property
    def done(self) -> np.ndarray:
        return self.status > 0

    def to_dict(self) -> dict:
        """A JSON-ready summary."""
        d = self.done
        return {**self.meta, "runs": int(d.sum()), "reached": int(self.reached[d].sum()),
                "reached_fraction": float(self.reached[d].mean()) if d.any() else 0.0,
                "diverged": int((self.status == 2).sum()), "failed": int((self.status == 3).sum()),
                "median_time_to_reach_s": _nanmedian(self.time_to_reach[d & self.reached]),
                "max_peak_torque": float(self.peak_torque[d].max()) if d.any() else 0.0}


def _nanmedian(a: np.ndarray) -> float | None:
    return float(np.median(a)) if a.size else None


def _recorder(todo: np.ndarray, arrays: dict[str, np.ndarray], q_d, checkpoint: store.Checkpoint,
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
        arrays["final_error"][g] = np.max(np.abs(r.x_final[:, :2] - np.asarray(q_d)), axis=1)
        for name, value in fields.items():
            arrays[name][g] = value(r)
        arrays["status"][g] = r.status
        count[0] += len(local)
        checkpoint()
        if progress:
            progress(count[0], total)

    return on_done


def basin(ctrl: Controller, params: PhysicalParams, grid: tuple[int, int] = (100, 100),
          th0_range: tuple[float, float] = (-2 * math.pi, 2 * math.pi),
          th1_range: tuple[float, float] = (-6 * math.pi, 6 * math.pi),
          q_d: Sequence[float] = (0.0, 0.0), t_final: float = SWEEP_T_FINAL, tol: float = SETTLE_TOL,
          out: str | Path | None = None, resume: bool = False, progress: Progress | None = None,
          rtol: float = 1e-6, atol: float = 1e-6, dt_out: float = 0.01,
          dask: str | None = None) -> BasinResult:
    """Basin of attraction of ``q_d`` on a ``grid`` of start configurations at rest.

    Each start ``(theta0, theta1, 0, 0)`` runs the closed loop (eq. (1) with the controller's
    law, eq. (21) for IDA-PBC) to ``t_final``; it *reached* ``q_d`` when it settled within
    ``tol`` (:mod:`sipctl.metrics`), and its time to reach is that settling time. The
    slowest closed-loop mode of Table I's gains is about 0.12 1/s (eq. (23)), so the default
    horizon is long (:data:`SWEEP_T_FINAL`).
    With ``out``, results are saved as they finish (``resume=True`` continues that file);
    with ``dask`` (a scheduler address) the runs go to that cluster in chunks (:func:`run_pool`).
    """
    if len(grid) != 2:
        raise ParameterError(f"grid must be two positive integers, got {grid}")
    n0, n1 = (parse_integer(v, "grid", minimum=1) for v in grid)
    _check_run_settings(t_final, tol, dt_out)
    for name, r in (("th0_range", th0_range), ("th1_range", th1_range)):
        _check_states(name, r)
    limits.check_sweep(float(n0) * n1, t_final, dt_out)
    th0 = np.linspace(*th0_range, n0)
    th1 = np.linspace(*th1_range, n1)
    Q0, Q1 = np.meshgrid(th0, th1, indexing="ij")
    n = n0 * n1
    meta = {"sweep": "basin", "controller": ctrl.name, "gains": list(ctrl.gains.values),
            "params": params.to_dict(), "grid": [n0, n1], "th0_range": list(th0_range),
            "th1_range": list(th1_range), "q_d": [float(v) for v in q_d], "t_final": t_final,
            "tol": tol, "rtol": rtol, "atol": atol, "dt_out": dt_out}
    arrays = {"th0": th0, "th1": th1, "reached": np.zeros(n, dtype=bool),
              "time_to_reach": np.full(n, np.nan), "peak_torque": np.full(n, np.nan),
              "final_error": np.full(n, np.nan), "status": np.zeros(n, dtype=np.int8)}
    path = Path(out) if out is not None else None
    with store.holding(path):  # a second sweep on this file fails at once
        store.resume_into(path, resume, meta, arrays, inputs=("th0", "th1"))
        todo = np.flatnonzero(arrays["status"] == 0)
        x0 = np.column_stack([Q0.ravel()[todo], Q1.ravel()[todo], np.zeros((len(todo), 2))])
        checkpoint = store.Checkpoint(path, meta, arrays)
        on_done = _recorder(todo, arrays, q_d, checkpoint, progress, {
            "reached": lambda r: np.isfinite(r.settle_time),  # finite only for completed runs
            "time_to_reach": lambda r: r.settle_time, "peak_torque": lambda r: r.peak_torque})

        with store.saving(checkpoint):  # saved at the end, on error and on Ctrl-C
            if len(todo):
                run_pool(ctrl, x0, q_d, params.vector(), on_done, dask=dask, t_final=t_final, tol=tol,
                         rtol=rtol, atol=atol, dt_out=dt_out)
    shape = (n0, n1)
    return BasinResult(th0=th0, th1=th1, meta=meta,
                       **{k: arrays[k].reshape(shape) for k in
                          ("reached", "time_to_reach", "peak_torque", "final_error", "status")})


# --- the Fig. 3 gain map --------------------------------------------------------------------


@dataclass
class GainMap:
    """Stability of ``q = q_d = 0`` over ``k x K_P`` (Fig. 3), two ways."""

    k: np.ndarray  # (Nk,)
    K_P: np.ndarray  # (Np,)
    max_real_eig: np.ndarray  # (Nk, Np): largest real part of eq. (23)'s eigenvalues
    stable_linearisation: np.ndarray  # max_real_eig < 0
    stable_boundary: np.ndarray  # k > k_min and K_P > kp_min (stability_boundary)
    kp_min: np.ndarray  # (Nk,) the exact boundary; nan where k <= k_min (no K_P works)
    k_min: float
    meta: dict

    def disagreements(self, margin: float = 1e-6) -> np.ndarray:
        """Grid points where the two disagree and that are not within ``margin`` (relative)
        of the exact boundary: this must be empty."""
        near = np.abs(self.K_P[None, :] - self.kp_min[:, None]) <= margin * np.maximum(
            1.0, np.abs(self.kp_min[:, None]))
        near |= (np.abs(self.k - self.k_min) <= margin * max(1.0, abs(self.k_min)))[:, None]
        return np.argwhere((self.stable_linearisation != self.stable_boundary) & ~near)

    def to_dict(self) -> dict:
        return {**self.meta, "points": int(self.stable_boundary.size),
                "stable_points": int(self.stable_linearisation.sum()),
                "disagreements_off_boundary": int(len(self.disagreements())), "k_min": self.k_min}


def gains(k_values: Sequence[float], kp_values: Sequence[float], K_B: float = 10.0, K_V: float = 1.0,
          params: PhysicalParams | None = None, progress: Progress | None = None) -> GainMap:
    """Fig. 3: closed-loop stability of the upright equilibrium over a ``k x K_P`` grid.

    For each point, the eigenvalues of the generated Jacobian of ``closed_loop_ida_pbc`` at
    ``x = 0, q_d = 0`` (eq. (23)) and, next to them, the exact condition
    ``k > k_min and K_P > kp_min`` of the derivation (``stability_boundary``), both from
    :func:`sipctl.analysis.stability_map`. ``params`` supplies ``m, l, D, g, beta`` (its ``k``
    is replaced by the grid's).
    """
    params = params or PhysicalParams()
    k_values = np.asarray(k_values, dtype=float)
    kp_values = np.asarray(kp_values, dtype=float)
    nk, npp = len(k_values), len(kp_values)
    if nk == 0 or npp == 0:
        raise ParameterError("k_values and kp_values must not be empty")
    for name, values, bound in (("k", k_values, MAX_PARAMETER), ("K_P", kp_values, MAX_GAIN)):
        if not np.all(np.isfinite(values) & (np.abs(values) <= bound)):
            raise ParameterError(f"the {name} values must be finite and at most {bound:g} in magnitude")
    limits.check_points(float(nk) * npp, GAIN_MAP_BYTES_PER_POINT, "a gain map")
    smap = analysis.stability_map(params, K_B, k_values, kp_values, K_V, k_curve=k_values)
    max_re = smap.max_real_eig.reshape(npp, nk).T  # meshgrid order is K_P-major
    kp_min = smap.kp_curve  # NaN where k <= k_min: no K_P stabilises
    bound = np.nan_to_num(kp_min, nan=np.inf)[:, None]
    stable_b = np.isfinite(kp_min)[:, None] & (kp_values[None, :] > bound)
    if progress:
        progress(nk * npp, nk * npp)
    meta = {"sweep": "gains", "K_B": K_B, "K_V": K_V, "params": params.to_dict(),
            "k_range": [float(k_values.min()), float(k_values.max())],
            "kp_range": [float(kp_values.min()), float(kp_values.max())], "grid": [nk, npp]}
    return GainMap(k=k_values, K_P=kp_values, max_real_eig=max_re, stable_linearisation=max_re < 0,
                   stable_boundary=stable_b, kp_min=kp_min, k_min=smap.k_min, meta=meta)


# --- robustness to plant-parameter error -------------------------------------------------------

PERTURBED = ("m", "D", "k", "beta")


@dataclass
class RobustnessResult:
    """Monte-Carlo over mismatched plants (arrays of length ``n``)."""

    plants: np.ndarray  # (n, 6) plant parameter vectors [m, l, D, g, beta, k]
    success: np.ndarray  # the run settled within tol by t_final (sipctl.metrics)
    rmse: np.ndarray  # (n, 2) RMSE of theta0, theta1 on the output grid (Sec. IV-C)
    cost: np.ndarray  # |int tau dt| (Sec. IV-C)
    final_error: np.ndarray
    status: np.ndarray  # codes into STATUS
    meta: dict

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
                "rmse_theta0": q(self.rmse[d, 0]), "rmse_theta1": q(self.rmse[d, 1]),
                "cost": q(self.cost[d])}


def perturbed_plants(nominal: PhysicalParams, spread: float, n: int, seed: int = 0) -> np.ndarray:
    """``n`` plant vectors with ``m, D, k, beta`` each scaled by ``1 + spread * U(-1, 1)``."""
    if not (0 <= spread < 1):
        raise ParameterError(f"spread must be in [0, 1), got {spread}")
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
               out: str | Path | None = None, resume: bool = False,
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
    _check_run_settings(t_final, tol, dt_out)
    limits.check_sweep(n, t_final, dt_out)
    if q0 is None:
        q0 = side_equilibrium(nominal)
    _check_states("q0", q0)
    plants = perturbed_plants(nominal, spread, n, seed)
    meta = {"sweep": "robustness", "controller": ctrl.name, "gains": list(ctrl.gains.values),
            "nominal": nominal.to_dict(), "spread": spread, "perturbed": list(PERTURBED), "n": n,
            "seed": seed, "q0": [float(v) for v in q0], "q_d": [float(v) for v in q_d],
            "t_final": t_final, "dt_out": dt_out, "tol": tol, "rtol": rtol, "atol": atol}
    arrays = {"plants": plants, "success": np.zeros(n, dtype=bool), "rmse": np.full((n, 2), np.nan),
              "cost": np.full(n, np.nan), "final_error": np.full(n, np.nan),
              "status": np.zeros(n, dtype=np.int8)}
    path = Path(out) if out is not None else None
    with store.holding(path):  # a second sweep on this file fails at once
        store.resume_into(path, resume, meta, arrays, inputs=("plants",))
        checkpoint = store.Checkpoint(path, meta, arrays)
        todo = np.flatnonzero(arrays["status"] == 0)
        x0 = np.tile([*q0, 0.0, 0.0], (len(todo), 1))
        on_done = _recorder(todo, arrays, q_d, checkpoint, progress, {
            "success": lambda r: np.isfinite(r.settle_time), "rmse": lambda r: r.rmse,
            "cost": lambda r: r.control_cost})

        with store.saving(checkpoint):  # saved at the end, on error and on Ctrl-C
            if len(todo):
                run_pool(ctrl, x0, q_d, plants[todo], on_done, model=nominal.vector(), dask=dask,
                         t_final=t_final, tol=tol, rtol=rtol, atol=atol, dt_out=dt_out)
    return RobustnessResult(meta=meta, **arrays)
