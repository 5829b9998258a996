"""Several runs in one figure, as Fig. 5 sets PD and FL beside IDA-PBC: ``theta0``,
``theta1`` and ``tau`` of each run overlaid (a colour per run), the first 0.2 s at full scale
beside the whole runs, and the table of their figures of merit (Sec. IV-C) below."""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

from matplotlib.figure import Figure

from sipctl.plots.common import gains_text, limits, new_figure, wrapped
from sipctl.plots.runs import TRANSIENT_MIN_HORIZON, TRANSIENT_S, transient_samples

if TYPE_CHECKING:
    from sipctl.comparison import Comparison

STYLES = ("-", "--", "-.", ":")  # after ten colours, the next line style


def _cell(v, fmt: str = "{:.4g}") -> str:
    return "-" if v is None else fmt.format(v)


HEADER = ("run", "controller", "k", "settled [s]", "rmse th0 [rad]", "rmse th1 [rad]", "cost [N m s]",
          "effort [N^2 m^2 s]", "peak |tau| [N m]", "status")  # cost: |int tau dt|
MATH_HEADER = ("run", "controller", "$k$", "settled at [s]", r"RMSE $\theta_0$ [rad]",
               r"RMSE $\theta_1$ [rad]",
               r"$|\int \tau\, dt|$ [N m s]", r"$\int \tau^2 dt$ [N$^2$ m$^2$ s]", r"peak $|\tau|$ [N m]",
               "status")  # as drawn


def table_rows(comparison: Comparison) -> list[list[str]]:
    """The figures of merit of each run as text, a column each of :data:`HEADER`: the figure's
    table and what ``sipctl compare`` prints."""
    rows = []
    for row in comparison.rows():
        rows.append([row["label"], row["controller"], f"{row['k']:g}",
                     _cell(row["settle_time_s"]) if row["reached"] else f"not by {row['t_end']:g}",
                     _cell(row["rmse"][0]), _cell(row["rmse"][1]), _cell(row["control_cost"]),
                     _cell(row["effort"]), _cell(row["peak_torque"]), row["status"]])
    return rows


def compare_figure(comparison: Comparison) -> Figure:
    """The runs of ``comparison`` overlaid (Fig. 5 style): ``theta0``, ``theta1`` [rad] and
    ``tau`` [N m] against time, one colour per run; when the runs are longer than
    :data:`~sipctl.plots.runs.TRANSIENT_MIN_HORIZON`, a column for the first
    :data:`~sipctl.plots.runs.TRANSIENT_S` (from the runs' fine samples where they have them,
    :func:`~sipctl.plots.runs.transient_samples`) beside the whole runs, scaled to what follows
    the transient; each settling time dotted in its run's colour; the figures of merit in a
    table below."""
    runs, labels = comparison.runs, comparison.labels
    zoom = all(len(t.t) > 2 for t in runs) and max(t.t_end for t in runs) >= TRANSIENT_MIN_HORIZON
    rows = table_rows(comparison)
    table_h = 0.35 + 0.24 * (len(runs) + 1)
    fig = new_figure(12.0, 7.4 + table_h)
    top, bottom = fig.subfigures(2, 1, height_ratios=[7.2, table_h])
    axes = top.subplots(3, 2 if zoom else 1, sharex="col", squeeze=False,
                        gridspec_kw={"width_ratios": [1.0, 2.6]} if zoom else {})
    colours = [f"C{i % 10}" for i in range(len(runs))]
    styles = [STYLES[(i // 10) % len(STYLES)] for i in range(len(runs))]
    names = (r"$\theta_0$ [rad]", r"$\theta_1$ [rad]", r"$\tau$ [N m]")
    for c in range(axes.shape[1]):
        transient = zoom and c == 0
        for traj, colour, ls in zip(runs, colours, styles, strict=True):
            if transient:
                t, q, tau, dots = transient_samples(traj)
            else:
                t, q, tau, dots = traj.t, traj.q, traj.tau, {}
            for ax, y in zip(axes[:, c], (q[:, 0], q[:, 1], tau), strict=True):
                ax.plot(t, y, color=colour, ls=ls, lw=1.3, **dots)
            if not transient and traj.reached:
                for ax in axes[:2, c]:
                    ax.axvline(traj.settle_time, color=colour, ls=":", lw=1.0)
        for ax, name in zip(axes[:, c], names, strict=True):
            ax.axhline(0.0, color="0.6", lw=0.6)
            ax.grid(alpha=0.3)
            if c == 0:
                ax.set_ylabel(name)
        axes[-1, c].set_xlabel("$t$ [s]")
        if transient:
            axes[0, c].set_xlim(0.0, TRANSIENT_S)
            axes[0, c].set_title(f"first {TRANSIENT_S:g} s", fontsize=9)
            continue
        t_end = max(t.t_end for t in runs)
        axes[0, c].set_xlim(0.0, t_end)
        axes[0, c].set_title(f"0 - {t_end:g} s (settling times dotted)", fontsize=9)
        if zoom:  # the whole runs at the scale of what follows the transient
            for j, ax in enumerate(axes[:, c]):
                data = [(t.q[:, j] if j < 2 else t.tau) for t in runs]
                after = [d[t.t > TRANSIENT_S] for d, t in zip(data, runs, strict=True)]
                lo, hi = limits([a for a in after if a.size])
                full_lo, full_hi = limits(data)
                if (full_hi - full_lo) > 1.5 * (hi - lo):
                    ax.set_ylim(lo, hi)
                ax.axvspan(0.0, TRANSIENT_S, color="0.85", lw=0, zorder=0)
    from matplotlib.lines import Line2D

    handles = [Line2D([], [], color=c, ls=ls, lw=1.6) for c, ls in zip(colours, styles, strict=True)]
    top.legend(handles, [wrapped(f"{label}: {gains_text(t.controller)}, $k = {t.params.k:g}$", 5.5, 8)
                         for label, t in zip(labels, runs, strict=True)],
               loc="outside upper center", ncols=min(3, len(runs)), fontsize=8, frameon=False)
    ax = bottom.add_subplot()
    ax.axis("off")
    table = ax.table(cellText=rows, colLabels=MATH_HEADER, loc="center", cellLoc="center")
    table.auto_set_font_size(False)
    table.set_fontsize(8)
    table.auto_set_column_width(list(range(len(MATH_HEADER))))
    for i, colour in enumerate(colours, start=1):
        table[i, 0].get_text().set_color(colour)
        table[i, 0].get_text().set_fontweight("bold")
    fig.suptitle(f"{len(runs)} runs compared (Fig. 5 style)", fontsize=11)
    return fig


def compare(runs: Sequence, t_final: float | str | None = None) -> Figure:
    """The comparison figure of ``runs`` (trajectories, run files or specs
    ``SCENARIO[:CONTROLLER]``, :func:`sipctl.comparison.compare`), as ``sipctl compare RUN ...
    --plot FILE`` draws it."""
    from sipctl.comparison import compare as gather

    return compare_figure(gather(runs, t_final))
