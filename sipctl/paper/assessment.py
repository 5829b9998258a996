"""``sipctl assess``: the paper's three controllers and an LQR design side by side, on the
paper's starts, under the paper's ideal conditions and under a stated realistic set (issue 19).

*Ideal* is the paper's setting: continuous control, an unlimited actuator, the true state.
*Realistic* (:data:`REALISTIC`, every part of it settable) is a 20 N m actuator, the law at
200 Hz with its torque held, and a sensor 5 ms late with 0.01 rad of noise on the angles
(:class:`sipctl.simulation.sensors.Sensor`, seed 0). Each run goes to
:data:`~sipctl.metrics.PAPER_HORIZON_S` from Table I's three starts for ``k`` (``[pi/4,
-pi/4]``, ``q_sv``, ``[2 pi, -6 pi]``), with the paper's gains for ``k`` (Table I; Fig. 5's PD
and FL) and ``lqr`` (:func:`sipctl.model.linear.lqr`, ``Q = diag(1, 1, 0.1, 0.1)``, ``R = 1``).
Per run: settles or not, settling time, RMSE, ``|int tau dt|`` (Sec. IV-C), ``int tau^2 dt``,
peak torque, time saturated, and the ``sipctl simulate`` command that gives that run. With
``studies``, the torque budget (:mod:`sipctl.sweeps.torque_budget`) and the delay margin
(:mod:`sipctl.sweeps.sampled`) at the realistic rate and actuator, without noise, are drawn as
figures.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from sipctl import io
from sipctl.errors import ParameterError
from sipctl.log import logger
from sipctl.metrics import PAPER_HORIZON_S, SETTLE_TOL
from sipctl.model import linear
from sipctl.params import PhysicalParams
from sipctl.presets import table1_starts
from sipctl.sweeps import STUDY_CONTROLLERS

DELAY_MAX, DELAY_RESOLUTION = 0.2, 1e-3  # s: the delay margin's bracket and bisection tolerance


@dataclass(frozen=True)
class Conditions:
    """What the controller runs under: an actuator limit [N m], a control rate [Hz] and a
    sensor (noise on the angles [rad], its seed, quantisation [rad], delay [s])."""

    name: str
    tau_max: float | None = None
    control_rate: float | None = None
    noise_std: tuple[float, ...] = ()
    seed: int = 0
    quantize: float | None = None
    delay: float = 0.0

    def settings(self) -> dict:
        """The keywords of :func:`sipctl.simulate` for these conditions."""
        out: dict = {}
        if self.tau_max is not None:
            out["tau_max"] = self.tau_max
        if self.control_rate is not None:
            out["control_rate"] = self.control_rate
            if any(self.noise_std):
                out |= {"noise_std": self.noise_std, "seed": self.seed}
            if self.quantize is not None:
                out["quantize"] = self.quantize
            if self.delay:
                out["delay"] = self.delay
        return out

    def flags(self) -> list[str]:
        """The same as ``sipctl simulate`` flags."""
        out = []
        for key, value in self.settings().items():
            text = " ".join(_exact(v) for v in value) if isinstance(value, tuple) else _exact(value)
            out += [f"--{key.replace('_', '-')}", text]
        return out

    def text(self) -> str:
        """One line: what the conditions are."""
        if not self.settings():
            return "continuous control, no actuator limit, the true state (the paper's)"
        parts = [f"tau_max = {self.tau_max:g} N m" if self.tau_max is not None else "no actuator limit",
                 f"{self.control_rate:g} Hz, torque held" if self.control_rate else "continuous control"]
        if self.control_rate:
            if any(self.noise_std):
                parts.append(f"noise {' '.join(f'{v:g}' for v in self.noise_std)} rad (seed {self.seed})")
            if self.quantize is not None:
                parts.append(f"angles quantised to {self.quantize:g} rad")
            parts.append(f"delay {1e3 * self.delay:g} ms")
        return ", ".join(parts)


IDEAL = Conditions("ideal")
REALISTIC = Conditions("realistic", tau_max=20.0, control_rate=200.0, noise_std=(0.01, 0.01), seed=0,
                       delay=0.005)


def _exact(v: float | int) -> str:
    """A number as a command line gives it back exactly: integers as integers, others by repr."""
    return str(int(v)) if isinstance(v, (int, np.integer)) or float(v).is_integer() else repr(float(v))


def _settings(controller: str, k: float) -> tuple[dict, list[str]]:
    """``simulate`` keywords and CLI flags of a controller with its gains for stiffness ``k``."""
    if controller == linear.LQR:
        gains = linear.lqr(PhysicalParams(k=k))
        (group, values), = ((g, v) for g, v in gains.items() if isinstance(v, list))
        return ({"controller": "state-feedback", "gains": gains},
                ["--controller", "state-feedback", f"--{group}", " ".join(repr(v) for v in values)])
    return {"controller": controller}, ["--controller", controller]


def run_one(settings: dict) -> dict:
    """One run of the assessment (a job for :func:`sipctl.sweeps.sampled.execute`): its figures."""
    from sipctl import settings as run

    tr = run.execute(run.resolve(settings))  # what sipctl.simulate does
    return {"status": tr.status, "settled": bool(tr.reached), "settle_time_s": tr.settle_time,
            "rmse": [float(v) for v in tr.rmse], "cost": tr.control_cost,
            "tau_squared": tr.effort,
            "peak_torque": tr.peak_torque, "peak_commanded_torque": float(np.max(np.abs(tr.commanded))),
            "time_saturated_s": tr.time_saturated, "final_error": tr.final_error, "t_end": tr.t_end}


@dataclass
class Assessment:
    """The runs of :func:`assess` (``rows``: one dict per condition, controller and start) and
    the files written."""

    k: float
    conditions: tuple[Conditions, ...]
    t_final: float
    rows: list[dict] = field(default_factory=list)
    figures: dict[str, Path] = field(default_factory=dict)
    studies: dict[str, dict] = field(default_factory=dict)
    wall_time_s: float = 0.0

    def to_dict(self) -> dict:
        return {"k": self.k, "t_final": self.t_final, "settle_tol": SETTLE_TOL,
                "conditions": {c.name: {**c.settings(), "text": c.text()} for c in self.conditions},
                "runs": self.rows, "studies": self.studies,
                "figures": {k: str(v) for k, v in self.figures.items()}, "wall_time_s": self.wall_time_s}

    def table(self, condition: str) -> list[list[str]]:
        """The rows of one condition as text cells (the report's table)."""
        def num(v, digits: int = 3) -> str:
            return "-" if v is None or (isinstance(v, float) and not math.isfinite(v)) else f"{v:.{digits}g}"

        out = []
        for r in self.rows:
            if r["condition"] != condition:
                continue
            settled = f"yes, {r['settle_time_s']:.2f} s" if r["settled"] else (
                "no" if r["status"] == "ok" else f"no ({r['status']} at {r['t_end']:.2f} s)")
            out.append([r["controller"], r["start"], settled, f"{num(r['rmse'][0])}, {num(r['rmse'][1])}",
                        num(r["cost"]), num(r["tau_squared"]), num(r["peak_torque"]),
                        num(r["time_saturated_s"])])
        return out


HEADER = ["controller", "start", "settles (0.05 rad)", "RMSE theta0, theta1 [rad]", "abs(int tau dt) [N m s]",
          "int tau^2 dt [N^2 m^2 s]", "peak tau [N m]", "saturated [s]"]


def assess(out_dir: str | Path | None = None, k: float = 1.0, realistic: Conditions = REALISTIC,
           controllers: Sequence[str] = STUDY_CONTROLLERS, t_final: float = PAPER_HORIZON_S,
           studies: bool = True,
           budget_grid: tuple[int, int] = (7, 7), delay_max: float = DELAY_MAX,
           delay_resolution: float = DELAY_RESOLUTION, workers: int = 1,
           progress: Callable[[str], None] | None = None) -> Assessment:
    """Run the assessment (module docstring); with ``out_dir``, write ``report.md``,
    ``assess.json`` and (``studies``) ``budget.png``, ``delay.png`` and their NPZ files there."""
    from sipctl.sweeps import sampled
    from sipctl.sweeps.common import study_controllers

    say = progress or (lambda text: logger.info("assess: %s", text))
    start = time.perf_counter()
    out = None if out_dir is None else Path(out_dir)
    if out is not None:
        io.make_folder(out)
        io.check_writable(out / "report.md")
    params = PhysicalParams(k=k)
    study_controllers(list(controllers), params)  # the names checked before anything runs
    starts = table1_starts(params)
    conditions = (IDEAL, replace(realistic, name="realistic"))
    res = Assessment(k=k, conditions=conditions, t_final=t_final)
    jobs, rows = [], []
    for cond in conditions:
        for c in controllers:
            base, flags = _settings(c, k)
            for q0, text in starts:
                q0_arg = text.strip("[]").replace(",", "")  # pi/4 -pi/4, q_sv: as Table I writes them
                settings = {**base, "k": k, "q0": "q_sv" if text == "q_sv" else q0, "t_final": t_final,
                            **cond.settings()}
                command = ["sipctl", "simulate", *flags, "--k", _exact(k), "--q0", q0_arg, "--t-final",
                           _exact(t_final), *cond.flags()]
                rows.append({"condition": cond.name, "controller": c, "start": text,
                             "command": " ".join(_quoted(a) for a in command)})
                jobs.append((run_one, (settings,)))
    done = [0]

    def on_result(i: int, r: dict) -> None:
        rows[i] |= r
        done[0] += 1
        row = rows[i]
        outcome = (f"settled at {r['settle_time_s']:.2f} s" if r["settled"]
                   else f"did not settle ({r['status']})")
        say(f"[{done[0]}/{len(jobs)}] {row['condition']}: {row['controller']} from {row['start']}: {outcome}")

    sampled.execute(jobs, on_result, workers)
    res.rows = rows
    if studies:
        _studies(res, out, params, realistic, list(controllers), budget_grid, (delay_max, delay_resolution),
                 t_final, workers, say)
    res.wall_time_s = time.perf_counter() - start
    if out is not None:
        io.write_text(out / "report.md", report(res))
        io.write_json(out / "assess.json", res.to_dict())
    return res


def _quoted(arg: str) -> str:
    return f"'{arg}'" if " " in arg else arg


def _studies(res: Assessment, out: Path | None, params: PhysicalParams, realistic: Conditions,
             controllers: list[str], grid: tuple[int, int], delays: tuple[float, float], t_final: float,
             workers: int, say: Callable[[str], None]) -> None:
    """The torque budget (ideal sensor, continuous) and the delay margin (the realistic rate,
    actuator and quantisation, no noise: the delay's effect alone), as figures."""
    from sipctl import plots
    from sipctl.simulation.sensors import Sensor
    from sipctl.sweeps.sampled import delay_margin
    from sipctl.sweeps.torque_budget import budget

    def every_quarter(what: str) -> Callable[[int, int], None]:
        said = [-1]

        def tell(done: int, total: int) -> None:
            quarter = 4 * done // max(total, 1)
            if quarter > said[0]:
                said[0] = quarter
                say(f"{what}: {done}/{total}")
        return tell

    say(f"torque budget: {grid[0]} x {grid[1]} starts per controller and limit")
    b = budget(controllers, params, grid=grid, t_final=t_final, progress=every_quarter("torque budget, runs"),
               out=None if out is None else out / "budget.npz", force=True)  # assess owns its folder
    rate = realistic.control_rate or 200.0
    sensor = Sensor(quantize=realistic.quantize)  # no noise: the margin of the delay alone
    limited = PhysicalParams(**{**params.to_dict(), "tau_max": realistic.tau_max})
    say(f"delay margin at {rate:g} Hz: {len(controllers)} controllers x {len(table1_starts(params))} starts")
    d = delay_margin(controllers, limited, control_rate=rate, sensor=sensor, t_final=t_final, d_max=delays[0],
                     resolution=delays[1], out=None if out is None else out / "delay.npz", force=True,
                     workers=workers, progress=every_quarter("delay margin, bisections"))
    res.studies = {"budget": {k: v for k, v in b.to_dict().items() if k in (
        "tau_max", "grid", "th0_range", "th1_range", "by_controller", "all_starts_reached_from_tau_max")},
                   "delay": {k: v for k, v in d.to_dict().items() if k in (
                       "control_rate", "sensor", "d_max", "resolution", "params", "by_controller")}}
    if out is not None:
        res.figures["budget"] = plots.save(plots.budget_figure(b), out / "budget.png")
        res.figures["delay"] = plots.save(plots.delay_figure(d), out / "delay.png")


def report(res: Assessment) -> str:
    """The Markdown report of an assessment."""
    lines = ["# Assessment: IDA-PBC (21), PD, FL and LQR under ideal and realistic conditions", "",
             f"Soft inverted pendulum, `k = {res.k:g}`, the paper's other parameters; each run to "
             f"{res.t_final:g} s from rest at Table I's starts, with the paper's gains (Table I; Fig. 5's "
             "PD, FL) and LQR (`sipctl.control.lqr`: `Q = diag(1, 1, 0.1, 0.1)`, `R = 1`). *Settles*: "
             f"within {SETTLE_TOL:g} rad of `q_d = [0, 0]` from some sample to the end. Reproduce it all "
             "with `sipctl assess`; every run with the command in its row's list below.", ""]
    for cond in res.conditions:
        lines += [f"## {cond.name.capitalize()}: {cond.text()}", ""]
        lines += _markdown(HEADER, res.table(cond.name))
        lines += ["", "Commands:", ""]
        lines += [f"- {r['controller']}, {r['start']}: `{r['command']}`" for r in res.rows
                  if r["condition"] == cond.name]
        lines.append("")
    if res.studies:
        b, d = res.studies["budget"], res.studies["delay"]
        lines += ["## How much torque each controller needs", "",
                  f"Share of {b['grid'][0]} x {b['grid'][1]} starts at rest in "
                  f"`theta0 in [{b['th0_range'][0]:.3g}, {b['th0_range'][1]:.3g}]`, `theta1 in "
                  f"[{b['th1_range'][0]:.3g}, {b['th1_range'][1]:.3g}]` rad that settle, continuous control "
                  f"and the true state, per actuator limit (`sipctl sweep budget --k {res.k:g} --grid "
                  f"'{b['grid'][0]} {b['grid'][1]}'`):", ""]
        per = b["by_controller"]
        cols = list(next(iter(per.values())))
        trs = [[c, *(f"{100 * row[x]['success_rate']:.0f} %" for x in cols)] for c, row in per.items()]
        lines += _markdown(["tau_max [N m] =", *cols], trs)
        if "budget" in res.figures:
            lines += ["", "![torque budget](budget.png)"]
        lines += ["", "## Delay margin", "",
                  f"The largest sensor delay at which each run still settles, at {d['control_rate']:g} Hz "
                  f"with the realistic actuator (and quantisation), without noise, bisection to "
                  f"{1e3 * d['resolution']:g} ms on [0, {1e3 * d['d_max']:g}] ms (`sipctl sweep delay "
                  f"--k {_exact(res.k)} --control-rate {_exact(d['control_rate'])} --d-max "
                  f"{_exact(d['d_max'])} --resolution {_exact(d['resolution'])} --t-final "
                  f"{_exact(res.t_final)}` with the same `--tau-max`, `--quantize`); "
                  "'-': does not settle even without delay; a margin of d_max: at least that.", ""]
        per = d["by_controller"]
        cols = list(next(iter(per.values())))
        def margin(cell: dict) -> str:
            if cell["margin_ms"] is None:
                return "-"
            fails = cell["failing_ms"]
            return f"{cell['margin_ms']:.1f}" + ("" if fails is None else f" (fails at {fails:.1f})")

        trs = [[c, *(margin(row[x]) for x in cols)] for c, row in per.items()]
        lines += _markdown(["margin [ms] from", *cols], trs)
        if "delay" in res.figures:
            lines += ["", "![delay margin](delay.png)"]
    lines += ["", f"Wall time {res.wall_time_s:.0f} s.", ""]
    return "\n".join(lines)


def _markdown(header: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    """A Markdown table."""
    return ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)] + [
        "| " + " | ".join(r) + " |" for r in rows]


def check_conditions(tau_max, control_rate, noise_std, seed, quantize, delay) -> Conditions:
    """The realistic set from its settings, each checked as ``sipctl simulate`` checks it."""
    from sipctl import settings as run

    given = {"tau_max": tau_max, "control_rate": control_rate, "noise_std": noise_std, "seed": seed,
             "quantize": quantize, "delay": delay}
    spec = run.resolve({"controller": "pd", **{k: v for k, v in given.items() if v is not None}})
    if spec.control_rate is None:
        raise ParameterError("the realistic set is sampled: give control_rate", "control_rate")
    s = spec.sensor
    return Conditions("realistic", tau_max=spec.params.tau_max, control_rate=spec.control_rate,
                      noise_std=() if s is None else s.noise_std, seed=0 if s is None else s.seed,
                      quantize=None if s is None else s.quantize, delay=0.0 if s is None else s.delay)


