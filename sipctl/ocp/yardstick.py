"""The yardstick (issue 20, point 3): how far each controller is from the optimum.

For the paper's starts (Table I's three for the stiffness ``k``; Fig. 5 starts at Table I test
2's, ``q_sv``) and a grid of actuator limits ``tau_max``, the open-loop optimal ``int tau^2 dt``
that brings the SIP to ``q_d`` at rest in ``T`` (:func:`sipctl.ocp.collocation.optimal`: the
collocation stage with :data:`SUBSTEPS` Radau IIA steps per interval of held torque, and its
mesh check on twice the intervals), next to what each controller spends, ``int tau^2 dt`` over
the same ``[0, T]`` under the same limit, where it has settled within the settling band by ``T``
(else "does not reach"), and the ratio. And a Pareto front: the optimal effort against the
horizon ``T`` for a few limits, from one start, each horizon with the table's hold length
(``T / N`` the same, so the intervals grow with ``T``).

Why the collocation stage alone: the multiple-shooting polish of ``sipctl optimal`` changes the
effort by about 1e-4 (relative) at four substeps (measured from ``[pi/4, -pi/4]`` in 5 s: 1.245676
against 1.245755) and takes 3 to 20 times as long; the mesh check, which the table reports per
cell, is the larger error (about 1 % to 4 % from 50 to 100 intervals). The open-loop replay of
each optimum is reported as in ``sipctl optimal``; over long horizons it cannot end at ``q_d``
(the open-loop plant is unstable) and the per-interval defect is what verifies the transcription.
"""

from __future__ import annotations

import copy
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from sipctl import checks, io
from sipctl.errors import ParameterError
from sipctl.metrics import SETTLE_TOL, finite_or_none
from sipctl.params import PhysicalParams
from sipctl.sweeps import STUDY_CONTROLLERS

SUBSTEPS = 4  # Radau IIA steps per interval of held torque
INTERVALS = 50
T_FINAL = 10.0  # s: the horizon of the table
TAU_GRID = (None, 5.0, 2.0)  # N m: the limits of the table (None: no limit)
PARETO_HORIZONS = (2.0, 3.0, 5.0, 10.0)
PARETO_TAU = (None, 2.0)
CARRY_TOL = 1e-6  # relative: a looser limit's own optimum above the tighter one's by more is a local one
WARM = ("line", "lqr")  # each optimum from both, the better kept: the NLP is not convex
CONTROLLERS = (*STUDY_CONTROLLERS, "nmpc")


def _limit(tau_max: float | None) -> str:
    return "none" if tau_max is None else f"{tau_max:g}"


def solve_cell(k: float, q0: Sequence[float], t_final: float, tau_max: float | None, intervals: int,
               substeps: int) -> dict:
    """One optimum (a job for :func:`sipctl.sweeps.sampled.execute`): its figures, JSON-ready."""
    from sipctl.ocp.collocation import optimal

    start = time.perf_counter()
    try:
        r = optimal(PhysicalParams(k=k, tau_max=tau_max), q0=q0, t_final=t_final, intervals=intervals,
                    shooting=False, substeps=substeps, warm=WARM)
    except ParameterError as err:
        return {"status": "refused", "success": False, "message": str(err), "wall_time_s": 0.0}
    fine = r.mesh.get("objective", [None, None])[1] if r.mesh.get("status_2n") == "Solve_Succeeded" else None
    return {"status": r.status, "success": r.success, "effort": r.effort, "effort_2n": fine,
            "best": r.effort if fine is None else min(r.effort, fine),
            "peak_torque": float(np.max(np.abs(r.u))), "mesh": r.mesh,
            "max_interval_defect": r.verify.get("max_interval_defect"),
            "replay_end_error": r.verify.get("end_error"), "iterations": r.iterations,
            "warm_used": r.settings.get("warm_used"), "warm_starts": r.stages["collocation"]["warm_starts"],
            "wall_time_s": time.perf_counter() - start, "message": r.message}


def run_controller(k: float, q0: Sequence[float], t_final: float, tau_max: float | None,
                   controller: str) -> dict:
    """One controller's run over the yardstick's horizon under its limit: settled, effort."""
    from sipctl.simulation.runner import simulate
    from sipctl.sweeps.common import study_controllers

    params = PhysicalParams(k=k, tau_max=tau_max)
    (_, ctrl), = study_controllers([controller], params, sampled=True)
    tr = simulate(ctrl, params, q0, t_final=t_final, dt_out=min(0.01, t_final / 100))
    return {"status": tr.status, "reached": bool(tr.reached), "settle_time_s": tr.settle_time,
            "effort": finite_or_none(tr.effort) if tr.ok else None,
            "peak_torque": finite_or_none(tr.peak_torque),
            "final_error": finite_or_none(tr.final_error)}



@dataclass
class YardstickResult:
    """The table (``rows``: one per start and limit, with the optimum and every controller) and
    the Pareto front (``pareto``: one per limit and horizon)."""

    k: float
    t_final: float
    intervals: int
    substeps: int
    tau_grid: tuple
    controllers: tuple[str, ...]
    rows: list[dict] = field(default_factory=list)
    pareto: list[dict] = field(default_factory=list)
    pareto_start: tuple[float, ...] = ()
    figures: dict[str, Path] = field(default_factory=dict)
    wall_time_s: float = 0.0

    def to_dict(self) -> dict:
        return {"k": self.k, "t_final": self.t_final, "intervals": self.intervals, "substeps": self.substeps,
                "tau_grid": list(self.tau_grid), "controllers": list(self.controllers),
                "settle_tol": SETTLE_TOL,
                "rows": self.rows, "pareto": self.pareto, "pareto_start": list(self.pareto_start),
                "figures": {k: str(v) for k, v in self.figures.items()}, "wall_time_s": self.wall_time_s}

    def table(self) -> tuple[list[str], list[list[str]]]:
        """The report's table: header and text cells."""
        optimum = f"optimum int tau^2 dt, N = {2 * self.intervals} ({self.intervals})"
        header = ["start", "tau_max [N m]", optimum,
                  *(f"{c}: int tau^2 dt (x optimum)" for c in self.controllers)]
        out = []
        for r in self.rows:
            opt = r["optimum"]
            if opt.get("success") and "best_from" in opt:
                own = "none" if opt["own_best"] is None else f"{opt['own_best']:.4g}"
                best = f"{opt['best']:.4g}† (own {own})"
            elif opt.get("success"):
                best = f"{opt['best']:.4g} ({opt['effort']:.4g})"
            else:
                best = f"no optimum ({opt['status']})"
            cells = [r["start"], _limit(r["tau_max"]), best]
            for c in self.controllers:
                run = r["runs"][c]
                if not run["reached"]:
                    cells.append("does not reach" + (f" ({run['status']})" if run["status"] != "ok" else ""))
                elif opt.get("success") and opt["best"] > 0:
                    cells.append(f"{run['effort']:.4g} (x{run['effort'] / opt['best']:.3g})")
                else:
                    cells.append(f"{run['effort']:.4g}")
            out.append(cells)
        return header, out

    def plot(self):
        """The Pareto front: the optimal effort against the horizon, one curve per limit."""
        from sipctl.plots.optimal import pareto_figure

        return pareto_figure(self)

    def report(self) -> str:
        """The yardstick as a Markdown section (``yardstick.md``, and ``reproduce --yardstick``)."""
        header, rows = self.table()
        lines = [f"## The yardstick: the optimum beside the controllers (k = {self.k:g})", "",
                 "The least `int tau^2 dt` that brings the SIP from each of Table I's starts (Fig. 5 starts "
                 f"at `q_sv`) to `q_d` at rest in T = {self.t_final:g} s, under each actuator limit "
                 f"(`sipctl.ocp.yardstick`: Radau IIA collocation, {self.intervals} intervals of held "
                 f"torque, {self.substeps} steps each, IPOPT: the mesh check's optimum on "
                 f"{2 * self.intervals} intervals, in brackets the one on {self.intervals}; a finer hold "
                 f"can only do better), beside each controller's `int tau^2 dt` over the same "
                 f"{self.t_final:g} s under the same limit where it has settled within {SETTLE_TOL:g} rad "
                 "by then, and the ratio to the optimum. The optimum ends exactly at `q_d` at rest; a "
                 "controller need only be inside the band. NMPC: `--controller nmpc` at 100 Hz with its "
                 "defaults.", "",
                 "| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
        lines += ["| " + " | ".join(r) + " |" for r in rows]
        if self.pareto:
            start = ", ".join(f"{v:.4g}" for v in self.pareto_start)
            lines += ["", f"Pareto front (`pareto.png`): the optimal effort from [{start}] against the "
                      "horizon, per limit.", "",
                      "| tau_max [N m] | " + " | ".join(f"T = {t:g} s" for t in self._horizons()) + " |",
                      "|---|" + "---|" * len(self._horizons())]
            for tau in dict.fromkeys(p["tau_max"] for p in self.pareto):
                cells = []
                for t in self._horizons():
                    p = next(p for p in self.pareto if p["tau_max"] == tau and p["t_final"] == t)
                    cells.append(f"{p['best']:.4g}" + ("†" if "best_from" in p else "")
                                 if p.get("success") else f"none ({p['status']})")
                lines.append(f"| {_limit(tau)} | " + " | ".join(cells) + " |")
        lines += ["", "† the optimum under a tighter limit, feasible here (a limit only removes choices): "
                  "this problem's own solve ended in a worse local optimum (own: its value), the NLP is not "
                  "convex.", "", f"Computed in {self.wall_time_s:.0f} s."]
        return "\n".join(lines) + "\n"

    def _horizons(self) -> list[float]:
        return list(dict.fromkeys(p["t_final"] for p in self.pareto))


def _by_problem(items: list[dict], key: Callable, optimum: Callable) -> list[list[tuple[float, dict]]]:
    """The optima of ``items`` grouped by the problem they share but for the limit (a start, or
    a horizon), each group as ``(limit, optimum)`` from the tightest limit to none."""
    groups: dict = {}
    for item in items:
        groups.setdefault(key(item), []).append((math.inf if item["tau_max"] is None else item["tau_max"],
                                                 optimum(item)))
    return [sorted(g, key=lambda e: e[0]) for g in groups.values()]


def _carry_over(group: list[tuple[float, dict]]) -> None:
    """A limit only removes choices: an optimum under a tighter limit is feasible under a looser
    one (same start, horizon and intervals), so a looser problem's own solve that ended in a worse
    local optimum is given the tighter one's (``best_from``: that limit; ``own_best``: its own)."""
    best, where = math.inf, None
    for limit, opt in group:
        if not opt.get("success"):
            if math.isfinite(best):  # no optimum of its own, but a feasible one
                opt.update(success=True, best=best, best_from=where, own_best=None, effort=None)
            continue
        if opt["best"] > best * (1 + CARRY_TOL):
            opt["own_best"], opt["best"], opt["best_from"] = opt["best"], best, where
        elif opt["best"] < best:
            best, where = opt["best"], (None if math.isinf(limit) else limit)


def _tau(v) -> float | None:
    from sipctl.angles import parse_limit

    v = parse_limit(v, "tau_max")
    return None if v is None else checks.positive("tau_max", v, "N m")


def yardstick(k: float = 1.0, t_final: float = T_FINAL, tau_grid: Sequence = TAU_GRID,
              controllers: Sequence[str] = CONTROLLERS, intervals: int = INTERVALS, substeps: int = SUBSTEPS,
              pareto: bool = True, pareto_horizons: Sequence[float] = PARETO_HORIZONS,
              pareto_tau: Sequence = PARETO_TAU, workers: int = 1, out_dir: str | Path | None = None,
              progress: Callable[[str], None] | None = None,
              starts: Sequence[tuple[Sequence[float], str]] | None = None) -> YardstickResult:
    """The yardstick (module docstring); with ``out_dir``, write ``yardstick.md``,
    ``yardstick.json`` and (``pareto``) ``pareto.png`` there. ``starts``: ``(q0, label)`` pairs
    (default: Table I's three for ``k``); the Pareto front starts at the first."""
    from sipctl.presets import table1_starts
    from sipctl.sweeps import sampled

    say = progress or (lambda _text: None)
    start = time.perf_counter()
    from sipctl.angles import parse_integer

    k = checks.positive("k", k, "N m/rad")
    T = checks.positive("t_final", t_final, "s")
    intervals = parse_integer(intervals, "intervals", minimum=4, maximum=100_000)
    substeps = parse_integer(substeps, "substeps", minimum=1, maximum=64)
    taus = tuple(_tau(v) for v in tau_grid)
    if not taus:
        raise ParameterError("give at least one tau_max (none: no limit)", "tau_grid")
    controllers = tuple(controllers)
    from sipctl.laws import is_reference, load_law

    known = (*STUDY_CONTROLLERS, "nmpc")
    for c in controllers:
        if is_reference(c):
            load_law(c).validate()  # a bad reference is said now; each worker process loads it again
        elif c not in known:
            raise ParameterError(f"unknown controller {c!r}; choose from {', '.join(known)}, or a law of "
                                 "one's own, FILE.py:NAME or module:NAME", "controllers")
    out = None if out_dir is None else Path(out_dir)
    if out is not None:
        io.make_folder(out)
        io.check_writable(out / "yardstick.md")
    starts = table1_starts(PhysicalParams(k=k)) if starts is None else list(starts)
    if not starts:
        raise ParameterError("give at least one start", "starts")
    res = YardstickResult(k=k, t_final=T, intervals=intervals, substeps=substeps, tau_grid=taus,
                          controllers=controllers)
    jobs, where = [], []
    solved: dict[tuple, dict] = {}  # (q0, T, tau_max, intervals) -> the row that solves that optimum
    for q0, text in starts:
        for tau in taus:
            row = {"start": text, "q0": [float(v) for v in q0], "tau_max": tau, "optimum": {}, "runs": {}}
            res.rows.append(row)
            solved.setdefault((tuple(row["q0"]), T, tau, intervals), row)
            jobs.append((solve_cell, (k, tuple(q0), T, tau, intervals, substeps)))
            where.append(("optimum", row, None))
            for c in controllers:
                jobs.append((run_controller, (k, tuple(q0), T, tau, c)))
                where.append(("run", row, c))
    pareto_start = tuple(float(v) for v in starts[0][0])
    shared: list[tuple[dict, dict]] = []
    res.pareto_start = pareto_start
    if pareto:
        for tau in tuple(_tau(v) for v in pareto_tau):
            for h in pareto_horizons:
                point = {"tau_max": tau, "t_final": checks.positive("pareto_horizons", h, "s")}
                # the table's hold length at every horizon: a longer horizon can then rest at q_d
                # (an equilibrium at tau = 0) for whole intervals, and the front cannot rise with T
                point["intervals"] = max(4, round(intervals * point["t_final"] / T))
                res.pareto.append(point)
                same = solved.get((pareto_start, point["t_final"], tau, point["intervals"]))
                if same is not None:  # the table's own problem: its solve, not a second one
                    shared.append((point, same))
                    continue
                jobs.append((solve_cell, (k, pareto_start, point["t_final"], tau, point["intervals"],
                                          substeps)))
                where.append(("pareto", point, None))
    done = [0]

    def on_result(i: int, r: dict) -> None:
        kind, target, c = where[i]
        if kind == "optimum":
            target["optimum"] = r
        elif kind == "run":
            target["runs"][c] = r
        else:
            target.update(r)
        done[0] += 1
        limit = f"tau_max {_limit(target['tau_max'])}"
        if kind == "run":
            what = f"{c} from {target['start']}, {limit}"
        elif kind == "optimum":
            what = f"optimum from {target['start']}, {limit}"
        else:
            what = f"optimum from the Pareto start, {limit}, T = {target['t_final']:g} s"
        say(f"[{done[0]}/{len(jobs)}] {what}: {r['status']}")

    sampled.execute(jobs, on_result, workers)
    for point, row in shared:  # before the carry-over: each group then decides on its own members
        point.update(copy.deepcopy(row["optimum"]))
    for group in _by_problem(res.rows, lambda r: r["start"], lambda r: r["optimum"]):
        _carry_over(group)
    for group in _by_problem(res.pareto, lambda p: p["t_final"], lambda p: p):
        _carry_over(group)
    res.wall_time_s = time.perf_counter() - start
    if out is not None:
        if pareto:
            from sipctl.plots.common import save

            res.figures["pareto"] = save(res.plot(), out / "pareto.png")
        io.write_text(out / "yardstick.md", res.report())
        io.write_json(out / "yardstick.json", res.to_dict())
    return res
