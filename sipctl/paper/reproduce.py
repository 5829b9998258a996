"""Reproduce the paper's simulations: Table I (Fig. 4), the comparison of Fig. 5 and
Sec. IV-C, and the analyses of Figs. 2 and 3, into one folder with a Markdown report.

Every run is integrated to :data:`sipctl.metrics.PAPER_HORIZON_S` (60 s) by default, long
enough for each of the paper's runs to settle; the report leads with whether and when each run
settled. The paper states neither its horizon, nor its sampling, nor its solver (docs/model.md):
the report states ours, and :mod:`sipctl.paper.comparison` adds Sec. IV-C's horizon study and the
test of each explanation of the gap between our figures and the paper's.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

from sipctl import io, plots
from sipctl.log import logger
from sipctl.metrics import PAPER_HORIZON_S
from sipctl.model import generated
from sipctl.model.catalogue import catalogue
from sipctl.model.stability import ida_pbc_gain
from sipctl.paper import comparison
from sipctl.paper.claims import figure_claims
from sipctl.paper.figures import FIG3_K, K_RANGE, TAU_RANGE, equilibria_data, figure2, figure3, table1_gains
from sipctl.paper.report import Reproduction, report
from sipctl.params import PhysicalParams
from sipctl.presets import FIG5, TABLE1, fig3_K_B, scenarios
from sipctl.settings import DEFAULTS, execute, resolve
from sipctl.simulation.trajectory import Trajectory

STUDY_LEVELS = ("none", *comparison.LEVELS)


def reproduce(out_dir: str | Path, t_final: float = PAPER_HORIZON_S, dt: float = DEFAULTS["dt"],
              integrator: str = DEFAULTS["integrator"], rtol: float = DEFAULTS["rtol"],
              study: str = "standard", yardstick: bool = False, workers: int = 1,
              progress: Callable[[str], None] | None = None) -> Reproduction:
    """Run Table I and Fig. 5 to ``t_final``, draw Figs. 2-5, run the Sec. IV-C study
    (:func:`sipctl.paper.comparison.study` at ``study`` level, or ``"none"``) and write
    ``out_dir/report.md``. The study uses the Fig. 5 runs when they reach its horizon
    (60 s, the default solver and sampling), and runs of its own otherwise. ``yardstick``
    adds the optimum beside the controllers (:func:`sipctl.ocp.yardstick.yardstick` at its
    defaults, in ``workers`` processes: minutes) as the report's last section, with
    ``pareto.png``, ``yardstick.md`` and ``yardstick.json``."""
    if study not in STUDY_LEVELS:
        raise ValueError(f"unknown study level {study!r}; choose from {', '.join(STUDY_LEVELS)}")
    say = progress or (lambda text: logger.info("reproduce: %s", text))
    start = time.perf_counter()
    out = Path(out_dir)
    io.make_folder(out)
    io.make_folder(out / "data")
    io.check_writable(out / "report.md")
    rep = Reproduction(out)
    backend = generated.backend()  # the one-time compile (or the cache's library): no run's wall time
    rep.setup_s = generated.set_up_time()  # here, or earlier in this process (the CLI's checks of q_d)
    say(f"generated code checked, backend {backend} ready in {rep.setup_s:.2f} s")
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
        sc = scenarios()[name]
        what = f"$k = {spec.params.k:g}$, $q_0$ = {plots.math_label(sc.q0_text)}"
        label = catalogue().controller(spec.controller).title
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
    sweeps = equilibria_data(params)
    rep.files.append(figure2(params, out / "fig2.png", data=sweeps))
    say(f"Fig. 3: closed-loop stability map at K_B = {fig3_K_B():g}")
    rep.files.append(figure3(params, None, out / "fig3.png"))
    rep.claims = figure_claims(rep.runs, params, sweeps[1], (fig3_K_B(), ida_pbc_gain(None, "K_V"),
                                                             table1_gains(fig3_K_B()), FIG3_K))
    if study != "none":
        say(f"Sec. IV-C study ({study}): horizons {', '.join(f'{T:g}' for T in comparison.HORIZONS)} s "
            "and the hypotheses (a)-(h)")
        rep.study = comparison.study(_study_runs(rep, dt, integrator, rtol), study, say)
    extra = ""
    if yardstick:
        from sipctl.ocp.yardstick import yardstick as measure

        say("the yardstick: the optimum beside the controllers (minutes)")
        ys = measure(out_dir=out, workers=workers, progress=say)
        rep.files += [out / "yardstick.md", out / "yardstick.json", *ys.figures.values()]
        extra = "\n" + ys.report()
    rep.wall_time_s = time.perf_counter() - start
    rep.files.append(io.write_text(out / "report.md", report(rep, t_final, dt, integrator, rtol) + extra))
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
