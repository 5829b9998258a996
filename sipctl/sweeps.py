"""Sweeps over thousands of closed-loop runs: basins of attraction, the Fig. 3 gain map, and
robustness to plant-parameter error.

- :func:`basin`: a grid of start configurations ``q0`` at rest, each integrated to ``t_final``
  with the closed loop of eq. (1) under one controller (eq. (21), or the PD / FL laws of
  Sec. IV-B). Runs are batched through the generated ``integrate_batch_<c>`` (hundreds of
  error-controlled Radau IIA attempts for 64 runs per C call, on the generated code's
  threads; :func:`rollout_pool`).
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
from dataclasses import dataclass, field, fields
from functools import cache
from pathlib import Path

import numpy as np

from sipctl import analysis, generated
from sipctl.controllers import Controller
from sipctl.equilibria import side_equilibrium
from sipctl.params import ParameterError, PhysicalParams
from sipctl.simulate import MAX_ATTEMPTS, BufferedCall, dense_output, first_diverged, output_grid

Progress = Callable[[int, int], None]

STATUS = ("pending", "ok", "diverged", "failed")  # codes 0..3 in the ``status`` arrays
DASK_CHUNK = 512  # runs per Dask task


# --- the batched integrator ---------------------------------------------------------------


@dataclass
class PoolResult:
    """Per-run summaries of :func:`rollout_pool` (arrays of length ``n``)."""

    x_final: np.ndarray  # (n, 4) state at t_final (or where the run stopped)
    t_end: np.ndarray  # time reached
    status: np.ndarray  # codes into STATUS
    peak_torque: np.ndarray  # max |tau| over the run, t = 0 included
    settle_time: np.ndarray  # last sample time with |q - q_d|_inf > tol (0 if never)
    sq_error: np.ndarray  # sum of |q - q_d|^2 over the output samples, per coordinate, (n, 2)
    samples: np.ndarray  # output samples so far (t = 0 included)
    torque_integral: np.ndarray  # int tau dt, trapezoidal on the output samples
    steps: np.ndarray  # accepted steps
    rejected: np.ndarray  # rejected attempts
    attempts: np.ndarray  # attempts paid for (whole calls of the generated driver)
    stats: dict = field(default_factory=dict)

    def rmse(self) -> np.ndarray:
        """RMSE of ``theta0, theta1`` against ``q_d`` on the uniform output grid (Sec. IV-C),
        (n, 2): the same number as :meth:`Trajectory.rmse`."""
        return np.sqrt(self.sq_error / self.samples[:, None])

    def control_cost(self) -> np.ndarray:
        """``|int tau dt|``, the paper's cost (Sec. IV-C)."""
        return np.abs(self.torque_integral)

    def take(self, rows: np.ndarray) -> PoolResult:
        """The summaries of ``rows`` only, in that order."""
        return PoolResult(**{f.name: getattr(self, f.name)[rows] for f in fields(self)
                             if f.name != "stats"}, stats=self.stats)


@cache
def _tau_call(name: str, n: int) -> BufferedCall:
    return BufferedCall(generated.function(f"ctrl_{name}").map(n))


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
    tau = _tau_call(ctrl.name, size)(X.ravel(), np.tile(q_d, size), P.ravel(), np.tile(gains, size))[0]
    return np.split(tau[:n].copy(), np.cumsum([len(t) for _, t, _ in samples])[:-1])


def rollout_pool(ctrl: Controller, x0: np.ndarray, q_d: Sequence[float], params: np.ndarray,
                 t_final: float = 10.0, tol: float = 0.1, rtol: float = 1e-6, atol: float = 1e-6,
                 dt_out: float = 0.01, model: np.ndarray | None = None,
                 on_done: Callable[[np.ndarray, PoolResult], None] | None = None,
                 lanes: int | None = None) -> PoolResult:
    """Integrate ``n`` closed-loop runs of eq. (1) from ``x0`` (n, 4) to ``t_final``.

    ``params`` is one plant parameter vector ``[m, l, D, g, beta, k]`` or one per run, (n, 6);
    ``model`` (default: ``params``) is what the controller believes, likewise.
    The runs stream through a pool of ``lanes`` slots (a multiple of the generated batch
    size, 64); each call of ``integrate_batch_<c>`` advances every slot by a few hundred
    error-controlled Radau IIA attempts (``rtol``, ``atol``), all in generated C on its
    threads. The summaries (peak torque, settling, squared error, torque integral) are taken
    on the ``dt_out`` grid, read off each step's collocation polynomial
    (:func:`sipctl.simulate.dense_output`), as :func:`sipctl.simulate.simulate` does.
    ``on_done(indices, result)`` is called whenever runs finish, with ``result`` holding the
    summaries of exactly those runs (:meth:`PoolResult.take`).
    """
    fn = generated.function(f"integrate_batch_{ctrl.name}")
    batch = fn.size2_in(0)
    attempts = fn.size2_out(0) // batch
    x0 = np.atleast_2d(np.asarray(x0, dtype=float))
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
                     peak_torque=np.zeros(n), settle_time=np.zeros(n), sq_error=np.zeros((n, 2)),
                     samples=np.ones(n, dtype=np.int64), torque_integral=np.zeros(n),
                     steps=np.zeros(n, dtype=np.int64), rejected=np.zeros(n, dtype=np.int64),
                     attempts=np.zeros(n, dtype=np.int64))
    if n == 0:
        return res
    tau_start = generated.function(f"ctrl_{ctrl.name}").map(n)
    tau0 = np.array(tau_start(x0.T, np.tile(q_d[:, None], (1, n)), model.T,
                              np.tile(gains[:, None], (1, n)))).ravel()
    res.peak_torque[:] = np.abs(tau0)
    err0 = np.abs(x0[:, :2] - q_d)
    res.settle_time[:] = np.where(np.max(err0, axis=1) > tol, 0.0, -1.0)  # -1: inside so far
    res.sq_error[:] = err0**2
    last_tau = tau0.copy()

    idx = np.full(lanes, -1)  # run index per lane (-1 = idle)
    s = np.zeros((lanes, 6))  # [t, h, x] per lane
    queue = list(range(n))[::-1]
    fixed = [np.full((1, batch), t_final), np.tile([[rtol], [atol]], (1, batch)),
             np.tile(q_d[:, None], (1, batch)), None, np.tile(gains[:, None], (1, batch)), None]
    grid = output_grid(t_final, dt_out)  # the same samples as simulate()
    emitted = np.ones(n, dtype=np.int64)  # grid samples done per run (t = 0 included)
    calls = 0
    start = time.perf_counter()

    def fill() -> None:
        for lane in np.flatnonzero(idx < 0):
            if not queue:
                break
            i = queue.pop()
            idx[lane] = i
            s[lane] = np.r_[0.0, 1e-4, x0[i]]

    fill()
    while np.any(idx >= 0):
        active = np.flatnonzero(idx >= 0)
        finished: list[int] = []
        for b0 in range(0, len(active), batch):
            sel = active[b0:b0 + batch]
            pad = np.concatenate([sel, np.repeat(sel[:1], batch - len(sel))])
            fixed[3], fixed[5] = params[idx[pad]].T, model[idx[pad]].T
            S, R = fn(s[pad].T, *fixed)
            calls += 1
            S = np.asarray(S).reshape(6, batch, attempts)
            R = np.asarray(R).reshape(-1, batch, attempts)
            samples = []  # (lane slot j, times, states) of every lane that reached grid times
            for j, lane in enumerate(sel):
                i = idx[lane]
                rec = R[:, j, :].T
                moved = int(np.count_nonzero(rec[:, 0] > 0.5))
                res.steps[i] += moved
                res.rejected[i] += int(np.count_nonzero(rec[:, 2] > 0)) - moved
                t_new = S[0, j, -1]
                pending = grid[emitted[i]:]
                times = pending[pending <= t_new * (1 + 1e-12)]
                if len(times):
                    x_before = np.vstack([s[lane, 2:], S[2:, j, :-1].T])
                    X = dense_output(x_before, rec, times)
                    if times[-1] >= t_final * (1 - 1e-12):
                        X[-1] = S[2:, j, -1]  # the last step ends exactly at t_final
                    first = first_diverged(X)
                    if first is not None:  # keep the samples before it, as simulate() does
                        times, X = times[:first], X[:first]
                        res.status[i] = 2
                    if len(times):
                        samples.append((j, times, X))
                res.attempts[i] += attempts
                s[lane] = S[:, j, -1]
            taus = _torques(ctrl, samples, q_d, model[idx[sel]], gains)
            for (j, times, X), tj in zip(samples, taus, strict=True):
                i = idx[sel[j]]
                e = np.abs(X[:, :2] - q_d)
                outside = np.max(e, axis=1) > tol
                if outside.any():
                    res.settle_time[i] = times[np.flatnonzero(outside)[-1]]
                res.sq_error[i] += np.sum(e**2, axis=0)
                res.samples[i] += len(times)
                dts = np.diff(np.r_[res.t_end[i], times])
                prev_tau = np.r_[last_tau[i], tj[:-1]]
                res.torque_integral[i] += np.sum(dts * 0.5 * (prev_tau + tj))
                res.peak_torque[i] = max(res.peak_torque[i], np.max(np.abs(tj)))
                last_tau[i] = tj[-1]
                res.t_end[i], res.x_final[i] = times[-1], X[-1]
                emitted[i] += len(times)
            for lane in sel:
                i = idx[lane]
                if res.status[i] == 0:
                    if emitted[i] >= len(grid):
                        res.status[i] = 1
                    elif not s[lane, 1] > 1e-14 * max(1.0, s[lane, 0]) or res.attempts[i] > MAX_ATTEMPTS:
                        res.status[i] = 3  # step size underflow, or no end in sight
                if res.status[i] != 0:
                    finished.append(lane)
        if finished:
            done = idx[finished].copy()
            idx[finished] = -1
            fill()
            if on_done:
                r = res.take(done)
                r.settle_time = np.maximum(r.settle_time, 0.0)  # -1 meant "inside all along"
                on_done(done, r)
    res.settle_time[res.settle_time < 0] = 0.0
    res.stats = {"calls": calls, "lanes": lanes, "wall_time_s": time.perf_counter() - start,
                 "rtol": rtol, "atol": atol, "dt_out": dt_out, "attempts_per_call": attempts,
                 "batch": batch}
    return res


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


# --- incremental NPZ results ----------------------------------------------------------------


def _save(path: Path, meta: dict, arrays: dict[str, np.ndarray]) -> None:
    """Write atomically: a reader (or a resume after Ctrl-C) never sees half a file."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".partial.npz")
    np.savez(tmp, meta=np.array(json.dumps(meta, sort_keys=True)), **arrays)
    os.replace(tmp, path)


def load(path: str | Path) -> tuple[dict, dict[str, np.ndarray]]:
    """Read a sweep file written by :func:`basin` or :func:`robustness`: ``(meta, arrays)``."""
    with np.load(path, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files if k != "meta"}
        meta = json.loads(str(z["meta"]))
    return meta, arrays


def _resume(path: Path | None, resume: bool, meta: dict, arrays: dict[str, np.ndarray]) -> None:
    """Fill ``arrays`` in place from a previous file with the same ``meta``."""
    if not (resume and path is not None and Path(path).is_file()):
        return
    old_meta, old = load(path)
    if old_meta != meta:
        diff = sorted(k for k in set(meta) | set(old_meta) if meta.get(k) != old_meta.get(k))
        raise ParameterError(f"cannot resume {path}: it was written with different settings "
                             f"({', '.join(diff)})")
    for k, v in arrays.items():
        v[...] = old[k]


class _Checkpoint:
    """Save at most every ``every_s`` seconds, and always at the end."""

    def __init__(self, path: Path | None, meta: dict, arrays: dict[str, np.ndarray], every_s: float = 2.0):
        self.path, self.meta, self.arrays, self.every_s = path, meta, arrays, every_s
        self.last = time.perf_counter()

    def __call__(self, force: bool = False) -> None:
        if self.path is None:
            return
        if force or time.perf_counter() - self.last >= self.every_s:
            _save(self.path, self.meta, self.arrays)
            self.last = time.perf_counter()


# --- basins of attraction ---------------------------------------------------------------------


@dataclass
class BasinResult:
    """Per start configuration (arrays of shape ``grid``): did the loop reach ``q_d``?"""

    th0: np.ndarray  # (N0,) start theta0 values
    th1: np.ndarray  # (N1,) start theta1 values
    reached: np.ndarray  # bool: |q - q_d|_inf <= tol at t_final
    time_to_reach: np.ndarray  # settling time: last time |q - q_d|_inf > tol (nan if not reached)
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


def basin(ctrl: Controller, params: PhysicalParams, grid: tuple[int, int] = (100, 100),
          th0_range: tuple[float, float] = (-2 * math.pi, 2 * math.pi),
          th1_range: tuple[float, float] = (-6 * math.pi, 6 * math.pi),
          q_d: Sequence[float] = (0.0, 0.0), t_final: float = 10.0, tol: float = 0.5,
          out: str | Path | None = None, resume: bool = False, progress: Progress | None = None,
          rtol: float = 1e-6, atol: float = 1e-6, dt_out: float = 0.01,
          dask: str | None = None) -> BasinResult:
    """Basin of attraction of ``q_d`` on a ``grid`` of start configurations at rest.

    Each start ``(theta0, theta1, 0, 0)`` runs the closed loop (eq. (1) with the controller's
    law, eq. (21) for IDA-PBC) to ``t_final``; it *reached* ``q_d`` when
    ``|q(t_final) - q_d|_inf <= tol``, and its time to reach is when it last left that ball.
    The default ``tol`` is loose because the slowest closed-loop mode of Table I's gains is
    about 0.12 1/s (eq. (23)): in 10 s an error decays only by ``e^-1.2``.
    With ``out``, results are saved as they finish (``resume=True`` continues that file);
    with ``dask`` (a scheduler address) the runs go to that cluster in chunks (:func:`run_pool`).
    """
    n0, n1 = (int(v) for v in grid)
    if n0 < 1 or n1 < 1:
        raise ParameterError(f"grid must be two positive integers, got {grid}")
    for name, v in (("t_final", t_final), ("tol", tol)):
        if not (math.isfinite(v) and v > 0):
            raise ParameterError(f"{name} must be a positive number, got {v}")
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
    _resume(path, resume, meta, arrays)
    todo = np.flatnonzero(arrays["status"] == 0)
    x0 = np.column_stack([Q0.ravel()[todo], Q1.ravel()[todo], np.zeros((len(todo), 2))])
    checkpoint = _Checkpoint(path, meta, arrays)
    total, done0 = n, n - len(todo)
    count = [done0]
    if progress:
        progress(done0, total)

    def on_done(local: np.ndarray, r: PoolResult) -> None:
        g = todo[local]
        err = np.max(np.abs(r.x_final[:, :2] - np.asarray(q_d)), axis=1)
        ok = r.status == 1
        reached = ok & (err <= tol)
        arrays["final_error"][g] = err
        arrays["reached"][g] = reached
        arrays["time_to_reach"][g] = np.where(reached, r.settle_time, np.nan)
        arrays["peak_torque"][g] = r.peak_torque
        arrays["status"][g] = r.status
        count[0] += len(local)
        checkpoint()
        if progress:
            progress(count[0], total)

    try:
        if len(todo):
            run_pool(ctrl, x0, q_d, params.vector(), on_done, dask=dask, t_final=t_final, tol=tol,
                     rtol=rtol, atol=atol, dt_out=dt_out)
    finally:
        checkpoint(force=True)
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
    success: np.ndarray  # |q(t_final) - q_d|_inf <= tol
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
               q_d: Sequence[float] = (0.0, 0.0), t_final: float = 10.0, dt_out: float = 0.01,
               tol: float = 0.5, rtol: float = 1e-6, atol: float = 1e-6,
               out: str | Path | None = None, resume: bool = False,
               progress: Progress | None = None, dask: str | None = None) -> RobustnessResult:
    """Monte-Carlo robustness: the controller keeps ``nominal``, the plant is perturbed.

    ``n`` plants from :func:`perturbed_plants`; each starts at ``(q0, 0)`` (default: the
    left equilibrium ``q_sv`` of the nominal plant, as in Table I / Fig. 5) and runs to ``t_final`` through
    :func:`rollout_pool` with the plant's parameters in eq. (1) and ``nominal`` in the control
    law (the generated drivers take the two apart). Success means
    ``|q(t_final) - q_d|_inf <= tol``; RMSE and cost as in Sec. IV-C, on the output grid.
    """
    if n < 1:
        raise ParameterError(f"n must be >= 1, got {n}")
    if q0 is None:
        q0 = side_equilibrium(nominal)
    plants = perturbed_plants(nominal, spread, n, seed)
    meta = {"sweep": "robustness", "controller": ctrl.name, "gains": list(ctrl.gains.values),
            "nominal": nominal.to_dict(), "spread": spread, "perturbed": list(PERTURBED), "n": n,
            "seed": seed, "q0": [float(v) for v in q0], "q_d": [float(v) for v in q_d],
            "t_final": t_final, "dt_out": dt_out, "tol": tol, "rtol": rtol, "atol": atol}
    arrays = {"plants": plants, "success": np.zeros(n, dtype=bool), "rmse": np.full((n, 2), np.nan),
              "cost": np.full(n, np.nan), "final_error": np.full(n, np.nan),
              "status": np.zeros(n, dtype=np.int8)}
    path = Path(out) if out is not None else None
    _resume(path, resume, meta, arrays)
    checkpoint = _Checkpoint(path, meta, arrays)
    todo = np.flatnonzero(arrays["status"] == 0)
    x0 = np.tile([*q0, 0.0, 0.0], (len(todo), 1))
    count = [n - len(todo)]
    if progress:
        progress(count[0], n)

    def on_done(local: np.ndarray, r: PoolResult) -> None:
        g = todo[local]
        err = np.max(np.abs(r.x_final[:, :2] - np.asarray(q_d)), axis=1)
        arrays["final_error"][g] = err
        arrays["success"][g] = (r.status == 1) & (err <= tol)
        arrays["rmse"][g] = r.rmse()
        arrays["cost"][g] = r.control_cost()
        arrays["status"][g] = r.status
        count[0] += len(local)
        checkpoint()
        if progress:
            progress(count[0], n)

    try:
        if len(todo):
            run_pool(ctrl, x0, q_d, plants[todo], on_done, model=nominal.vector(), dask=dask,
                     t_final=t_final, tol=tol, rtol=rtol, atol=atol, dt_out=dt_out)
    finally:
        checkpoint(force=True)
    return RobustnessResult(meta=meta, **arrays)
