"""Sweeps over thousands of closed-loop runs: basins of attraction, the Fig. 3 gain map, and
robustness to plant-parameter error.

- :func:`basin`: a grid of start configurations ``q0`` at rest, each integrated to ``t_final``
  with the closed loop of eq. (1) under one controller (eq. (21), or the PD / FL laws of
  Sec. IV-B). Runs are batched through the generated ``rollout_batch_<c>`` (100 steps of
  Radau IIA for 64 runs per C call, on the generated code's threads), each run with its own
  step size (:func:`rollout_pool`).
- :func:`gains`: closed-loop stability of ``q = 0`` over a ``k x K_P`` grid from the
  generated linearisation (the Jacobian of ``closed_loop_ida_pbc`` at the origin, eq. (23))
  next to the exact boundary ``stability_boundary`` of the derivation (Fig. 3).
- :func:`robustness`: Monte-Carlo over plant parameters ``m, D, k, beta`` perturbed by a
  relative spread while the controller keeps its nominal model. The generated
  ``closed_loop_<c>`` take one ``params`` vector for plant and controller alike, so the
  mismatched loop is composed from two generated pieces, ``ctrl_<c>`` (nominal parameters)
  and ``sip_forward_dynamics`` (plant parameters), mapped over the batch and integrated by
  SciPy's Radau with a block-diagonal Jacobian sparsity.

Every sweep reports progress through a callback ``progress(done, total)``, writes its
results to an NPZ file as they finish (atomically: an interrupted sweep keeps every finished
run) and can ``resume`` from that file.
"""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from sipctl import generated
from sipctl.controllers import Controller
from sipctl.params import ParameterError, PhysicalParams

Progress = Callable[[int, int], None]

STATUS = ("pending", "ok", "diverged", "failed")  # codes 0..3 in the ``status`` arrays
DIVERGENCE_BOUND = 1e6
NEWTON_TOL = 1e-8  # largest accepted last Newton update, relative to 1 + |x|


# --- the batched integrator ---------------------------------------------------------------


@dataclass
class PoolResult:
    """Per-run summaries of :func:`rollout_pool` (arrays of length ``n``)."""

    x_final: np.ndarray  # (n, 4) state at t_final (or where the run stopped)
    t_end: np.ndarray  # time reached
    status: np.ndarray  # codes into STATUS
    peak_torque: np.ndarray  # max |tau| over the run, t = 0 included
    settle_time: np.ndarray  # last time |q - q_d|_inf > tol (0 if never); inf if not settled
    sq_error: np.ndarray  # int |q - q_d|^2 dt per coordinate, (n, 2), trapezoidal on the steps
    torque_integral: np.ndarray  # int tau dt, trapezoidal on the steps
    steps: np.ndarray  # accepted steps
    rejected: np.ndarray  # rejected chunks
    stats: dict = field(default_factory=dict)

    def rmse(self) -> np.ndarray:
        """RMSE of ``theta0, theta1`` against ``q_d`` over ``[0, t_end]`` (Sec. IV-C), (n, 2)."""
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.sqrt(self.sq_error / self.t_end[:, None])

    def control_cost(self) -> np.ndarray:
        """``|int tau dt|``, the paper's cost (Sec. IV-C)."""
        return np.abs(self.torque_integral)


def rollout_pool(ctrl: Controller, x0: np.ndarray, q_d: Sequence[float], params: np.ndarray,
                 t_final: float = 10.0, tol: float = 0.1, h0: float = 1e-4, h_max: float = 5e-3,
                 on_done: Callable[[np.ndarray, PoolResult], None] | None = None,
                 lanes: int | None = None) -> PoolResult:
    """Integrate ``n`` closed-loop runs of eq. (1) from ``x0`` (n, 4) to ``t_final``.

    ``params`` is one parameter vector ``[m, l, D, g, beta, k]`` or one per run, (n, 6).
    The runs stream through a pool of ``lanes`` slots (a multiple of the generated batch
    size, 64); each call of ``rollout_batch_<c>`` advances every slot by 100 fixed Radau IIA
    steps of its own size ``h``. A chunk whose simplified Newton iterations did not converge
    (or that produced NaN) is redone from its start with ``h / 4``; an accepted one lets ``h``
    double, up to ``h_max``. The start is violent (hundreds of N m at ``t = 0``), so ``h0``
    is small; ``h_max`` bounds the error on the slow part (measured in benchmarks/results.md).
    ``on_done(indices, result)`` is called whenever runs finish.
    """
    fn = generated.function(f"rollout_batch_{ctrl.name}")
    batch = fn.size2_in(0)
    steps = fn.size2_out(0) // batch
    x0 = np.atleast_2d(np.asarray(x0, dtype=float))
    n = len(x0)
    params = np.asarray(params, dtype=float)
    params = np.tile(params, (n, 1)) if params.ndim == 1 else params
    q_d = np.asarray(q_d, dtype=float)
    gains = ctrl.gains.vector()
    lanes = lanes or batch * max(1, min(8, math.ceil(n / batch)))
    lanes = batch * math.ceil(lanes / batch)

    res = PoolResult(x_final=x0.copy(), t_end=np.zeros(n), status=np.zeros(n, dtype=np.int8),
                     peak_torque=np.zeros(n), settle_time=np.zeros(n), sq_error=np.zeros((n, 2)),
                     torque_integral=np.zeros(n), steps=np.zeros(n, dtype=np.int64),
                     rejected=np.zeros(n, dtype=np.int64))
    if n == 0:
        return res
    tau_fn = generated.function(f"ctrl_{ctrl.name}").map(n)
    tau0 = np.array(tau_fn(x0.T, np.tile(q_d[:, None], (1, n)), params.T,
                           np.tile(gains[:, None], (1, n)))).ravel()
    res.peak_torque[:] = np.abs(tau0)
    err0 = np.abs(x0[:, :2] - q_d)
    res.settle_time[:] = np.where(np.max(err0, axis=1) > tol, 0.0, -1.0)  # -1: inside so far
    last_e2, last_tau = err0**2, tau0.copy()

    # lane state: run index (-1 = idle), state, time, step size
    idx = np.full(lanes, -1)
    x = np.zeros((lanes, 4))
    t = np.zeros(lanes)
    h = np.full(lanes, h0)
    queue = list(range(n))[::-1]
    qd_in = np.tile(q_d[:, None], (1, batch))
    g_in = np.tile(gains[:, None], (1, batch))
    calls = 0
    start = time.perf_counter()

    def fill() -> None:
        for lane in np.flatnonzero(idx < 0):
            if not queue:
                break
            i = queue.pop()
            idx[lane], x[lane], t[lane], h[lane] = i, x0[i], 0.0, h0

    fill()
    while np.any(idx >= 0):
        active = np.flatnonzero(idx >= 0)
        finished: list[int] = []
        for b0 in range(0, len(active), batch):
            sel = active[b0:b0 + batch]
            pad = np.concatenate([sel, np.repeat(sel[:1], batch - len(sel))])
            h_try = np.minimum(h[pad], (t_final - t[pad]) / steps)
            X, tau, upd = fn(x[pad].T, h_try[None, :], qd_in, params[idx[pad]].T, g_in)
            calls += 1
            X = np.asarray(X).reshape(4, batch, steps)[:, :len(sel)].transpose(1, 2, 0)
            tau = np.asarray(tau).reshape(batch, steps)[:len(sel)]
            upd = np.asarray(upd).reshape(batch, steps)[:len(sel)]
            finite = np.all(np.isfinite(X), axis=(1, 2)) & np.all(np.isfinite(upd), axis=1)
            with np.errstate(invalid="ignore"):
                scale = 1.0 + np.max(np.abs(X), axis=(1, 2))
                conv = finite & (np.max(upd, axis=1) <= NEWTON_TOL * scale)
            for j, lane in enumerate(sel):
                i = idx[lane]
                hj = h_try[j]
                if not conv[j]:
                    res.rejected[i] += 1
                    h[lane] = hj / 4
                    if h[lane] < 1e-12:
                        res.status[i], res.t_end[i], res.x_final[i] = 3, t[lane], x[lane]
                        finished.append(lane)
                    continue
                times = t[lane] + hj * np.arange(1, steps + 1)
                e = np.abs(X[j, :, :2] - q_d)
                outside = np.max(e, axis=1) > tol
                if outside.any():
                    res.settle_time[i] = times[np.flatnonzero(outside)[-1]]
                e2 = e**2
                res.sq_error[i] += hj * (0.5 * (last_e2[i] + e2[-1]) + e2[:-1].sum(axis=0))
                res.torque_integral[i] += hj * (0.5 * (last_tau[i] + tau[j, -1]) + tau[j, :-1].sum())
                last_e2[i], last_tau[i] = e2[-1], tau[j, -1]
                res.peak_torque[i] = max(res.peak_torque[i], np.max(np.abs(tau[j])))
                res.steps[i] += steps
                x[lane], t[lane] = X[j, -1], times[-1]
                h[lane] = min(2 * h[lane], h_max) if hj >= h[lane] * (1 - 1e-12) else h[lane]
                if np.max(np.abs(x[lane])) > DIVERGENCE_BOUND:
                    res.status[i] = 2
                elif t[lane] >= t_final * (1 - 1e-12):
                    res.status[i] = 1
                else:
                    continue
                res.t_end[i], res.x_final[i] = t[lane], x[lane]
                finished.append(lane)
        if finished:
            done = idx[finished].copy()
            idx[finished] = -1
            fill()
            if on_done:
                on_done(done, res)
    res.settle_time[res.settle_time < 0] = 0.0
    res.stats = {"calls": calls, "lanes": lanes, "wall_time_s": time.perf_counter() - start,
                 "h0": h0, "h_max": h_max, "steps_per_call": steps, "batch": batch}
    return res
