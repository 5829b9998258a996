"""The Sec. IV-C comparison: IDA-PBC, PD and FL from ``q_sv`` at ``k = 1``, against the paper.

Sec. IV-C of the paper compares the three controllers of Fig. 5 by the RMSE of ``theta0`` and
``theta1`` against ``q_d = 0`` and by the cost "modulus of the integral of the input torque
over time", ``|int tau dt|``, and prints nine numbers (:data:`PAPER`). It states neither the
horizon, nor the sampling of the RMSE, nor the solver (docs/model.md). This module

- computes the same figures from any run (:func:`figures`) and their dependence on the
  horizon (:func:`horizon_study`: prefixes of one run to 60 s, whose samples are those of a
  run to ``T`` up to the integration tolerance);
- tests, on the same runs, the explanations of why the paper's numbers differ from ours
  (:func:`study`): the horizon, the sampling, the solver (MATLAB's ``ode45`` and fixed steps,
  emulated by :mod:`sipctl.paper.emulation`), the reading of "cost", the start, the reading of
  the baselines' laws, and the plant; each with a verdict computed from its numbers
  (:func:`verdict`). The report's Markdown of all this is :mod:`sipctl.paper.report`.

Nothing here changes the model or the laws: the alternative readings of the PD and FL laws
(:mod:`sipctl.paper.emulation`) are built from generated functions for the hypothesis tests
only, and the project's own laws are the generated ``ctrl_<c>``.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from sipctl import metrics
from sipctl.model.calls import BufferedCall
from sipctl.model.catalogue import catalogue
from sipctl.paper.emulation import (
    FL_COORDINATES,
    Loop,
    Ode45Result,
    euler_step,
    fixed_step,
    fl_coordinate_loop,
    generated_step,
    loop_torques,
    ode45,
    pd_left_inverse_loop,
    scenario_loop,
)
from sipctl.presets import get_scenario
from sipctl.settings import execute, resolve
from sipctl.simulation.trajectory import Trajectory

COMPARED = ("fig5-ida", "fig5-pd", "fig5-fl")
HORIZONS = (10.0, 20.0, 30.0, 40.0, 50.0, 60.0)  # s, the horizon study of issue 8
STUDY_HORIZON_S = metrics.PAPER_HORIZON_S  # one run per controller to here; prefixes below
ODE45_DEFAULTS = {"rtol": 1e-3, "atol": 1e-6, "refine": 4}  # MATLAB's odeset defaults
MATCH_TOL = 0.05  # a figure "matches" the paper's when within 5 % of it
FINE_DT = 1e-3  # s, the sampling of the reference runs of the sampling hypothesis


@dataclass(frozen=True)
class Figures:
    """Sec. IV-C's figures of one run: RMSE of ``theta0`` and ``theta1`` against ``q_d`` [rad]
    and a cost [N m s] (``|int tau dt|`` unless a hypothesis says otherwise)."""

    rmse0: float
    rmse1: float
    cost: float

    def values(self) -> tuple[float, float, float]:
        return (self.rmse0, self.rmse1, self.cost)

    def deviation(self, ref: Figures) -> tuple[float, float, float]:
        """``(ours - ref) / ref`` for each figure."""
        return tuple((a - b) / b for a, b in zip(self.values(), ref.values(), strict=True))


# Sec. IV-C: rmse_theta0, rmse_theta1 and |int tau dt|, k = 1, start q_sv, q_d = 0.
PAPER = {"fig5-ida": Figures(1.0989, 2.1263, 4.2764),
         "fig5-pd": Figures(4.6836, 7.4893, 2.3465),
         "fig5-fl": Figures(3.3527, 5.1856, 6.7094)}
FIGURE_NAMES = ("RMSE theta0", "RMSE theta1", "cost")


def figures(t: np.ndarray, x: np.ndarray, tau: np.ndarray, q_d=(0.0, 0.0),
            horizon: float | None = None) -> Figures:
    """Sec. IV-C's figures over the samples ``t <= horizon`` (all when ``None``): RMSE of each
    angle (:func:`sipctl.metrics.rmse`) and ``|int tau dt|`` by the trapezoidal rule on the
    same samples (:func:`sipctl.metrics.control_cost`). Samples need not be uniform."""
    t = np.asarray(t, dtype=float)
    keep = slice(None) if horizon is None else t <= horizon * (1 + 1e-12)
    r = metrics.rmse(np.asarray(x)[keep, :2], q_d)
    return Figures(float(r[0]), float(r[1]), metrics.control_cost(t[keep], np.asarray(tau)[keep]))


def trajectory_figures(traj: Trajectory, horizon: float | None = None) -> Figures:
    """:func:`figures` of a :class:`~sipctl.simulation.trajectory.Trajectory` (a prefix if ``horizon``)."""
    return figures(traj.t, traj.x, traj.tau, traj.q_d, horizon)


def label(name: str) -> str:
    """How tables and figures name the run of preset ``name``: its controller's title (``IDA-PBC``)."""
    return catalogue().controller(get_scenario(name).controller).title


def ordering(values: Mapping[str, float]) -> str:
    """``"IDA-PBC < PD < FL"``: the controllers from the lowest value to the highest."""
    return " < ".join(label(n) for n in sorted(values, key=lambda n: values[n]))


# --- the horizon study ------------------------------------------------------------------------

@dataclass
class HorizonStudy:
    """Sec. IV-C's figures at each horizon (prefixes of one run per controller) and the horizons
    that bring ours closest to the paper's: per figure, among :data:`HORIZONS` (``closest``)
    and over every output sample in ``(0, t_max]`` (``best``: ``(T, value)`` per figure); and
    the one ``T`` in ``(0, t_max]`` that brings both RMSEs closest at once (``joint``:
    ``(T, figures at T)``, the smallest largest relative deviation)."""

    horizons: tuple[float, ...]
    rows: dict[str, dict[float, Figures]]
    closest: dict[str, tuple[float, float, float]]
    best: dict[str, tuple[tuple[float, float], ...]]
    joint: dict[str, tuple[float, Figures]]
    t_max: float
    prefixes: dict[str, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict, repr=False)

    def common(self, names: Sequence[str], which: Sequence[int] = (0, 1)) -> tuple[float, float]:
        """The one horizon in ``(0, t_max]`` that brings the figures ``which`` of all the
        controllers ``names`` closest to the paper's at once, and the largest relative
        deviation there: ``(T, deviation)``."""
        t = self.prefixes[names[0]][0]
        dev = np.zeros(len(t))
        for n in names:
            tn, pre = self.prefixes[n]
            if len(tn) != len(t) or not np.allclose(tn, t):
                raise ValueError("the runs must share their output times")
            paper = np.array(PAPER[n].values())[list(which)]
            dev = np.maximum(dev, np.max(np.abs(pre[:, list(which)] - paper) / paper, axis=1))
        idx = np.flatnonzero((t > 0) & (t <= self.t_max * (1 + 1e-12)))
        j = idx[int(np.argmin(dev[idx]))]
        return float(t[j]), float(dev[j])


def prefix_figures(t: np.ndarray, x: np.ndarray, tau: np.ndarray, q_d=(0.0, 0.0)) -> np.ndarray:
    """Sec. IV-C's figures of every prefix ``[0, t_j]`` of one run at once: ``(n, 3)`` rows of
    RMSE theta0, RMSE theta1 and ``|int_0^t_j tau dt|`` (trapezoidal, as :func:`figures`)."""
    t = np.asarray(t, dtype=float)
    e2 = (np.asarray(x)[:, :2] - np.asarray(q_d, dtype=float)) ** 2
    n = np.arange(1, len(t) + 1)[:, None]
    rmse = np.sqrt(np.cumsum(e2, axis=0) / n)
    tau = np.asarray(tau, dtype=float)
    integral = np.r_[0.0, np.cumsum(0.5 * (tau[1:] + tau[:-1]) * np.diff(t))]
    return np.column_stack([rmse, np.abs(integral)])


def horizon_study(runs: Mapping[str, Trajectory], horizons: Sequence[float] = HORIZONS) -> HorizonStudy:
    """The figures of each run of ``runs`` (keyed as :data:`PAPER`) at each horizon, as prefixes
    of the one run, and the horizons closest to the paper's values. Each run must reach the
    longest horizon."""
    rows, closest, best, joint, prefixes = {}, {}, {}, {}, {}
    t_max = min(traj.t_end for traj in runs.values())
    for name, traj in runs.items():
        if max(horizons) > traj.t_end * (1 + 1e-12):
            raise ValueError(f"{name} ends at {traj.t_end:g} s, before the horizon {max(horizons):g} s")
        rows[name] = {float(T): trajectory_figures(traj, T) for T in horizons}
        paper = np.array(PAPER[name].values())
        closest[name] = tuple(min(horizons, key=lambda T, i=i: abs(rows[name][T].values()[i] - paper[i]))
                              for i in range(3))
        pre = prefix_figures(traj.t, traj.x, traj.tau, traj.q_d)
        prefixes[name] = (np.asarray(traj.t), pre)
        idx = np.flatnonzero((traj.t > 0) & (traj.t <= t_max * (1 + 1e-12)))
        at = [idx[int(np.argmin(np.abs(pre[idx, i] - paper[i])))] for i in range(3)]
        best[name] = tuple((float(traj.t[j]), float(pre[j, i])) for i, j in enumerate(at))
        dev = np.max(np.abs(pre[idx, :2] - paper[:2]) / paper[:2], axis=1)
        j = idx[int(np.argmin(dev))]
        joint[name] = (float(traj.t[j]), Figures(*(float(v) for v in pre[j])))
    return HorizonStudy(tuple(float(T) for T in horizons), rows, closest, best, joint, t_max, prefixes)


# --- the hypotheses --------------------------------------------------------------------------

@dataclass
class Variant:
    """One way of computing Sec. IV-C's figures: a label and, per controller, the figures (or
    ``None`` when the run did not complete) and a note (steps, divergence, ...)."""

    label: str
    figures: dict[str, Figures | None]
    notes: dict[str, str] = field(default_factory=dict)
    per_controller: bool = False  # True: each controller with a setting of its own (a best T)
    check: bool = False  # True: a check of the emulation, not an explanation (left out of "best")


@dataclass
class Hypothesis:
    """One explanation of the gap to the paper, the variants that test it, and the verdict
    computed from their numbers (:func:`verdict`). ``which`` are the figures it can move
    (0, 1: the RMSEs, 2: the cost)."""

    key: str
    title: str
    question: str
    variants: list[Variant]
    which: tuple[int, ...] = (0, 1, 2)
    verdict: str = ""


def within(fig: Figures | None, name: str, which: Sequence[int], tol: float = MATCH_TOL) -> bool:
    """Are the figures ``which`` of ``fig`` all within ``tol`` (relative) of the paper's?"""
    if fig is None:
        return False
    dev = fig.deviation(PAPER[name])
    return all(abs(dev[i]) <= tol for i in which)


def worst(fig: Figures | None, name: str, which: Sequence[int]) -> float:
    """The largest relative deviation from the paper over the figures ``which`` (inf if none)."""
    if fig is None:
        return math.inf
    dev = fig.deviation(PAPER[name])
    return max(abs(dev[i]) for i in which)


def verdict(h: Hypothesis, baseline: Variant) -> str:
    """What the numbers of ``h`` say, per controller and per kind of figure (both RMSEs; the
    cost): the variants that bring them within :data:`MATCH_TOL` of the paper's, or the one
    that comes closest and by how much; and whether ours already is within it."""
    parts = []
    kinds = (("RMSE", tuple(i for i in h.which if i < 2)), ("cost", tuple(i for i in h.which if i == 2)))
    for what, which in kinds:
        if not which:
            continue
        for name in COMPARED:
            tested = [v for v in h.variants if name in v.figures and not v.check]
            if not tested:
                continue
            hits = [v for v in tested if within(v.figures[name], name, which)]
            best = min(tested, key=lambda v, n=name: worst(v.figures[n], n, which))
            dev = worst(best.figures[name], name, which)
            base = worst(baseline.figures[name], name, which)
            ours = f"ours {_pct(base)}; " if base <= MATCH_TOL else ""
            if hits:
                text = f"{ours}within 5 % with {len(hits)} variant(s), best '{best.label}' ({_pct(dev)})"
            else:
                text = f"{ours}none within 5 %, closest '{best.label}' ({_pct(dev)})"
            parts.append(f"{label(name)} {what}: {text}")
    return "; ".join(parts) + "."


def _pct(x: float) -> str:
    if not np.isfinite(x):
        return "n/a"
    return f"{100 * x:.0f} %" if abs(x) >= 0.095 else f"{100 * x:.1f} %"


@dataclass
class Study:
    """The Sec. IV-C study: the runs, the horizon study, the hypotheses with their verdicts,
    and ``ode45``'s runs at each horizon (own points)."""

    runs: dict[str, Trajectory]
    horizon: HorizonStudy
    hypotheses: list[Hypothesis]
    baseline: Variant
    level: str
    ode45_by_horizon: dict[float, dict[str, Ode45Result]] = field(default_factory=dict)
    wall_time_s: float = 0.0
    timings: dict[str, float] = field(default_factory=dict)

    def best(self, name: str, which: Sequence[int]) -> tuple[Hypothesis, Variant]:
        """The hypothesis and variant that bring controller ``name``'s figures ``which``
        closest to the paper's (smallest largest relative deviation)."""
        pairs = [(h, v) for h in self.hypotheses if set(which) <= set(h.which)
                 for v in h.variants if name in v.figures and not v.check]
        return min(pairs, key=lambda hv: worst(hv[1].figures[name], name, which))


LEVELS = ("standard", "full")  # "full" adds the costliest variants (see hypotheses)


def _figs(t, x, tau, status) -> Figures | None:
    return figures(t, x, tau) if status == "ok" else None


def _uniform(T: float, dt: float) -> np.ndarray:
    return np.linspace(0.0, T, int(round(T / dt)) + 1)


@dataclass
class _Context:
    runs: dict[str, Trajectory]
    loops: dict[str, Loop]
    T: float
    dt: float  # the output sampling of the runs [s]
    baseline: Variant
    horizon: HorizonStudy
    full: bool
    ode_own: dict[float, dict[str, Ode45Result]] = field(default_factory=dict)
    fine: dict[str, Trajectory] = field(default_factory=dict)

    def ode45_own(self, T: float) -> dict[str, Ode45Result]:
        """``[t, y] = ode45(f, [0 T], x0)`` for each controller (cached)."""
        if T not in self.ode_own:
            self.ode_own[T] = {n: ode45(self.loops[n], T) for n in COMPARED}
        return self.ode_own[T]


def _horizon(c: _Context) -> Hypothesis:
    hs = c.horizon
    variants = [Variant(f"uniform {c.dt:g} s, T = {T:g} s", {n: hs.rows[n][T] for n in COMPARED})
                for T in hs.horizons]
    variants.append(Variant(f"each controller at its own best T in (0, {hs.t_max:g}] s for both RMSEs",
                            {n: hs.joint[n][1] for n in COMPARED},
                            {n: f"T = {hs.joint[n][0]:.2f} s" for n in COMPARED}, per_controller=True))
    return Hypothesis("a", "the horizon",
                      f"Is there a horizon T at which our runs (uniform samples every {c.dt:g} s) give "
                      "the paper's figures?", variants)


def _sampling(c: _Context) -> Hypothesis:
    c.fine = {n: execute(dataclasses.replace(resolve({"scenario": n}), t_final=c.T, dt=FINE_DT))
              for n in COMPARED}
    variants = []
    for dt in (0.001, 0.01, 0.05, 0.1, 0.5):
        k = int(round(dt / FINE_DT))
        variants.append(Variant(f"uniform {dt:g} s, T = {c.T:g} s", {
            n: figures(c.fine[n].t[::k], c.fine[n].x[::k], c.fine[n].tau[::k]) for n in COMPARED}))
    own = c.ode45_own(c.T)
    ends = {n: np.isin(r.t, r.steps) for n, r in own.items()}
    variants.append(Variant(f"ode45's step ends only (Refine 1), T = {c.T:g} s", {
        n: _figs(r.t[ends[n]], r.x[ends[n]], r.tau[ends[n]], r.status) for n, r in own.items()}))
    for T in c.horizon.horizons:
        runs = c.ode45_own(T)
        variants.append(Variant(f"ode45's own points (Refine 4), T = {T:g} s", {
            n: _figs(r.t, r.x, r.tau, r.status) for n, r in runs.items()},
            {n: f"{r.n_steps} steps" for n, r in runs.items()}))
    # how much of that is the emulation's own sensitivity: the best of those horizons again, from
    # a start moved at rounding level (the stiff runs' step sequences are chaotic at that level)
    own_T = [v for v in variants if v.label.startswith("ode45's own points")]
    best = min(own_T, key=lambda v: max(worst(v.figures.get(n), n, (0, 1)) for n in ("fig5-ida", "fig5-fl")))
    T_best = float(best.label.rsplit("T = ", 1)[1].split(" s")[0])
    moved = {n: ode45(dataclasses.replace(c.loops[n], x0=c.loops[n].x0 * (1 + 1e-12)), T_best)
             for n in COMPARED}
    variants.append(Variant(f"ode45's own points (Refine 4), T = {T_best:g} s, start x (1 + 1e-12)", {
        n: _figs(r.t, r.x, r.tau, r.status) for n, r in moved.items()},
        {n: f"{r.n_steps} steps" for n, r in moved.items()}, check=True))
    return Hypothesis("b", "the sampling of the RMSE",
                      "Does the spacing of uniform samples, or taking the samples at the solver's own "
                      "points instead of uniformly in time (MATLAB's `[t, y] = ode45(f, [0 T], y0)` "
                      "returns each step's end and 3 points interpolated inside it, Refine = 4), give "
                      "the paper's figures? ode45 is emulated on the generated closed loop (RelTol "
                      "1e-3, AbsTol 1e-6, MaxStep T/10); its steps depend on T, so each T is its own run.",
                      variants)


def _solver(c: _Context) -> Hypothesis:
    grid = _uniform(c.T, 0.01)
    tv = {n: ode45(c.loops[n], c.T, t_eval=grid) for n in COMPARED}
    variants = [Variant(f"ode45, tspan = 0:0.01:{c.T:g}",
                        {n: _figs(r.t, r.x, r.tau, r.status) for n, r in tv.items()},
                        {n: f"{r.n_steps} steps, {r.n_failed} failed" for n, r in tv.items()})]
    if c.full:
        from scipy.integrate import solve_ivp

        for label, kw in (("t_eval every 0.01 s", {"t_eval": grid}), ("its own steps", {})):
            figs, notes = {}, {}
            for n in COMPARED:
                f = BufferedCall(c.loops[n].f)
                sol = solve_ivp(lambda _t, x, f=f: f(x)[0].copy(), (0.0, c.T), c.loops[n].x0, method="RK45",
                                rtol=ODE45_DEFAULTS["rtol"], atol=ODE45_DEFAULTS["atol"], **kw)
                X = sol.y.T
                figs[n] = _figs(sol.t, X, loop_torques(c.loops[n], X), "ok" if sol.success else "failed")
                notes[n] = (f"{len(sol.t) - 1} steps, " if not kw else "") + f"{sol.nfev} f-evals"
            variants.append(Variant(f"SciPy RK45 (rtol 1e-3, atol 1e-6), {label}", figs, notes))
    return Hypothesis("c", "an explicit solver at ode45's default tolerances",
                      "Does Dormand-Prince 5(4) at RelTol 1e-3, AbsTol 1e-6 on this stiff closed loop "
                      "(eigenvalues of several hundred 1/s) follow another trajectory than ours? "
                      f"Output every 0.01 s, T = {c.T:g} s.", variants)


def _fixed(c: _Context) -> Hypothesis:
    steps = (1e-2, 5e-3, 1e-3)
    runs = [*(("rk4", h) for h in steps), ("radau", 1e-2), *(("euler", h) for h in steps)]
    if c.full:
        runs += [("radau", 1e-3), ("euler", 1e-4)]
    names = {"rk4": "RK4 (generated rk4_<c>)", "radau": "Radau IIA (generated radau_<c>)",
             "euler": "explicit Euler"}
    variants = []
    for kind, h in runs:
        figs, notes = {}, {}
        for n in COMPARED:
            step = euler_step(c.loops[n], h) if kind == "euler" else generated_step(n, kind, h)
            t, X, tau, status, message = fixed_step(c.loops[n], step, c.T, h)
            figs[n] = _figs(t, X, tau, status)
            notes[n] = message
        variants.append(Variant(f"{names[kind]}, h = {h:g} s", figs, notes))
    return Hypothesis("d", "a fixed-step solver",
                      f"Does a fixed-step solver (output every 0.01 s, T = {c.T:g} s) give the paper's "
                      "figures?", variants)


def _costs(c: _Context) -> Hypothesis:
    own = c.ode45_own(c.T)
    sources = {"uniform 1 ms": {n: (c.fine[n].t, c.fine[n].tau) for n in COMPARED},
               "ode45's own points": {n: (r.t, r.tau) for n, r in own.items()},
               "ode45's step ends": {n: (r.t[np.isin(r.t, r.steps)], r.tau[np.isin(r.t, r.steps)])
                                     for n, r in own.items()},
               "every ode45 evaluation, in order": {n: (r.log[:, 0], r.log[:, 1]) for n, r in own.items()}}
    readings = [("|int tau dt|", "uniform 1 ms", lambda t, u: abs(np.trapezoid(u, t))),
                ("int |tau| dt", "uniform 1 ms", lambda t, u: np.trapezoid(np.abs(u), t)),
                ("int tau^2 dt", "uniform 1 ms", lambda t, u: np.trapezoid(u ** 2, t)),
                ("sqrt(int tau^2 dt)", "uniform 1 ms", lambda t, u: math.sqrt(np.trapezoid(u ** 2, t))),
                ("max |tau|", "uniform 1 ms", lambda t, u: float(np.max(np.abs(u)))),
                ("|sum tau| 0.01 s (rectangles)", "uniform 1 ms",
                 lambda t, u: abs(float(np.sum(u[:-1:10]))) * 0.01),
                ("|int tau dt|", "ode45's own points", lambda t, u: abs(np.trapezoid(u, t))),
                ("|int tau dt|", "ode45's step ends", lambda t, u: abs(np.trapezoid(u, t))),
                ("|trapz(t, tau)|", "every ode45 evaluation, in order", lambda t, u: abs(np.trapezoid(u, t)))]
    variants = []
    for label, src, fn in readings:
        figs = {}
        for n in COMPARED:
            b = c.baseline.figures[n]
            figs[n] = Figures(b.rmse0, b.rmse1, float(fn(*sources[src][n])))
        variants.append(Variant(f"{label}, {src}", figs))
    return Hypothesis("e", "other readings of \"cost\"",
                      f"Does another reading of the cost (T = {c.T:g} s), or computing it on ode45's points "
                      "or on a torque logged inside the ODE function (every stage, rejected attempts "
                      "included), give the paper's three costs?", variants, which=(2,))


def _start(c: _Context) -> Hypothesis:
    variants = []
    for label, q0 in (("[-6.18, 6.87] (Fig. 5's caption)", (-6.18, 6.87)),
                      ("[-6.1875, 6.8720] (docs/model.md)", (-6.1875, 6.8720))):
        figs = {}
        for n in COMPARED:
            tr = execute(resolve({"scenario": n, "t_final": c.T, "q0": q0}))
            figs[n] = trajectory_figures(tr) if tr.ok else None
        variants.append(Variant(f"start {label}, T = {c.T:g} s", figs))
    return Hypothesis("f", "the start", "Does the start the paper prints (rounded) change the figures?",
                      variants)


def _laws(c: _Context) -> Hypothesis:
    from scipy.integrate import solve_ivp

    grid = _uniform(c.T, 0.01)
    variants = []
    inverses = (((0.8, 0.4), " (Moore-Penrose: ours, rebuilt)"), ((1.0, 0.0), ""), ((0.0, 2.0), ""))
    loops = [("fig5-pd", pd_left_inverse_loop(AL), f"PD with A^L = [{AL[0]:g}, {AL[1]:g}]{tag}")
             for AL, tag in inverses]
    loops += [("fig5-fl", fl_coordinate_loop(k), f"FL with u on {k}{' (ours, rebuilt)' if k == 'z0' else ''}")
              for k in FL_COORDINATES]
    for name, loop, label in loops:
        f = BufferedCall(loop.f)
        sol = solve_ivp(lambda _t, x, f=f: f(x)[0].copy(), (0.0, c.T), loop.x0, method="LSODA",
                        rtol=1e-8, atol=1e-10, t_eval=grid)
        X = sol.y.T
        ok = sol.success and len(sol.t) == len(grid)
        ts = metrics.settling_time(sol.t, X[:, :2], loop.q_d) if ok else None
        fig = _figs(sol.t, X, loop_torques(loop, X), "ok" if ok else "failed")
        variants.append(Variant(label, {name: fig},
                                {name: sol.message if not ok else
                                 ("does not settle" if ts is None else f"settles at {ts:.1f} s")}))
    return Hypothesis("g", "other readings of the PD and FL laws",
                      "Does another left inverse A^L of A in the PD law, or the FL law's outer PD acting "
                      "on another coordinate than z0, give the paper's figures? (LSODA at rtol 1e-8 on "
                      "loops rebuilt from generated functions; the rows marked 'rebuilt' are the "
                      "project's laws built the same way and must equal ours.)", variants)


def _plant(c: _Context) -> Hypothesis:
    variants = []
    for key, factor in (("beta", 0.8), ("beta", 1.2), ("D", 0.8), ("D", 1.2)):
        figs = {}
        for n in COMPARED:
            spec = resolve({"scenario": n, "t_final": c.T})
            params = dataclasses.replace(spec.params, **{key: getattr(spec.params, key) * factor})
            tr = execute(dataclasses.replace(spec, params=params))
            figs[n] = trajectory_figures(tr) if tr.ok else None
        variants.append(Variant(f"{key} x {factor:g}", figs))
    return Hypothesis("h", "a plant that differs from ours",
                      "How far do the figures move if the paper's plant (and the controllers' model of "
                      "it) differs from ours by 20 % in the damping beta or the diameter D? (q_sv does "
                      "not change: neither enters eq. (2).)", variants)


STEPS = (("a", _horizon), ("b", _sampling), ("c", _solver), ("d", _fixed), ("e", _costs), ("f", _start),
         ("g", _laws), ("h", _plant))


def study(runs: Mapping[str, Trajectory], level: str = "standard",
          progress: Callable[[str], None] | None = None, horizons: Sequence[float] = HORIZONS) -> Study:
    """Sec. IV-C's horizon study and the test of each explanation of the gap to the paper, on
    the same three runs: ``runs`` holds ``fig5-ida``, ``fig5-pd``, ``fig5-fl`` to
    ``max(horizons)`` (:data:`STUDY_HORIZON_S`) with the project's solver (what ``sipctl
    reproduce`` ran); every other run of the study goes to that horizon too.

    (a) the horizon; (b) the sampling of the RMSE (uniform spacing; ``ode45``'s own points at
    each horizon); (c) an explicit solver at ``ode45``'s default tolerances; (d) fixed-step
    solvers; (e) other readings of "cost"; (f) the start; (g) other readings of the PD and FL
    laws; (h) a plant that differs from ours. ``level="full"`` adds SciPy's RK45 to (c) and
    Radau IIA at ``h = 1e-3`` and Euler at ``h = 1e-4`` to (d)."""
    if level not in LEVELS:
        raise ValueError(f"unknown study level {level!r}; choose from {', '.join(LEVELS)}")
    say = progress or (lambda _text: None)
    start = time.perf_counter()
    T = float(max(horizons))
    runs = {n: runs[n] for n in COMPARED}
    hs = horizon_study(runs, horizons)
    dt = float(runs["fig5-ida"].t[1] - runs["fig5-ida"].t[0])
    baseline = Variant(f"ours: T = {T:g} s, uniform {dt:g} s, {runs['fig5-ida'].integrator}",
                       {n: trajectory_figures(runs[n], T) for n in COMPARED})
    c = _Context(runs, {n: scenario_loop(n) for n in COMPARED}, T, dt, baseline, hs, level == "full")
    out, timings = [], {}
    for key, fn in STEPS:
        t0 = time.perf_counter()
        h = fn(c)
        h.verdict = verdict(h, baseline)
        out.append(h)
        timings[key] = time.perf_counter() - t0
        say(f"Sec. IV-C ({key}) {h.title}: {timings[key]:.1f} s")
    return Study(runs, hs, out, baseline, level, c.ode_own, time.perf_counter() - start, timings)


