"""Studies of a discrete controller behind a real sensor (issue 19): the delay margin of each
controller, and its success over seeded noise draws.

Every run is :func:`sipctl.simulation.runner.simulate` with ``control_rate`` (the law evaluated
``rate`` times a second, its torque held) and a :class:`~sipctl.simulation.sensors.Sensor`
(noise, quantisation, delay, estimated rates); it *settles* when it settled within ``tol`` of
``q_d`` by ``t_final`` (:mod:`sipctl.metrics`). The sampled path runs one control period per
call of the generated integrator, so these studies can run their jobs (a bisection, a noisy
run) in ``workers`` processes (default 1, this process; the CLI uses every core), or on a Dask
cluster (a law of one's own from its file or module: each Dask worker loads it; locally,
a study with one runs in this process). The processes are started by ``spawn`` (no fork of a
process that holds CasADi's threads), so a script that asks for ``workers > 1`` runs its study under
``if __name__ == "__main__":``, as every use of :mod:`multiprocessing` does.

*Delay margin* (:func:`delay_margin`): per controller and start, the largest delay ``D`` of
the sensor at which the run still settles, found by bisection on ``[0, d_max]`` to
``resolution``: the margin is the largest delay tried that settled, and the smallest tried
above it did not (so the boundary lies between them, within ``resolution``). Bisection
assumes one boundary: settling is not proved monotone in ``D``, so every delay tried and its
outcome are kept (``tried``, ``settled``).
"""

from __future__ import annotations

import concurrent.futures as cf
import math
import multiprocessing
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from sipctl import checks
from sipctl.angles import parse_integer
from sipctl.errors import ParameterError
from sipctl.metrics import SETTLE_TOL
from sipctl.model.catalogue import Controller
from sipctl.params import PhysicalParams
from sipctl.simulation.runner import simulate
from sipctl.simulation.sensors import Sensor
from sipctl.sweeps import STUDY_CONTROLLERS, store
from sipctl.sweeps.common import (
    SWEEP_T_FINAL,
    Progress,
    check_configuration,
    check_run_settings,
    study_controllers,
)

DEFAULT_RATE = 200.0  # Hz: the "realistic" controller of the assessment
DEFAULT_D_MAX = 0.2  # s
DEFAULT_RESOLUTION = 1e-3  # s


def _run(ctrl: Controller, params: PhysicalParams, q0, sensor: Sensor, options: dict):
    """One sampled run; its trajectory."""
    return simulate(ctrl, params, q0, q_d=options["q_d"], t_final=options["t_final"],
                    dt_out=options["dt_out"], rtol=options["rtol"], atol=options["atol"],
                    settle_tol=options["tol"], control_rate=options["rate"], sensor=sensor)


def _summary(traj) -> dict:
    return {"settled": bool(traj.reached), "time_to_reach": np.nan if traj.settle_time is None else
            float(traj.settle_time), "final_error": traj.final_error,
            "rmse": np.asarray(traj.rmse, dtype=float), "peak_torque": float(traj.peak_torque),
            "status": {"ok": 1, "diverged": 2}.get(traj.status, 3)}


def bisect_delay(ctrl: Controller, params: PhysicalParams, q0, sensor: Sensor, d_max: float,
                 resolution: float, options: dict) -> dict:
    """The delay margin of one controller from one start (module docstring): ``margin`` (NaN:
    it does not settle even without delay), ``failing`` (inf: it settles at ``d_max``), the
    delays ``tried`` in order, whether each ``settled``, and the ``final_error`` of the run at
    the margin (at zero delay if there is none)."""
    tried, settled, errors = [], [], {}

    def settles(d: float) -> bool:
        s = _summary(_run(ctrl, params, q0, replace(sensor, delay=d), options))
        tried.append(d)
        settled.append(s["settled"])
        errors[d] = s["final_error"]
        return s["settled"]

    if not settles(0.0):
        return {"margin": math.nan, "failing": 0.0, "tried": tried, "settled": settled,
                "final_error": errors[0.0]}
    if settles(d_max):
        return {"margin": d_max, "failing": math.inf, "tried": tried, "settled": settled,
                "final_error": errors[d_max]}
    lo, hi = 0.0, d_max
    for _ in range(max_tries(d_max, resolution) - 2):  # halvings until the bracket is <= resolution
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if settles(mid) else (lo, mid)
    return {"margin": lo, "failing": hi, "tried": tried, "settled": settled, "final_error": errors[lo]}


def noisy_run(ctrl: Controller, params: PhysicalParams, q0, sensor: Sensor, options: dict) -> dict:
    """One run with a noise draw (the sensor's ``seed``): :func:`_summary` of it."""
    return _summary(_run(ctrl, params, q0, sensor, options))


def default_workers() -> int:
    """Processes for the sampled studies: the cores this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


def execute(jobs: list[tuple[Callable, tuple]], on_result: Callable[[int, dict], None],
            workers: int = 1, dask: str | None = None, stop: Callable[[], bool] | None = None,
            laws: Sequence = ()) -> None:
    """Run ``jobs`` (``(function, args)``, picklable) and hand each result to ``on_result(index,
    result)`` as it arrives: in this process (``workers=1``), in ``workers`` processes (started
    afresh: the generated code is loaded in each), or on the Dask cluster at ``dask``
    (:func:`sipctl.sweeps.cluster.run_tasks`: lost workers' jobs run again, ``stop`` is a Ctrl-C,
    the ``laws`` of one's own the jobs run are loaded on each worker)."""
    if dask is not None:
        from sipctl.sweeps.cluster import run_tasks

        run_tasks(dask, jobs, on_result, stop, laws=laws)
        return
    if workers <= 1 or len(jobs) <= 1:
        for i, (fn, args) in enumerate(jobs):
            on_result(i, fn(*args))
        return
    context = multiprocessing.get_context("spawn")  # no fork of a process with CasADi's threads
    with cf.ProcessPoolExecutor(max_workers=min(workers, len(jobs)), mp_context=context) as pool:
        futures = {pool.submit(fn, *args): i for i, (fn, args) in enumerate(jobs)}
        try:
            for fut in cf.as_completed(futures):
                on_result(futures[fut], fut.result())
        except BaseException:
            pool.shutdown(wait=False, cancel_futures=True)
            raise


def _local_only(ctrls: list[tuple[str, Controller]], workers: int, dask: str | None) -> int:
    """Laws of one's own are compiled in this process: without Dask (whose workers load them
    from their file or module), a study with one runs here, in one process (an NMPC is built
    from its settings in each process: it runs anywhere)."""
    if not dask and any(getattr(c, "info", None) is not None and not c.info.builtin for _, c in ctrls):
        return 1
    return workers


def _shipments(ctrls: list[tuple[str, Controller]]) -> tuple:
    """What the Dask workers need to load the study's laws of one's own (:func:`sipctl.laws.shipments`)."""
    from sipctl.laws import shipments

    return shipments(c for _, c in ctrls)


def _run_study(out: str | Path | None, resume: bool, force: bool, meta: dict, arrays: dict[str, np.ndarray],
               inputs: tuple[str, ...], record: Callable[[int, dict], None], progress: Progress | None,
               workers: int, dask: str | None, job: Callable[[int], tuple[Callable, tuple]],
               laws: Sequence = ()) -> None:
    """A study's jobs into its file: resume what ``out`` holds, run the job of every pending row
    (``job(row)``), ``record(row, result)`` each as it arrives, checkpoint and report progress;
    whatever ends the study, the finished rows are saved (:mod:`sipctl.sweeps.store`)."""
    total = len(arrays["status"])
    path = Path(out) if out is not None else None
    with store.holding(path):
        store.resume_into(path, resume, meta, arrays, inputs=inputs, force=force)
        todo = np.flatnonzero(arrays["status"] == 0)
        checkpoint = store.Checkpoint(path, meta, arrays)
        done = [total - len(todo)]
        if progress:
            progress(done[0], total)

        def on_result(local: int, r: dict) -> None:
            record(todo[local], r)
            done[0] += 1
            checkpoint()
            if progress:
                progress(done[0], total)

        with store.saving(checkpoint):
            execute([job(g) for g in todo], on_result, workers, dask, stop=checkpoint.stop, laws=laws)


def _options(q_d, t_final, tol, rtol, atol, dt_out, rate) -> dict:
    check_run_settings(t_final, tol, dt_out)
    for name, v in (("rtol", rtol), ("atol", atol)):
        checks.positive(name, v)
    rate = checks.positive("control_rate", rate, "Hz")
    return {"q_d": tuple(float(v) for v in check_configuration("q_d", q_d)), "t_final": float(t_final),
            "tol": float(tol), "rtol": float(rtol), "atol": float(atol), "dt_out": float(dt_out),
            "rate": float(rate)}


def _sensor_meta(sensor: Sensor, varied: str) -> dict:
    """The sensor's settings in a study's ``meta``, but the one the study varies."""
    return {k: v for k, v in sensor.to_dict().items() if k != varied}


@dataclass
class DelayMarginResult:
    """Per controller and start (arrays of shape ``(controllers, starts)``)."""

    controllers: np.ndarray  # (C,) names
    starts: np.ndarray  # (S, n_q) start configurations, at rest
    margin: np.ndarray  # largest delay tried that settled [s] (NaN: not even at 0; d_max: at all)
    failing: np.ndarray  # smallest delay tried above it that did not [s] (inf: none up to d_max)
    tried: np.ndarray  # (C, S, M) the delays tried, in order (NaN: unused)
    settled: np.ndarray  # (C, S, M) whether the run at each settled
    final_error: np.ndarray  # the run at the margin (at 0 if none): max |q(T) - q_d|
    status: np.ndarray  # 0 pending, 1 done
    meta: dict

    def plot(self):
        """The figure of ``sipctl sweep delay --plot`` (:func:`sipctl.plots.delay_figure`)."""
        from sipctl import plots

        return plots.delay_figure(self)

    def to_dict(self) -> dict:
        """A JSON-ready summary: per controller and start, the margin (ms) and the bracket."""
        def ms(v: float) -> float | None:
            return None if not np.isfinite(v) else round(1e3 * float(v), 6)

        per = {str(c): {label: {"margin_ms": ms(self.margin[i, j]), "failing_ms": ms(self.failing[i, j])}
                        for j, label in enumerate(self.meta["start_labels"])}
               for i, c in enumerate(self.controllers)}
        return {**self.meta, "pairs": int((self.status > 0).sum()),
                "runs": int(np.isfinite(self.tried).sum()), "by_controller": per}


def max_tries(d_max: float, resolution: float) -> int:
    """Runs of one bisection at most: zero delay, ``d_max``, then halvings to ``resolution``."""
    return 2 + max(0, math.ceil(math.log2(d_max / resolution)))


def delay_margin(controllers: Sequence = STUDY_CONTROLLERS,
                 params: PhysicalParams | None = None,
                 starts: Sequence[tuple[Sequence[float], str]] | None = None,
                 control_rate: float = DEFAULT_RATE, sensor: Sensor | None = None,
                 d_max: float = DEFAULT_D_MAX, resolution: float = DEFAULT_RESOLUTION,
                 q_d: Sequence[float] = (0.0, 0.0), t_final: float = SWEEP_T_FINAL, tol: float = SETTLE_TOL,
                 rtol: float = 1e-6, atol: float = 1e-6, dt_out: float = 0.01,
                 out: str | Path | None = None, resume: bool = False, force: bool = False,
                 progress: Progress | None = None, workers: int = 1,
                 dask: str | None = None) -> DelayMarginResult:
    """The delay margin of each controller from each start (module docstring).

    ``starts``: ``(q0, label)`` pairs at rest (default: Table I's three starts for ``params.k``,
    :func:`sipctl.presets.table1_starts`). The law runs at ``control_rate`` Hz behind ``sensor``
    (default: an ideal one; its own delay is replaced by each delay tried), on the plant
    ``params`` (its actuator limit applies). Delays need not be whole periods: the sensor
    reads the state ``D`` before each control instant off the integrator's dense output.
    """
    from sipctl.presets import table1_starts

    params = PhysicalParams() if params is None else params
    options = _options(q_d, t_final, tol, rtol, atol, dt_out, control_rate)
    d_max = checks.positive("d_max", d_max, "s")
    resolution = checks.positive("resolution", resolution, "s")
    if not resolution < d_max:
        raise ParameterError(f"resolution ({resolution:g} s) must be below d_max ({d_max:g} s)",
                             "resolution", "d_max")
    sensor = Sensor() if sensor is None else sensor
    starts = table1_starts(params) if starts is None else list(starts)
    if not starts:
        raise ParameterError("give at least one start", "starts")
    q0s = np.array([check_configuration("q0", q) for q, _ in starts])
    labels = [str(text) for _, text in starts]
    if len({tuple(q) for q in q0s.tolist()}) < len(q0s) or len(set(labels)) < len(labels):
        raise ParameterError(f"starts repeat: {labels}", "starts", "q0")
    ctrls = study_controllers(controllers, params, dask, sampled=True)
    workers = _local_only(ctrls, parse_integer(workers, "workers", minimum=1), dask)
    n_c, n_s, m = len(ctrls), len(q0s), max_tries(d_max, resolution)
    meta = {"sweep": "delay", "controllers": [c for c, _ in ctrls],
            "gains": {c: list(ctrl.gains.values) for c, ctrl in ctrls}, "params": params.to_dict(),
            "starts": q0s.tolist(), "start_labels": labels, "control_rate": options["rate"],
            "sensor": _sensor_meta(sensor, "delay"), "d_max": d_max, "resolution": resolution, **{
                k: options[k] for k in ("q_d", "t_final", "tol", "rtol", "atol", "dt_out")}}
    meta["q_d"] = list(meta["q_d"])
    arrays = {"controllers": np.array(meta["controllers"]), "starts": q0s,
              "margin": np.full(n_c * n_s, np.nan), "failing": np.full(n_c * n_s, np.nan),
              "tried": np.full((n_c * n_s, m), np.nan), "settled": np.zeros((n_c * n_s, m), dtype=bool),
              "final_error": np.full(n_c * n_s, np.nan), "status": np.zeros(n_c * n_s, dtype=np.int8)}

    def record(g: int, r: dict) -> None:
        arrays["margin"][g], arrays["failing"][g] = r["margin"], r["failing"]
        arrays["tried"][g, :len(r["tried"])] = r["tried"]
        arrays["settled"][g, :len(r["settled"])] = r["settled"]
        arrays["final_error"][g], arrays["status"][g] = r["final_error"], 1

    _run_study(out, resume, force, meta, arrays, ("controllers", "starts"), record, progress, workers, dask,
               lambda g: (bisect_delay, (ctrls[g // n_s][1], params, q0s[g % n_s], sensor, d_max, resolution,
                                         options)), laws=_shipments(ctrls))
    shape = (n_c, n_s)
    return DelayMarginResult(controllers=arrays["controllers"], starts=q0s, meta=meta,
                             tried=arrays["tried"].reshape(n_c, n_s, m),
                             settled=arrays["settled"].reshape(n_c, n_s, m),
                             **{k: arrays[k].reshape(shape)
                                for k in ("margin", "failing", "final_error", "status")})


@dataclass
class NoiseResult:
    """Per controller and noise draw (arrays of shape ``(controllers, draws)``)."""

    controllers: np.ndarray  # (C,) names
    seeds: np.ndarray  # (N,) the sensor's seed of each draw
    reached: np.ndarray  # settled within tol by t_final
    time_to_reach: np.ndarray  # its settling time [s] (NaN if not)
    final_error: np.ndarray  # max |q(T) - q_d|
    rmse: np.ndarray  # (C, N, n_q) RMSE of theta0, theta1 on the output grid (Sec. IV-C)
    peak_torque: np.ndarray  # max |tau| applied
    status: np.ndarray  # codes of sipctl.simulation.pool.STATUS: 0 pending, 1 ok, 2 diverged, 3 failed
    meta: dict

    def plot(self):
        """The figure of ``sipctl sweep noise --plot`` (:func:`sipctl.plots.noise_figure`)."""
        from sipctl import plots

        return plots.noise_figure(self)

    def to_dict(self) -> dict:
        """A JSON-ready summary per controller: success rate, final error (median, 95th
        percentile), median settling time of the draws that settled."""
        def q(a: np.ndarray, p: float) -> float | None:
            a = a[np.isfinite(a)]
            return round(float(np.quantile(a, p)), 9) if a.size else None

        per = {}
        for i, c in enumerate(self.controllers):
            d = self.status[i] > 0
            per[str(c)] = {"runs": int(d.sum()), "diverged": int((self.status[i] == 2).sum()),
                           "success_rate": float(self.reached[i, d].mean()) if d.any() else None,
                           "final_error_median": q(self.final_error[i, d], 0.5),
                           "final_error_p95": q(self.final_error[i, d], 0.95),
                           "median_time_to_reach_s": q(self.time_to_reach[i, d & self.reached[i]], 0.5)}
        return {**self.meta, "runs": int((self.status > 0).sum()), "by_controller": per}


def noise(controllers: Sequence = STUDY_CONTROLLERS, params: PhysicalParams | None = None,
          q0: Sequence[float] | None = None, sensor: Sensor | None = None, n: int = 20, seed: int = 0,
          control_rate: float = DEFAULT_RATE, q_d: Sequence[float] = (0.0, 0.0),
          t_final: float = SWEEP_T_FINAL, tol: float = SETTLE_TOL, rtol: float = 1e-6, atol: float = 1e-6,
          dt_out: float = 0.01, out: str | Path | None = None, resume: bool = False, force: bool = False,
          progress: Progress | None = None, workers: int = 1,
          dask: str | None = None) -> NoiseResult:
    """Success rate and final error over ``n`` noise draws, per controller.

    Draw ``i`` is the run from ``(q0, 0)`` (default: the left equilibrium ``q_sv`` of ``params``,
    as in Fig. 5) with the law at ``control_rate`` Hz behind ``sensor`` (default: noise of
    0.01 rad on the angles, :class:`~sipctl.simulation.sensors.Sensor`) seeded ``seed + i``: the
    same seeds for every controller, and a seed gives the same run bit for bit.
    """
    from sipctl.model.equilibrium import side_equilibrium

    params = PhysicalParams() if params is None else params
    options = _options(q_d, t_final, tol, rtol, atol, dt_out, control_rate)
    n = parse_integer(n, "n", minimum=1)
    seed = parse_integer(seed, "seed", minimum=0, maximum=2**64 - 1 - n)
    sensor = Sensor(noise_std=(0.01, 0.01)) if sensor is None else sensor
    q0 = check_configuration("q0", side_equilibrium(params) if q0 is None else q0)
    ctrls = study_controllers(controllers, params, dask, sampled=True)
    workers = _local_only(ctrls, parse_integer(workers, "workers", minimum=1), dask)
    n_c = len(ctrls)
    seeds = np.arange(seed, seed + n, dtype=np.uint64)
    meta = {"sweep": "noise", "controllers": [c for c, _ in ctrls],
            "gains": {c: list(ctrl.gains.values) for c, ctrl in ctrls}, "params": params.to_dict(),
            "q0": [float(v) for v in q0], "control_rate": options["rate"],
            "sensor": _sensor_meta(sensor, "seed"),
            "delay": sensor.delay, "n": n, "seed": seed,
            **{k: options[k] for k in ("q_d", "t_final", "tol", "rtol", "atol", "dt_out")}}
    meta["q_d"] = list(meta["q_d"])
    nq = len(q0)
    arrays = {"controllers": np.array(meta["controllers"]), "seeds": seeds,
              "reached": np.zeros(n_c * n, dtype=bool), "time_to_reach": np.full(n_c * n, np.nan),
              "final_error": np.full(n_c * n, np.nan), "rmse": np.full((n_c * n, nq), np.nan),
              "peak_torque": np.full(n_c * n, np.nan), "status": np.zeros(n_c * n, dtype=np.int8)}
    def record(g: int, r: dict) -> None:
        arrays["reached"][g] = r["settled"]
        for k in ("time_to_reach", "final_error", "rmse", "peak_torque"):
            arrays[k][g] = r[k]
        arrays["status"][g] = r["status"]  # codes of sipctl.simulation.pool.STATUS

    _run_study(out, resume, force, meta, arrays, ("controllers", "seeds"), record, progress, workers, dask,
               lambda g: (noisy_run, (ctrls[g // n][1], params, q0, replace(sensor, seed=int(seeds[g % n])),
                                      options)), laws=_shipments(ctrls))
    shape = (n_c, n)
    return NoiseResult(controllers=arrays["controllers"], seeds=seeds, meta=meta,
                       rmse=arrays["rmse"].reshape(n_c, n, nq),
                       **{k: arrays[k].reshape(shape) for k in
                          ("reached", "time_to_reach", "final_error", "peak_torque", "status")})
