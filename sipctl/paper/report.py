"""The reproduction's report in Markdown: Table I and Sec. IV-C beside the paper's numbers, how
they were computed, and the Sec. IV-C study's tables and conclusion (the numbers come from
:mod:`sipctl.paper.reproduce` and :mod:`sipctl.paper.comparison`; this module only writes)."""

from __future__ import annotations

import platform
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from sipctl.model import generated
from sipctl.paper.claims import FigureClaim
from sipctl.paper.comparison import (
    COMPARED,
    FIGURE_NAMES,
    MATCH_TOL,
    PAPER,
    Figures,
    HorizonStudy,
    Hypothesis,
    Study,
    Variant,
    _pct,
    label,
    ordering,
    worst,
)
from sipctl.presets import FIG5, TABLE1, fig3_K_B, scenarios
from sipctl.settings import summary

if TYPE_CHECKING:
    from sipctl.settings import RunSpec
    from sipctl.simulation.trajectory import Trajectory


def _md(text: str) -> str:
    """Text for a Markdown table cell (``|`` escaped)."""
    return str(text).replace("|", "\\|")


def _cell(fig: Figures | None, name: str, i: int) -> str:
    if fig is None:
        return "did not complete"
    v, p = fig.values()[i], PAPER[name].values()[i]
    return f"{v:.4g} ({'+' if v >= p else ''}{_pct((v - p) / p)})"


def _table(first: str, names: Sequence[str], which: Sequence[int], rows: Sequence[tuple[str, list[str]]],
           notes: bool = False) -> list[str]:
    """A Markdown table: a column per (controller, figure), the paper's row first."""
    extra = ["notes"] if notes else []
    cols = [first, *(f"{label(n)} {FIGURE_NAMES[i]}" for n in names for i in which), *extra]
    paper = ["**paper**", *(f"**{PAPER[n].values()[i]:.4f}**" for n in names for i in which),
             *([""] * len(extra))]
    out = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols), "| " + " | ".join(paper) + " |"]
    return out + ["| " + " | ".join([_md(label), *cells]) + " |" for label, cells in rows]


def horizon_markdown(hs: HorizonStudy, dt: float) -> list[str]:
    """The horizon study as Markdown: the figures at each horizon beside the paper's, the
    horizon among them closest to each, and the time at which ours comes closest."""
    lines = [f"Prefixes of one run per controller to {hs.t_max:g} s (uniform samples every {dt:g} s; a "
             "prefix equals a run to that horizon up to the integration tolerance). Each cell: ours "
             "(deviation from the paper).", ""]
    rows = [(f"{T:g}", [_cell(hs.rows[n][T], n, i) for n in COMPARED for i in range(3)]) for T in hs.horizons]
    rows.append(("closest of these", [f"{hs.closest[n][i]:g} s" for n in COMPARED for i in range(3)]))
    rows.append((f"T in (0, {hs.t_max:g}] where ours comes closest",
                 [f"{hs.best[n][i][0]:.2f} s ({hs.best[n][i][1]:.4g})" for n in COMPARED for i in range(3)]))
    return lines + _table("T [s]", COMPARED, (0, 1, 2), rows)


def hypothesis_markdown(h: Hypothesis, baseline: Variant) -> list[str]:
    """One hypothesis: the question, a table of its variants beside ours and the paper's, and the
    verdict."""
    names = [n for n in COMPARED if any(n in v.figures for v in h.variants)]
    rows = []
    for v in [baseline, *h.variants]:
        cells = [_cell(v.figures.get(n), n, i) if n in v.figures else "" for n in names for i in h.which]
        notes = "; ".join(f"{label(n)}: {s}" for n, s in v.notes.items() if s)
        rows.append((f"*{v.label}*" if v is baseline else v.label, [*cells, _md(notes)]))
    table = _table("variant", names, h.which, rows, notes=True)
    return [f"#### ({h.key}) {h.title}", "", h.question, "", *table, "", f"**Verdict:** {h.verdict}", ""]


def _joint_best(s: Study, names: Sequence[str], which: Sequence[int]) -> tuple[Hypothesis, Variant, float]:
    pairs = [(h, v) for h in s.hypotheses if set(which) <= set(h.which) for v in h.variants
             if all(n in v.figures for n in names) and not (v.per_controller or v.check)]
    h, v = min(pairs, key=lambda hv: max(worst(hv[1].figures[n], n, which) for n in names))
    return h, v, max(worst(v.figures[n], n, which) for n in names)


def _not_explained(unexplained: Sequence[str]) -> str:
    return ("- **Not explained** by any variant tested (within 5 %): "
            + ("; ".join(unexplained) if unexplained else "nothing") + ".")


def _unexplained(s: Study) -> list[str]:
    """Each figure no variant tested brings within :data:`MATCH_TOL` of the paper's."""
    out = []
    for name in COMPARED:
        for what, which in (("RMSE", (0, 1)), ("cost", (2,))):
            _, v = s.best(name, which)
            dev = worst(v.figures[name], name, which)
            if dev > MATCH_TOL:
                out.append(f"{label(name)}'s {what} (closest {_pct(dev)})")
    return out


def _explanation(s: Study, supported: str = "Supported") -> tuple[list[str], Variant, float]:
    """The best single setting for IDA-PBC's and FL's RMSE together (the ``supported`` line, or
    that there is none) and what no variant explains; with that setting and its deviation."""
    hs = s.horizon
    pair = ("fig5-ida", "fig5-fl")
    h, v, dev = _joint_best(s, pair, (0, 1))
    T_c, dev_c = hs.common(pair)
    own = max(worst(hs.joint[n][1], n, (0, 1)) for n in pair)
    fl_T, fl_ts = hs.joint["fig5-fl"][0], s.runs["fig5-fl"].settle_time
    late = (f", but FL's horizon would end before FL settles ({fl_ts:.1f} s)"
            if fl_ts is not None and fl_T < fl_ts else "")
    each = ", ".join(f"{label(n)} {hs.joint[n][0]:.1f} s" for n in pair)
    sampling = next((x for x in s.hypotheses if x.key == "b"), None)
    moved = next((x for x in (sampling.variants if sampling else []) if x.label.endswith("(1 + 1e-12)")),
                 None)
    if moved is not None and moved.label.startswith(v.label + ","):
        spread = max(abs(moved.figures[n].deviation(v.figures[n])[i]) for n in pair for i in (0, 1)
                     if moved.figures.get(n) and v.figures.get(n))
        late += (f"; a rounding-level change of the start moves these figures by up to {_pct(spread)}, "
                 "the emulation's own uncertainty")
    best = (f"- **{supported}**: ({h.key}) '{v.label}' gives IDA-PBC's and FL's RMSE (all four numbers) "
            f"within {_pct(dev)} of the paper's, one setting for both. Uniform sampling at one "
            f"horizon for both comes no closer than {_pct(dev_c)} (T = {T_c:.1f} s); with a horizon "
            f"of its own for each ({each}) within {_pct(own)}{late}.") if dev <= MATCH_TOL else (
        f"- No single setting gives IDA-PBC's and FL's RMSE together within 5 % (closest: ({h.key}) "
        f"'{v.label}', {_pct(dev)}).")
    return [best, _not_explained(_unexplained(s))], v, dev


def conclusion_markdown(s: Study) -> list[str]:
    """What the evidence supports, computed from the study's numbers: per controller the
    closest explanation of the RMSE and of the cost, whether one horizon can give the paper's
    figures, how well-conditioned the cost is, and the orderings."""
    hs = s.horizon
    base = s.baseline
    lines = []
    for name in COMPARED:
        h, v = s.best(name, (0, 1))
        hc, vc = s.best(name, (2,))
        r, c = worst(v.figures[name], name, (0, 1)), worst(vc.figures[name], name, (2,))
        T_all, dev_all = hs.common([name], (0, 1, 2))
        ours_r, ours_c = worst(base.figures[name], name, (0, 1)), worst(base.figures[name], name, (2,))
        lines.append(
            f"- **{label(name)}**: ours is off by up to {_pct(ours_r)} on the "
            f"RMSE and {_pct(ours_c)} on the cost. Closest RMSE: ({h.key}) "
            f"'{v.label}', off by up to {_pct(r)}; closest cost: ({hc.key}) '{vc.label}', off by {_pct(c)}. "
            f"On our uniform samples the best single horizon for all three figures, T = {T_all:.2f} s, "
            f"leaves them up to {_pct(dev_all)} off.")
    explained, v, dev = _explanation(s)
    lines += ["", *explained]
    ratio = {n: float(np.trapezoid(np.abs(s.runs[n].tau), s.runs[n].t)) / max(s.runs[n].control_cost, 1e-300)
             for n in COMPARED}
    plant = next((h for h in s.hypotheses if h.key == "h"), None)
    text = ("- **The cost is ill-conditioned**: |int tau dt| is a small difference of large torques "
            "(int |tau| dt is " + ", ".join(f"{ratio[n]:.1f}x" for n in COMPARED) + " of it for "
            + ", ".join(label(n) for n in COMPARED) + ")")
    if plant is not None:
        move = {i: max(abs(v.figures[n].deviation(base.figures[n])[i]) for v in plant.variants
                       for n in COMPARED if v.figures.get(n) is not None) for i in range(3)}
        text += (f"; a 20 % change of beta or D moves the costs by up to {_pct(move[2])} but the RMSEs by at "
                 f"most {_pct(max(move[0], move[1]))}")
    lines += [text + ".", "", "Orderings (lowest first):", "",
              "| | RMSE theta0 | RMSE theta1 | cost |", "|---|---|---|---|"]
    rows = [("paper", PAPER), (base.label, base.figures)]
    if dev <= MATCH_TOL:
        rows.append((v.label, v.figures))
    for row_label, figs in rows:
        lines.append(f"| {_md(row_label)} | "
                     + " | ".join(ordering({n: figs[n].values()[i] for n in COMPARED})
                                                       for i in range(3)) + " |")
    agree = [FIGURE_NAMES[i] for i in range(3) if ordering({n: base.figures[n].values()[i] for n in COMPARED})
             == ordering({n: PAPER[n].values()[i] for n in COMPARED})]
    differ = [f for f in FIGURE_NAMES if f not in agree]
    lines += ["", "Ours agrees with the paper's ordering on "
              + (", ".join(agree) if agree else "none of the three")
              + (f" and not on {', '.join(differ)}" if differ else "") + "."]
    return lines


# --- the reproduction's report -------------------------------------------------------------------


@dataclass
class Reproduction:
    """What :func:`reproduce` wrote and computed."""

    out_dir: Path
    runs: dict[str, tuple[RunSpec, Trajectory]] = field(default_factory=dict)
    files: list[Path] = field(default_factory=list)
    study: Study | None = None
    wall_time_s: float = 0.0
    setup_s: float = 0.0  # the generated code checked and its C compiled or loaded, before any run
    claims: list[FigureClaim] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return all(traj.ok for _, traj in self.runs.values())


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


def _deviation(ours: float | None, paper: float) -> str:
    if ours is None or not np.isfinite(ours):
        return "n/a"
    return f"{'+' if ours >= paper else ''}{_pct((ours - paper) / paper)}"


def summary_markdown(rep: Reproduction, t_final: float, tol: float) -> list[str]:
    """The report's first section: what reproduces, within how much, what does not and the
    best explanation tested, and how Figs. 2-5 compare (computed from the runs, the study and
    :mod:`sipctl.paper.claims`)."""
    lines = ["## Summary", ""]
    table = [n for n in TABLE1 if n in rep.runs]
    if table:
        done = [n for n in table if rep.runs[n][1].reached]
        slow = max(done, key=lambda n: rep.runs[n][1].settle_time) if done else None
        slowest = f" (the slowest, test {slow[-1]}, at {rep.runs[slow][1].settle_time:.2f} s)" if slow else ""
        lines.append(f"- **Table I (Fig. 4)**: {len(done)} of {len(table)} IDA-PBC swing-ups reach q_d "
                     f"within {tol:g} rad by {t_final:g} s{slowest}"
                     + ". The paper gives no numbers for them: its claims about them are measured in the "
                     "figures' table below.")
    compared = [n for n in COMPARED if n in rep.runs]
    if compared:
        cells, within = [], []
        for name in compared:
            spec, traj = rep.runs[name]
            sm = summary(traj, spec)
            ours = (*sm["rmse"], sm["control_cost"])
            devs = [_deviation(o, p) for o, p in zip(ours, PAPER[name].values(), strict=True)]
            cells.append(f"{label(name)} {' / '.join(devs)}")
            pairs = enumerate(zip(ours, PAPER[name].values(), strict=True))
            within += [f"{label(name)}'s {FIGURE_NAMES[i]}" for i, (o, p) in pairs
                       if o is not None and np.isfinite(o) and abs(o - p) <= MATCH_TOL * abs(p)]
        lines.append(f"- **Sec. IV-C (Fig. 5, k = 1 from q_sv)**, ours against the paper (RMSE theta0 / RMSE "
                     f"theta1 / |int tau dt|): {'; '.join(cells)}. Within {100 * MATCH_TOL:g} %: "
                     + (", ".join(within) if within else "none") + ".")
    if rep.study is not None:
        lines += _explanation(rep.study, "Best explanation tested")[0]
    else:
        lines.append("- The explanations of the differences are tested by the study of Sec. IV-C "
                     "(`sipctl reproduce` without `--study none`).")
    if rep.claims:
        held = [c for c in rep.claims if c.holds]
        failed = [c for c in rep.claims if c.holds is False]
        nots = " (not: " + "; ".join(f"{c.figure}: {c.statement}" for c in failed) + ")" if failed else ""
        open_ = [c for c in rep.claims if c.holds is None]
        if open_:
            nots += f", {len(open_)} undecided (a run it needs did not settle)"
        lines.append(f"- **Figs. 2-5**: the paper's figures are drawings without data, so what is compared "
                     f"is what its text says about each; {len(held)} of {len(rep.claims)} statements hold on "
                     f"ours{nots}"
                     + ", measured as the table in *Figs. 2-5 against the paper's text* says.")
    return lines + [""]


def claims_markdown(claims: Sequence[FigureClaim]) -> list[str]:
    """The paper's statements about its figures beside our measurement of each."""
    out = ["## Figs. 2-5 against the paper's text", "",
           "The paper's figures have no data to compare with, so each statement its text makes about "
           "them is measured on our runs and analyses (`sipctl/paper/claims.py`); the curves themselves "
           "can be set beside the paper's by eye below.", "",
           "| figure | the paper says | measured by | ours | holds |", "|---|---|---|---|---|"]
    for c in claims:
        verdict = "yes" if c.holds else "**no**" if c.holds is False else "undecided"
        out.append(f"| {_md(c.figure)} | {_md(c.statement)} | {_md(c.measure)} | {_md(c.evidence)} "
                   f"| {verdict} |")
    return out


def report(rep: Reproduction, t_final: float, dt: float, integrator: str, rtol: float) -> str:
    tol = next(iter(rep.runs.values()))[1].settle_tol if rep.runs else 0.05
    lines = ["# Reproduction of the paper's simulations", "",
             "Generated by `sipctl reproduce` (`make demo`). Paper: *Assessing an Energy-Based Control "
             "for the Soft Inverted Pendulum in Hamiltonian Form*.", "",
             *summary_markdown(rep, t_final, tol),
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
               "adaptive step with error control, see `sipctl/simulation/generated_radau.py`)"
               if integrator == "radau" else "")
             + f", rtol = atol = {rtol:g}; model and controllers from the generated code only "
             f"(manifest hash `{generated.manifest()['content_hash'][:16]}`).",
             "- **Parameters**: m = 1, l = 1, D = 0.1, g = 9.81, beta = 0.1 (README: the model and its "
             "conventions); k and the "
             "gains per Table I; q_sv is the side equilibrium of eq. (2) at tau = 0 with theta0 < 0, "
             "solved numerically for each k.", "",
             "## Sec. IV-C: comparison (k = 1, start q_sv, Fig. 5)", "",
             "| controller | reached q_d | settling time [s] | RMSE theta0 (ours) | RMSE theta0 (paper) "
             "| deviation | RMSE theta1 (ours) | RMSE theta1 (paper) | deviation | cost (ours) "
             "| cost (paper) "
             "| deviation | peak torque [N m] | final state [th0, th1] | status |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for name in FIG5:
        if name not in rep.runs:
            continue
        spec, traj = rep.runs[name]
        s = summary(traj, spec)
        p0, p1, pc = PAPER[name].values()  # Sec. IV-C's figures
        fs = s["final_state"] or [None, None]
        reached, ts = _reach(traj)
        lines.append(f"| {label(name)} | {reached} | {ts} | {_fmt(s['rmse'][0])} | {p0:.4f} | "
                     f"{_deviation(s['rmse'][0], p0)} | {_fmt(s['rmse'][1])} | {p1:.4f} | "
                     f"{_deviation(s['rmse'][1], p1)} | {_fmt(s['control_cost'])} | {pc:.4f} | "
                     f"{_deviation(s['control_cost'], pc)} | "
                     f"{_fmt(s['peak_torque'], 2)} | "
                     f"[{_fmt(fs[0], 3)}, {_fmt(fs[1], 3)}] | {traj.status} |")
    lines += ["", "## Table I (Fig. 4): IDA-PBC swing-up", "",
              "| test | reached q_d | settling time [s] | k | start q | K_B, K_P, K_V | RMSE theta0 "
              "| RMSE theta1 | cost | peak torque [N m] | final state [th0, th1, dth0, dth1] "
              "| wall time of the run [s] "
              "| status |",
              "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for name in TABLE1:
        if name not in rep.runs:
            continue
        spec, traj = rep.runs[name]
        s = summary(traj, spec)
        sc = scenarios()[name]
        q0 = f"{sc.q0_text} = [{spec.q0[0]:.4f}, {spec.q0[1]:.4f}]"
        fs = ", ".join(_fmt(v, 3) for v in (s["final_state"] or []))
        reached, ts = _reach(traj)
        lines.append(f"| {name[-1]} ({sc.figure}) | {reached} | {ts} | {spec.params.k:g} | {q0} | "
                     f"{', '.join(f'{g:g}' for g in spec.gains.values)} | {_fmt(s['rmse'][0])} | "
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
        lines += study_sections(rep.study)
    if rep.claims:
        lines += ["", *claims_markdown(rep.claims)]
    lines += ["", "## Figures", "",
              "Fig. 2: equilibria of eq. (2) over the torque at k = 1 (a) and over the stiffness at "
              "tau = 0 (b); stable = the potential's Hessian is positive definite.", "",
              "![Fig. 2](fig2.png)", "",
              f"Fig. 3: closed-loop stability of the vertical with IDA-PBC at K_B = {fig3_K_B():g}; "
              "points from the "
              "eigenvalues of the linearisation (23), curve the exact boundary from the derivation: "
              f"`{generated.manifest()['stability']['closed_loop']}`.", "",
              "![Fig. 3](fig3.png)", "",
              "Fig. 4: the six tests of Table I (rows 1-2: k = 1, tests 1-3; rows 3-4: k = 2, tests 4-6).",
              "", "![Fig. 4](fig4.png)", "",
              "Fig. 5: PD and FL from q_sv at k = 1, with IDA-PBC (= test 2) for comparison.", "",
              "![Fig. 5](fig5.png)", "",
              "Each run's trajectory is in `data/<scenario>.csv` with its parameters in "
              "`data/<scenario>.params.json`.", "",
              f"Total wall time {rep.wall_time_s:.1f} s, of which the one-time set-up (the generated code "
              f"checked, its C compiled or loaded from the cache) {rep.setup_s:.2f} s, in no run's wall time"
              + (f", and the Sec. IV-C study {rep.study.wall_time_s:.1f} s" if rep.study else "")
              + f" (Python {platform.python_version()}, backend `{generated.backend()}`).", ""]
    return "\n".join(lines)


def study_sections(st: Study) -> list[str]:
    dt = float(st.runs["fig5-ida"].t[1] - st.runs["fig5-ida"].t[0])
    lines = ["", "## Sec. IV-C study: horizon, sampling, solver, cost", "",
             "### What the evidence says", ""]
    lines += conclusion_markdown(st)
    lines += ["", "### Horizon study", ""]
    lines += horizon_markdown(st.horizon, dt)
    lines += ["", "### Why the paper's numbers differ from ours: the tests", "",
              "Each explanation is tested on the same three runs (k = 1, start q_sv, the paper's gains); "
              "the first row of each table is ours, every cell is our value and its deviation from the "
              f"paper's. A figure *matches* when within {100 * MATCH_TOL:g} % of the paper's. "
              "Nothing here changes the model or the laws the project uses (`sipctl/paper/comparison.py`; "
              f"study level `{st.level}`, {st.wall_time_s:.1f} s: "
              + ", ".join(f"({k}) {v:.1f} s" for k, v in st.timings.items()) + ").", ""]
    for h in st.hypotheses:
        lines += hypothesis_markdown(h, st.baseline)
    return lines
