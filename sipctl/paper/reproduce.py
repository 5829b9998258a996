"""Reproduce the paper's simulations: Table I (Fig. 4), the comparison of Fig. 5 and
Sec. IV-C, and the analyses of Figs. 2 and 3, into one folder with a Markdown report.

Every run is integrated to :data:`sipctl.metrics.PAPER_HORIZON_S` (60 s) by default, long
enough for each of the paper's runs to settle; the report leads with whether and when each run
settled. The paper states neither its horizon, nor its sampling, nor its solver (MODEL.md):
the report states ours, and :mod:`sipctl.comparison` adds Sec. IV-C's horizon study and the
test of each explanation of the gap between our figures and the paper's.
"""

from __future__ import annotations

import platform
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from sipctl import io, plots
from sipctl.metrics import PAPER_HORIZON_S
from sipctl.model import equilibrium, generated
from sipctl.model import stability as analysis
from sipctl.paper import comparison
from sipctl.paper.scenarios import SCENARIOS
from sipctl.params import PhysicalParams
from sipctl.settings import DEFAULTS, RunSpec, execute, resolve, summary
from sipctl.simulation.trajectory import Trajectory

TABLE1 = [f"table1-{i}" for i in range(1, 7)]
FIG5 = ["fig5-ida", "fig5-pd", "fig5-fl"]
# Sec. IV-C: RMSE of theta0, theta1 against q_d = 0 and |int tau dt|, k = 1, start q_sv.
PAPER_RESULTS = {n: (comparison.LABELS[n], *comparison.PAPER[n].values()) for n in comparison.COMPARED}
STUDY_LEVELS = ("none", *comparison.LEVELS)
TAU_RANGE = (-12.0, 12.0, 97)  # Fig. 2a sweep, N m
K_RANGE = (0.2, 5.0, 73)  # Fig. 2b sweep, N m
FIG3_K = np.linspace(0.25, 4.5, 18)
FIG3_KP = np.linspace(0.0, 40.0, 21)


def stderr_progress(text: str) -> None:
    print(f"sipctl reproduce: {text}", file=sys.stderr, flush=True)


@dataclass
class Reproduction:
    """What :func:`reproduce` wrote and computed."""

    out_dir: Path
    runs: dict[str, tuple[RunSpec, Trajectory]] = field(default_factory=dict)
    files: list[Path] = field(default_factory=list)
    study: comparison.Study | None = None
    wall_time_s: float = 0.0

    @property
    def ok(self) -> bool:
        return all(traj.ok for _, traj in self.runs.values())


def equilibria_data(params: PhysicalParams, tau: float = 0.0, tau_range=TAU_RANGE, k_range=K_RANGE,
                    box: tuple[float, float] = equilibrium.DEFAULT_BOX,
                    progress: Callable[[int, int], None] | None = None):
    """The two sweeps of Fig. 2: over ``tau`` at ``params.k``, over ``k`` at ``tau``;
    ``progress(done, total)`` counts the Newton iterations of both."""
    first = (lambda d, n: progress(d, 2 * n)) if progress else None
    second = (lambda d, n: progress(n + d, 2 * n)) if progress else None
    by_tau = equilibrium.sweep_by_value(params, "tau", np.linspace(*tau_range), box=box, progress=first)
    by_k = equilibrium.sweep_by_value(params, "k", np.linspace(*k_range), tau=tau, box=box, progress=second)
    return by_tau, by_k


def figure2(params: PhysicalParams, path: Path, tau: float = 0.0,
            box: tuple[float, float] = equilibrium.DEFAULT_BOX,
            progress: Callable[[int, int], None] | None = None) -> Path:
    """Fig. 2 for ``params`` (panel a at ``params.k``, panel b at torque ``tau``)."""
    by_tau, by_k = equilibria_data(params, tau, box=box, progress=progress)
    return plots.save(plots.equilibria_figure(by_tau, params.k, by_k, tau, box), path)


def figure3(params: PhysicalParams, K_B: float, path: Path, K_V: float = 1.0) -> Path:
    """Fig. 3 at ``K_B``, with the Table I gains marked."""
    smap = analysis.stability_map(params, K_B, FIG3_K, FIG3_KP, K_V=K_V)
    marks = [(1.0, 25.0, "Table I, k = 1"), (2.0, 1.0, "Table I, k = 2")] if K_B == 10 else []
    return plots.save(plots.stability_figure(smap, marks), path)


def _fmt(x: float | None, digits: int = 4) -> str:
    return "n/a" if x is None or not np.isfinite(x) else f"{x:.{digits}f}"


def _reach(traj: Trajectory) -> tuple[str, str]:
    """The reached / settling-time cells of a run."""
    if not traj.ok:
        return "no (run did not complete)", "n/a"
    return ("yes", f"{traj.settle_time:.2f}") if traj.reached else ("**no**", "never")


def _settling_summary(rep: Reproduction, t_final: float, tol: float) -> str:
    done = {n: t for n, (_, t) in rep.runs.items()}
    missed = [n for n, t in done.items() if not t.reached]
    if missed:
        return (f"**Not every run settles within {tol:g} rad of q_d by the horizon ({t_final:g} s): "
                + ", ".join(missed) + " do(es) not** (see the tables); its RMSE and cost are those of "
                "a run that has not finished its job.")
    slowest = max(done, key=lambda n: done[n].settle_time)
    return (f"Every run settles within {tol:g} rad of q_d before the horizon of {t_final:g} s; the "
            f"slowest, {slowest}, at {done[slowest].settle_time:.2f} s.")


def _report(rep: Reproduction, t_final: float, dt: float, integrator: str, rtol: float) -> str:
    tol = next(iter(rep.runs.values()))[1].settle_tol if rep.runs else 0.05
    lines = ["# Reproduction of the paper's simulations", "",
             "Generated by `sipctl reproduce` (`make demo`). Paper: *Assessing an Energy-Based Control "
             "for the Soft Inverted Pendulum in Hamiltonian Form*.", "",
             "## How these numbers were computed", "",
             f"- **Horizon**: {t_final:g} s from rest (`dq0 = 0`), target `q_d = [0, 0]`. The paper does "
             "not state its horizon; RMSE and cost depend on it"
             + (" (see the Sec. IV-C study below)." if rep.study else " (`sipctl reproduce` without "
                "`--study none` adds a horizon study)."),
             f"- **Settling**: a run has *reached* q_d when, from some output sample t_s on, "
             f"max(|theta0 - q_d0|, |theta1 - q_d1|) <= {tol:g} rad at every sample to the end; t_s is "
             "its *settling time* (`sipctl.metrics`). " + _settling_summary(rep, t_final, tol),
             f"- **Sampling**: uniform grid, dt = {dt:g} s ({int(round(t_final / dt)) + 1} samples); RMSE "
             "of theta0 and theta1 against q_d over those samples; control cost = |integral of tau dt| "
             "(trapezoidal rule on the same grid), as defined in Sec. IV-C.",
             f"- **Solver**: `{integrator}`"
             + (f" (generated {generated.manifest()['integrators']['radau']['method']}, L-stable, "
               "adaptive step with error control, see `sipctl/simulation.py`)"
               if integrator == "radau" else "")
             + f", rtol = atol = {rtol:g}; model and controllers from the generated code only "
             f"(manifest hash `{generated.manifest()['content_hash'][:16]}`).",
             "- **Parameters**: m = 1, l = 1, D = 0.1, g = 9.81, beta = 0.1 (README: the model and its "
             "conventions); k and the "
             "gains per Table I; q_sv is the side equilibrium of eq. (2) at tau = 0 with theta0 < 0, "
             "solved numerically for each k.", "",
             "## Sec. IV-C: comparison (k = 1, start q_sv, Fig. 5)", "",
             "| controller | reached q_d | settling time [s] | RMSE theta0 (ours) | RMSE theta0 (paper) "
             "| RMSE theta1 (ours) | RMSE theta1 (paper) | cost (ours) | cost (paper) | peak torque [N m] "
             "| final state [th0, th1] | status |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for name in FIG5:
        if name not in rep.runs:
            continue
        spec, traj = rep.runs[name]
        s = summary(traj, spec)
        label, p0, p1, pc = PAPER_RESULTS[name]
        fs = s["final_state"] or [None, None]
        reached, ts = _reach(traj)
        lines.append(f"| {label} | {reached} | {ts} | {_fmt(s['rmse'][0])} | {p0:.4f} | "
                     f"{_fmt(s['rmse'][1])} | {p1:.4f} | {_fmt(s['control_cost'])} | {pc:.4f} | "
                     f"{_fmt(s['peak_torque'], 2)} | "
                     f"[{_fmt(fs[0], 3)}, {_fmt(fs[1], 3)}] | {traj.status} |")
    lines += ["", "## Table I (Fig. 4): IDA-PBC swing-up", "",
              "| test | reached q_d | settling time [s] | k | start q | K_B, K_P, K_V | RMSE theta0 "
              "| RMSE theta1 | cost | peak torque [N m] | final state [th0, th1, dth0, dth1] | wall time [s] "
              "| status |",
              "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for name in TABLE1:
        if name not in rep.runs:
            continue
        spec, traj = rep.runs[name]
        s = summary(traj, spec)
        sc = SCENARIOS[name]
        q0 = f"{sc.q0_text} = [{spec.q0[0]:.4f}, {spec.q0[1]:.4f}]"
        fs = ", ".join(_fmt(v, 3) for v in (s["final_state"] or []))
        reached, ts = _reach(traj)
        lines.append(f"| {name[-1]} ({sc.figure}) | {reached} | {ts} | {spec.params.k:g} | {q0} | "
                     f"{', '.join(f'{g:g}' for g in spec.gains)} | {_fmt(s['rmse'][0])} | "
                     f"{_fmt(s['rmse'][1])} | {_fmt(s['control_cost'])} | {_fmt(s['peak_torque'], 2)} | "
                     f"[{fs}] | {traj.wall_time_s:.3f} | {traj.status} |")
    failed = [(n, t) for n, (_, t) in rep.runs.items() if not t.ok]
    if failed:
        lines += ["", "**Runs that did not complete:**", ""]
        lines += [f"- {n}: {t.message}" for n, t in failed]
    warned = [(n, w) for n, (_, t) in rep.runs.items() for w in t.warnings]
    if warned:
        lines += ["", "**Warnings:**", ""]
        lines += [f"- {n}: {w}" for n, w in warned]
    if rep.study is not None:
        lines += _study_sections(rep.study)
    lines += ["", "## Figures", "",
              "Fig. 2: equilibria of eq. (2) over the torque at k = 1 (a) and over the stiffness at "
              "tau = 0 (b); stable = the potential's Hessian is positive definite.", "",
              "![Fig. 2](fig2.png)", "",
              "Fig. 3: closed-loop stability of the vertical with IDA-PBC at K_B = 10; points from the "
              "eigenvalues of the linearisation (23), curve the exact boundary from the derivation: "
              f"`{generated.manifest()['stability']['closed_loop']}`.", "",
              "![Fig. 3](fig3.png)", "",
              "Fig. 4: the six tests of Table I (rows 1-2: k = 1, tests 1-3; rows 3-4: k = 2, tests 4-6).",
              "", "![Fig. 4](fig4.png)", "",
              "Fig. 5: PD and FL from q_sv at k = 1, with IDA-PBC (= test 2) for comparison.", "",
              "![Fig. 5](fig5.png)", "",
              "Each run's trajectory is in `data/<scenario>.csv` with its parameters in "
              "`data/<scenario>.params.json`.", "",
              f"Total wall time {rep.wall_time_s:.1f} s"
              + (f", of which the Sec. IV-C study {rep.study.wall_time_s:.1f} s" if rep.study else "")
              + f" (Python {platform.python_version()}, backend `{generated.backend()}`).", ""]
    return "\n".join(lines)


def _study_sections(st: comparison.Study) -> list[str]:
    dt = float(st.runs["fig5-ida"].t[1] - st.runs["fig5-ida"].t[0])
    lines = ["", "## Sec. IV-C study: horizon, sampling, solver, cost", "",
             "### What the evidence says", ""]
    lines += comparison.conclusion_markdown(st)
    lines += ["", "### Horizon study", ""]
    lines += comparison.horizon_markdown(st.horizon, dt)
    lines += ["", "### Why the paper's numbers differ from ours: the tests", "",
              "Each explanation is tested on the same three runs (k = 1, start q_sv, the paper's gains); "
              "the first row of each table is ours, every cell is our value and its deviation from the "
              f"paper's. A figure *matches* when within {100 * comparison.MATCH_TOL:g} % of the paper's. "
              "Nothing here changes the model or the laws the project uses (`sipctl/comparison.py`; "
              f"study level `{st.level}`, {st.wall_time_s:.1f} s: "
              + ", ".join(f"({k}) {v:.1f} s" for k, v in st.timings.items()) + ").", ""]
    for h in st.hypotheses:
        lines += comparison.hypothesis_markdown(h, st.baseline)
    return lines


def reproduce(out_dir: str | Path, t_final: float = PAPER_HORIZON_S, dt: float = DEFAULTS["dt"],
              integrator: str = DEFAULTS["integrator"], rtol: float = DEFAULTS["rtol"],
              study: str = "standard",
              progress: Callable[[str], None] | None = stderr_progress) -> Reproduction:
    """Run Table I and Fig. 5 to ``t_final``, draw Figs. 2-5, run the Sec. IV-C study
    (:func:`sipctl.comparison.study` at ``study`` level, or ``"none"``) and write
    ``out_dir/report.md``. The study uses the Fig. 5 runs when they reach its horizon
    (60 s, the default solver and sampling), and runs of its own otherwise."""
    if study not in STUDY_LEVELS:
        raise ValueError(f"unknown study level {study!r}; choose from {', '.join(STUDY_LEVELS)}")
    say = progress or (lambda _text: None)
    start = time.perf_counter()
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise io.OutputError(f"cannot write into {out}: it is not a directory")
    try:
        (out / "data").mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise io.OutputError(f"cannot create {out}: {err.strerror or err}") from None
    io.check_writable(out / "report.md")
    rep = Reproduction(out)
    names = [*TABLE1, *FIG5]
    for i, name in enumerate(names, 1):
        spec = resolve({"scenario": name, "t_final": t_final, "dt": dt, "integrator": integrator,
                        "rtol": rtol, "atol": rtol})
        traj = execute(spec)
        rep.runs[name] = (spec, traj)
        rep.files += io.write_trajectory(out / "data" / f"{name}.csv", traj, spec.to_dict())
        rmse = traj.rmse
        reach = f"settled at {traj.settle_time:.2f} s" if traj.reached else "did not settle"
        say(f"[{i}/{len(names)}] {name}: {spec.controller}, k = {spec.params.k:g}, {reach}, "
            f"rmse = [{rmse[0]:.4f}, {rmse[1]:.4f}], cost = {traj.control_cost:.4f}, "
            f"{traj.status} in {traj.wall_time_s:.2f} s" + (f" ({traj.message})" if traj.message else ""))
    def titled(name: str, letters: str) -> tuple[Trajectory, str, str]:
        spec, traj = rep.runs[name]
        sc = SCENARIOS[name]
        what = f"$k = {spec.params.k:g}$, $q_0$ = {plots.math_label(sc.q0_text)}"
        label = {"ida-pbc": "IDA-PBC", "pd": "PD", "fl": "FL"}[spec.controller]
        return (traj, f"({letters[0]}) {label}: {what}", f"({letters[1]}) {label}: shape, {what}")

    say("drawing Fig. 4 (Table I) and Fig. 5 (PD, FL)")
    fig4_runs = [titled(n, l2) for n, l2 in zip(TABLE1, ["ad", "be", "cf", "gj", "hk", "il"], strict=True)]
    rep.files.append(plots.save(plots.grid_figure(
        fig4_runs, [[0, 1, 2], [3, 4, 5]],
        f"Fig. 4: IDA-PBC (21), Table I tests 1-6 (rows 1-2: k = 1, rows 3-4: k = 2), horizon {t_final:g} s"),
        out / "fig4.png"))
    fig5_runs = [titled("fig5-pd", "ab"), titled("fig5-fl", "cd"), titled("fig5-ida", "--")]
    fig5_runs[2] = (fig5_runs[2][0], "IDA-PBC for comparison (= Fig. 4b)", "IDA-PBC: shape (= Fig. 4e)")
    rep.files.append(plots.save(plots.grid_figure(
        fig5_runs, [[0, 1, 2]],
        f"Fig. 5: PD (a, b) and FL (c, d) from $q_{{sv}}$ at $k = 1$, IDA-PBC for comparison; "
        f"horizon {t_final:g} s"),
        out / "fig5.png"))
    params = PhysicalParams()
    say(f"Fig. 2: equilibria of eq. (2) over {TAU_RANGE[2]} torques and {K_RANGE[2]} stiffnesses")
    rep.files.append(figure2(params, out / "fig2.png"))
    say("Fig. 3: closed-loop stability map at K_B = 10")
    rep.files.append(figure3(params, 10.0, out / "fig3.png"))
    if study != "none":
        say(f"Sec. IV-C study ({study}): horizons {', '.join(f'{T:g}' for T in comparison.HORIZONS)} s "
            "and the hypotheses (a)-(h)")
        rep.study = comparison.study(_study_runs(rep, dt, integrator, rtol), study, say)
    rep.wall_time_s = time.perf_counter() - start
    rep.files.append(io.write_text(out / "report.md", _report(rep, t_final, dt, integrator, rtol)))
    say(f"done in {rep.wall_time_s:.1f} s: {out / 'report.md'}")
    return rep


def _study_runs(rep: Reproduction, dt: float, integrator: str, rtol: float) -> dict[str, Trajectory]:
    """The Fig. 5 runs for the Sec. IV-C study: the reproduction's own if they are the study's
    (to its horizon, default solver and tolerance, complete), else fresh ones."""
    T = comparison.STUDY_HORIZON_S
    out = {}
    for name in comparison.COMPARED:
        spec, traj = rep.runs[name]
        own = integrator == DEFAULTS["integrator"] and rtol == DEFAULTS["rtol"]
        if not (own and traj.ok and traj.t_end >= T):
            traj = execute(resolve({"scenario": name, "t_final": T, "dt": dt}))
        out[name] = traj
    return out
