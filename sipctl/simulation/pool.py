"""The batched closed-loop integrator behind every sweep.

:func:`rollout_pool` streams ``n`` runs of eq. (1) in closed loop through lanes of the
generated ``integrate_batch_<c>`` (64 runs per C call, each advanced by hundreds of
error-controlled Radau IIA attempts on the generated code's threads) and keeps, per run, the
figures of merit of :mod:`sipctl.metrics` on the same output grid as
:mod:`sipctl.simulation.runner`: settling, RMSE, cost, peak torque.

With ``early_stop``, a run that has entered an invariant region inside the settling band
(:mod:`sipctl.simulation.certificate`: IDA-PBC's ``{H_d < c}``) stops after the call in which
it did: its ``status`` (``ok``) and settling time are those of the full run; its ``t_stop`` is
where it stopped, and the figures that need the rest of the run are then partial
(:class:`PoolResult`).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, fields

import numpy as np

from sipctl.metrics import SETTLE_TOL
from sipctl.model import generated
from sipctl.model.calls import BufferedCall, mapped
from sipctl.model.catalogue import Controller
from sipctl.model.catalogue import model as model_info
from sipctl.simulation import certificate, radau
from sipctl.simulation.contract import output_grid
from sipctl.simulation.divergence import MAX_ATTEMPTS
from sipctl.simulation.generated_radau import X as XS
from sipctl.simulation.generated_radau import dense_output, step_divergence

STATUS = ("pending", "ok", "diverged", "failed")  # codes 0..3 in the ``status`` arrays


@dataclass
class PoolResult:
    """Per-run summaries of :func:`rollout_pool` (arrays of length ``n``)."""

    x_final: np.ndarray  # (n, n_x) state at t_final (or where the run stopped)
    t_end: np.ndarray  # time reached
    status: np.ndarray  # codes into STATUS
    peak_torque: np.ndarray  # max |tau| over the run, t = 0 included
    settle_time: np.ndarray  # settling time (sipctl.metrics); NaN if not settled or not finished
    last_outside: np.ndarray  # index of the last output sample outside tol (-1: none so far)
    max_abs_theta: np.ndarray  # (n, 2) largest |theta0|, |theta1| at step ends and samples
    sq_error: np.ndarray  # sum of |q - q_d|^2 over the output samples, per coordinate, (n, 2)
    samples: np.ndarray  # output samples so far (t = 0 included)
    torque_integral: np.ndarray  # int tau dt, trapezoidal on the output samples
    steps: np.ndarray  # accepted steps
    rejected: np.ndarray  # rejected attempts
    attempts: np.ndarray  # step attempts tried (accepted + rejected)
    # where a run stopped early, certified (sipctl.simulation.certificate); NaN: it ran to t_final.
    # For such a run x_final, peak_torque, sq_error, samples and torque_integral cover [0, t_stop]
    # only (peak_torque is then a lower bound of the full run's; rmse and control_cost are NaN).
    t_stop: np.ndarray = field(default_factory=lambda: np.zeros(0))
    stats: dict = field(default_factory=dict)

    @property
    def stopped_early(self) -> np.ndarray:
        """Per run: did it stop early, certified (``t_stop`` finite)?"""
        return np.isfinite(self.t_stop)

    @property
    def rmse(self) -> np.ndarray:
        """RMSE of ``theta0, theta1`` against ``q_d`` on the uniform output grid (Sec. IV-C),
        (n, 2): the same number as :attr:`Trajectory.rmse`; NaN for a run that stopped early
        (not computed)."""
        return np.where(self.stopped_early[:, None], np.nan, np.sqrt(self.sq_error / self.samples[:, None]))

    @property
    def control_cost(self) -> np.ndarray:
        """``|int tau dt|``, the paper's cost (Sec. IV-C); NaN for a run that stopped early."""
        return np.where(self.stopped_early, np.nan, np.abs(self.torque_integral))

    def take(self, rows: np.ndarray) -> PoolResult:
        """The summaries of ``rows`` only, in that order."""
        return PoolResult(**{f.name: getattr(self, f.name)[rows] for f in fields(self)
                             if f.name != "stats"}, stats=self.stats)


def _torques(ctrl: Controller, samples: list, q_d: np.ndarray, model: np.ndarray,
             gains: np.ndarray) -> list[np.ndarray]:
    """The control law at every sampled state of one batch call, in one mapped call (padded
    to a power of two, so that only a few mapped functions are ever built)."""
    if not samples:
        return []
    X = np.vstack([x for _, _, x in samples])
    P = np.vstack([np.tile(model[j], (len(t), 1)) for j, t, _ in samples])
    n = len(X)
    size = 1 << max(6, (n - 1).bit_length())
    pad = size - n
    X, P = np.vstack([X, np.repeat(X[:1], pad, axis=0)]), np.vstack([P, np.repeat(P[:1], pad, axis=0)])
    law = mapped(ctrl.info.functions["ctrl"], size)
    tau = law(X.ravel(), np.tile(q_d, size), P.ravel(), np.tile(gains, size))[0]
    return np.split(tau[:n].copy(), np.cumsum([len(t) for _, t, _ in samples])[:-1])


def rollout_pool(ctrl: Controller, x0: np.ndarray, q_d: Sequence[float], params: np.ndarray,
                 t_final: float = 10.0, tol: float = SETTLE_TOL, rtol: float = 1e-6, atol: float = 1e-6,
                 dt_out: float = 0.01, model: np.ndarray | None = None,
                 on_done: Callable[[np.ndarray, PoolResult], None] | None = None,
                 lanes: int | None = None, early_stop: bool = False) -> PoolResult:
    """Integrate ``n`` closed-loop runs of eq. (1) from ``x0`` (n, n_x) to ``t_final``.

    ``params`` is one plant parameter vector ``[m, l, D, g, beta, k, tau_max]`` or one per run;
    ``model`` (default: ``params``) is what the controller believes, likewise.
    The runs stream through a pool of ``lanes`` slots (a multiple of the generated batch
    size, 64); each call of ``integrate_batch_<c>`` advances every slot by a few hundred
    error-controlled Radau IIA attempts (``rtol``, ``atol``), all in generated C on its
    threads. The summaries (peak torque, settling within ``tol``, squared error, torque
    integral) are taken
    on the ``dt_out`` grid, read off each step's collocation polynomial
    (:func:`sipctl.simulation.generated_radau.dense_output`), as :func:`sipctl.simulation.runner.simulate`
    does.
    ``on_done(indices, result)`` is called whenever runs finish, with ``result`` holding the
    summaries of exactly those runs (:meth:`PoolResult.take`).
    ``early_stop``: stop each run whose last sample of a call is certified
    (:mod:`sipctl.simulation.certificate`; runs without a certificate go to ``t_final``);
    ``stats["early_stop"]`` says how many stopped and the simulated time not integrated.
    """
    fn = ctrl.function("integrate_batch")
    call = BufferedCall(fn)
    batch = fn.size2_in(0)
    attempts = fn.size2_out(0) // batch
    x0 = np.atleast_2d(np.asarray(x0, dtype=float))
    nq = model_info().n_q
    n = len(x0)
    params = np.asarray(params, dtype=float)
    params = np.tile(params, (n, 1)) if params.ndim == 1 else params
    model = params if model is None else np.asarray(model, dtype=float)
    model = np.tile(model, (n, 1)) if model.ndim == 1 else model
    q_d = np.asarray(q_d, dtype=float)
    gains = ctrl.gains.vector()
    lanes = lanes or batch * max(1, min(8, math.ceil(n / batch)))
    lanes = batch * math.ceil(lanes / batch)

    res = PoolResult(x_final=x0.copy(), t_end=np.zeros(n), status=np.zeros(n, dtype=np.int8),
                     peak_torque=np.zeros(n), settle_time=np.full(n, np.nan),
                     last_outside=np.full(n, -1, dtype=np.int64), max_abs_theta=np.abs(x0[:, :nq]),
                     sq_error=np.zeros((n, nq)),
                     samples=np.ones(n, dtype=np.int64), torque_integral=np.zeros(n),
                     steps=np.zeros(n, dtype=np.int64), rejected=np.zeros(n, dtype=np.int64),
                     attempts=np.zeros(n, dtype=np.int64), t_stop=np.full(n, np.nan))
    levels: dict[bytes, certificate.Level | None] = {}
    reasons: set[str] = set()

    def level_of(i: int) -> certificate.Level | None:
        key = params[i].tobytes() + model[i].tobytes()
        if key not in levels:
            levels[key], why = certificate.level_for(ctrl, params[i], q_d, tol, model=model[i])
            if why:
                reasons.add(why)
        return levels[key]

    if early_stop:  # each distinct plant's level once, up front (the reasons for none said in stats)
        for i in range(n):
            level_of(i)
    if n == 0:
        return res
    tau_start = ctrl.function("ctrl").map(n)
    limit = params[:, model_info().parameter_names.index("tau_max")]  # per plant; inf: no limit
    tau0 = np.array(tau_start(x0.T, np.tile(q_d[:, None], (1, n)), model.T,
                              np.tile(gains[:, None], (1, n)))).ravel()
    tau0 = np.clip(tau0, -limit, limit)  # the torques are the applied ones, as in simulate
    res.peak_torque[:] = np.abs(tau0)
    err0 = np.abs(x0[:, :nq] - q_d)
    res.last_outside[:] = np.where(~(np.max(err0, axis=1) <= tol), 0, -1)  # NaN counts as outside
    res.sq_error[:] = err0**2
    last_tau = tau0.copy()

    idx = np.full(lanes, -1)  # run index per lane (-1 = idle)
    n_s = fn.size1_in(0)
    s = np.zeros((lanes, n_s))  # [t, h, x, integrator memory] per lane (sipctl.simulation.radau.STATE_LAYOUT)
    queue = list(range(n))[::-1]
    fixed = [np.full((1, batch), t_final), np.tile([[rtol], [atol]], (1, batch)),
             np.tile(q_d[:, None], (1, batch)), None, np.tile(gains[:, None], (1, batch)), None]
    grid = output_grid(t_final, dt_out)  # the same samples as simulate()
    emitted = np.ones(n, dtype=np.int64)  # grid samples done per run (t = 0 included)
    threads = generated.manifest()["batch"]["threads"]
    finished_state = radau.initial_state(t_final, 1.0, np.zeros(x0.shape[1]))
    calls = computed = 0
    start = time.perf_counter()

    def fill() -> None:
        for lane in np.flatnonzero(idx < 0):
            if not queue:
                break
            i = queue.pop()
            idx[lane] = i
            s[lane] = radau.initial_state(0.0, 1e-4, x0[i])

    fill()
    while np.any(idx >= 0):
        active = np.flatnonzero(idx >= 0)
        finished: list[int] = []
        for b0 in range(0, len(active), batch):
            sel = active[b0:b0 + batch]
            # Columns of the call: the lanes spread over the generated code's threads, the rest
            # padded with a finished run (t = t_end), whose attempts cost nothing.
            cols = (np.arange(len(sel)) % threads) * (batch // threads) + np.arange(len(sel)) // threads
            S_in = np.tile(finished_state[:, None], (1, batch))
            S_in[:, cols] = s[sel].T
            P_in = np.tile(params[idx[sel[0]]][:, None], (1, batch))
            M_in = np.tile(model[idx[sel[0]]][:, None], (1, batch))
            P_in[:, cols], M_in[:, cols] = params[idx[sel]].T, model[idx[sel]].T
            fixed[3], fixed[5] = P_in, M_in
            S, R = call(*[np.ravel(a, order="F") for a in (S_in, *fixed)])  # zero-copy outputs
            calls += 1
            S = S.reshape(batch * attempts, n_s).T.reshape(n_s, batch, attempts)
            R = R.reshape(batch * attempts, -1).T.reshape(-1, batch, attempts)
            computed += int(np.count_nonzero(R[2] > 0))
            S, R = S[:, cols], R[:, cols]
            samples = []  # (lane slot j, times, states) of every lane that reached grid times
            for j, lane in enumerate(sel):
                i = idx[lane]
                rec = R[:, j, :].T
                acc = rec[:, 0] > 0.5
                moved = int(np.count_nonzero(acc))
                res.steps[i] += moved
                res.rejected[i] += int(np.count_nonzero(rec[:, 2] > 0)) - moved
                t_new = S[0, j, -1]
                pending = grid[emitted[i]:]
                times = pending[pending <= t_new * (1 + 1e-12)]
                x_before = np.vstack([s[lane, XS], S[XS, j, :-1].T])
                X = dense_output(x_before, rec, times) if len(times) else np.zeros((0, x0.shape[1]))
                if len(times) and times[-1] >= t_final * (1 - 1e-12):
                    X[-1] = S[XS, j, -1]  # the last step ends exactly at t_final
                # the terminal event of simulate(): a sample or any accepted step's end beyond the
                # bound; the samples before it are kept
                bad = step_divergence(x_before, rec, S[XS, j, :].T, times, X)
                if bad is not None:
                    times, X = times[:bad.keep], X[:bad.keep]
                    res.status[i] = 2
                    acc = acc & (np.arange(len(acc)) < bad.attempt)
                ends = np.abs(S[XS, j, :][:nq, acc])
                if ends.size:
                    res.max_abs_theta[i] = np.maximum(res.max_abs_theta[i], ends.max(axis=1))
                if len(times):
                    samples.append((j, times, X))
                res.attempts[i] += int(np.count_nonzero(rec[:, 2] > 0))
                s[lane] = S[:, j, -1]
            taus = _torques(ctrl, samples, q_d, model[idx[sel]], gains)
            for (j, times, X), tj in zip(samples, taus, strict=True):
                i = idx[sel[j]]
                tj = np.clip(tj, -limit[i], limit[i])
                e = np.abs(X[:, :nq] - q_d)
                outside = ~(np.max(e, axis=1) <= tol)
                if outside.any():
                    res.last_outside[i] = emitted[i] + np.flatnonzero(outside)[-1]
                res.sq_error[i] += np.sum(e**2, axis=0)
                res.samples[i] += len(times)
                dts = np.diff(np.r_[res.t_end[i], times])
                prev_tau = np.r_[last_tau[i], tj[:-1]]
                res.torque_integral[i] += np.sum(dts * 0.5 * (prev_tau + tj))
                res.peak_torque[i] = max(res.peak_torque[i], np.max(np.abs(tj)))
                last_tau[i] = tj[-1]
                res.t_end[i], res.x_final[i] = times[-1], X[-1]
                emitted[i] += len(times)
            if early_stop:
                _certify(res, [(idx[sel[j]], X[-1]) for j, _, X in samples], level_of, emitted, grid)
            for lane in sel:
                i = idx[lane]
                if res.status[i] == 0:
                    if emitted[i] >= len(grid):
                        res.status[i] = 1
                        if res.last_outside[i] < len(grid) - 1:  # the last sample is inside tol
                            res.settle_time[i] = grid[res.last_outside[i] + 1]
                    elif not s[lane, 1] > 1e-14 * max(1.0, s[lane, 0]) or res.attempts[i] > MAX_ATTEMPTS:
                        res.status[i] = 3  # step size underflow, or no end in sight
                if res.status[i] != 0:
                    finished.append(lane)
        if finished:
            done = idx[finished].copy()
            idx[finished] = -1
            fill()
            if on_done:
                on_done(done, res.take(done))
    # attempts_computed: every attempt the C calls ran, padding included (it should have none)
    res.stats = {"calls": calls, "lanes": lanes, "attempts_computed": computed,
                 "wall_time_s": time.perf_counter() - start,
                 "rtol": rtol, "atol": atol, "dt_out": dt_out, "attempts_per_call": attempts,
                 "batch": batch, "early_stop": _early_stop_stats(res, early_stop, t_final, levels, reasons)}
    return res


def _certify(res: PoolResult, last: list[tuple[int, np.ndarray]], level_of, emitted: np.ndarray,
             grid: np.ndarray) -> None:
    """Stop the runs whose last sample of this call is certified: ``status`` ok, the settling
    time the one known (every later sample is inside the band), ``t_stop`` that sample's time."""
    groups: dict[int, tuple[certificate.Level, list[int], list[np.ndarray]]] = {}
    for i, x in last:
        if res.status[i] != 0 or emitted[i] >= len(grid):
            continue
        lv = level_of(i)
        if lv is not None:
            groups.setdefault(id(lv), (lv, [], []))[1].append(i)
            groups[id(lv)][2].append(x)
    for lv, rows, X in groups.values():
        for i in np.asarray(rows)[lv.certified(np.vstack(X))]:
            res.status[i] = 1
            res.settle_time[i] = grid[res.last_outside[i] + 1]  # the last sample is inside the band
            res.t_stop[i] = res.t_end[i]


def _early_stop_stats(res: PoolResult, enabled: bool, t_final: float, levels: dict,
                      reasons: set[str]) -> dict:
    """What ``stats["early_stop"]`` says: enabled, runs stopped, the simulated time not
    integrated, each certificate level used, and why runs had none."""
    stopped = res.stopped_early
    return {"enabled": enabled, "stopped": int(stopped.sum()), "runs": len(stopped),
            "simulated_s_saved": float(np.sum(t_final - res.t_stop[stopped])),
            "simulated_s_total": float(t_final * len(stopped)),
            "levels": [lv.to_dict() for lv in levels.values() if lv is not None],
            "no_certificate": sorted(reasons)}
