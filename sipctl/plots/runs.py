"""One run as the paper draws it: ``theta0`` (green), ``theta1`` (red) and ``tau`` (yellow)
against time (Figs. 4a, 5a, with a panel for the start transient and the settling time
marked), the backbone over time (Figs. 4d, 5b; from the generated ``sip_backbone``), and the
grids of Figs. 4 and 5."""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure, SubFigure
from matplotlib.lines import Line2D

from sipctl.model.catalogue import ModelInfo, model
from sipctl.params import PhysicalParams
from sipctl.plots.common import (
    BETWEEN,
    END,
    START,
    TAU,
    TAU_TEXT,
    THETA0,
    THETA1,
    limits,
    new_figure,
    wrapped,
)
from sipctl.simulation.contract import TRANSIENT_DT, TRANSIENT_S

if TYPE_CHECKING:
    from sipctl.simulation.trajectory import Trajectory

TRANSIENT_MIN_HORIZON = 5 * TRANSIENT_S  # the start transient's panel: drawn when the run is this long


ANGLES = (THETA0, THETA1, "tab:purple")  # a colour per angle: the paper's two, then a member's third


def backbones(q: np.ndarray, params: PhysicalParams, info: ModelInfo | None = None) -> np.ndarray:
    """Backbone points ``(n, 2, 21)`` (x, y in m) of the configurations ``q`` ``(n, n_q)`` of the
    model ``info`` (default the paper's), from its generated ``sip_backbone``."""
    q = np.atleast_2d(q)
    n = len(q)
    xy = np.array((info or model()).function("backbone").map(n)(q.T, params.vector()))
    return xy.reshape(2, n, -1).transpose(1, 0, 2)


def motion_samples(t: np.ndarray, q: np.ndarray, n: int, time_share: float = 0.3,
                   distinct: bool = True) -> np.ndarray:
    """``n`` sample indices, first and last included, spaced evenly in a warped clock
    ``s(t) = time_share t / T + (1 - time_share) L(t) / L(T)``, where ``L`` is the path length
    of ``q``: fast motion (the start transient) gets frames in proportion to how far the
    configuration moves, slow motion still gets ``time_share`` of them. With ``distinct``,
    repeats are dropped (fewer than ``n``); without, a sample that the warped clock would
    split is repeated (an animation holds it: slow motion)."""
    m = len(t)
    if distinct and m <= n:
        return np.arange(m)
    path = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(q, axis=0), axis=1))])
    span = t[-1] - t[0]
    s = time_share * (t - t[0]) / span if span > 0 else np.zeros(m)
    if path[-1] > 0:
        s = s + (1 - time_share) * path / path[-1]
    s = s / s[-1] if s[-1] > 0 else np.linspace(0.0, 1.0, m)
    idx = np.searchsorted(s, np.linspace(0.0, 1.0, n), side="left").clip(0, m - 1)
    idx[0], idx[-1] = 0, m - 1
    return np.unique(idx) if distinct else idx


def _settle_text(traj: Trajectory) -> str:
    if not traj.ok:
        return f"{traj.status} at t = {traj.t_end:.3g} s"
    if traj.reached:
        return rf"settled at $t = {traj.settle_time:.3g}$ s ($|q - q_d| \leq {traj.settle_tol:g}$ rad)"
    return rf"not settled ($|q - q_d| \leq {traj.settle_tol:g}$ rad) by $t = {traj.t_end:g}$ s"


def time_plot(traj: Trajectory, where: Figure | SubFigure, title: str = "",
              legend: bool = True) -> list[Axes]:
    """``theta0``, ``theta1`` [rad] (top) and ``tau`` [N m] (bottom) against time, drawn into
    ``where`` (a figure or a subfigure); returns the axes.

    A run longer than :data:`TRANSIENT_MIN_HORIZON` gets two columns: the first
    :data:`TRANSIENT_S` at full scale (the start transient: ``tau`` near 690 N m and ``theta1``
    near 27 rad within 0.05 s for Table I test 2) and the whole run, scaled to what follows
    the transient (the transient's extremes run off that panel; its window is shaded). The
    transient's panel draws :attr:`Trajectory.transient`, the same integration sampled every
    :data:`~sipctl.simulation.contract.TRANSIENT_DT` (0.5 ms: Table I test 2 rings at 25 Hz, which
    the default 0.01 s output grid draws with four points a period), where the run has it (a run
    loaded from a file has only its samples, drawn as dots). The
    settling time (:attr:`Trajectory.settle_time`) is marked on the whole-run panels, with
    the ``settle_tol`` band around ``q_d``; a limited actuator's ``+-tau_max``, dashed.
    """
    t, q, tau = traj.t, traj.q, traj.tau
    zoom = len(t) > 2 and traj.t_end >= TRANSIENT_MIN_HORIZON
    cols = 2 if zoom else 1
    axes = where.subplots(2, cols, sharex="col", squeeze=False,
                          gridspec_kw={"height_ratios": [1.6, 1.0],
                                       **({"width_ratios": [1.0, 2.4]} if zoom else {})})
    q_d = np.asarray(traj.q_d, dtype=float)
    for c in range(cols):
        ax_q, ax_tau = axes[0, c], axes[1, c]
        tc, qc, tauc, dots = t, q, tau, {}
        if zoom and c == 0:
            tc, qc, tauc, dots = transient_samples(traj)
        for j in range(qc.shape[1]):  # theta0 (green), theta1 (red), and a member's others
            ax_q.plot(tc, qc[:, j], color=ANGLES[j % len(ANGLES)], lw=1.4, **dots)
        ax_tau.plot(tc, tauc, color=TAU, lw=1.3, **dots)
        if traj.params.tau_max is not None:  # the actuator's limit, which tau (applied) never passes
            for sign in (1, -1):
                ax_tau.axhline(sign * traj.params.tau_max, color=TAU_TEXT, ls="--", lw=0.8)
        for ax in (ax_q, ax_tau):
            ax.axhline(0.0, color="0.6", lw=0.6)
            ax.grid(alpha=0.3)
        ax_tau.set_xlabel("$t$ [s]")
        if zoom and c == 0:
            ax_q.set_xlim(0.0, TRANSIENT_S)
            ax_q.set_title(f"first {TRANSIENT_S:g} s", fontsize=8)
            continue
        # The whole run, scaled to what follows the transient when the transient is larger.
        ax_q.set_xlim(t[0], t[-1])
        if zoom:
            after = t > TRANSIENT_S
            if after.sum() > 1:
                for ax, data in ((ax_q, q), (ax_tau, tau)):
                    lo, hi = limits([data[after]])
                    full_lo, full_hi = limits([data])
                    if (full_hi - full_lo) > 1.5 * (hi - lo):
                        ax.set_ylim(lo, hi)
                    ax.axvspan(0.0, TRANSIENT_S, color="0.85", lw=0, zorder=0)
            ax_q.set_title(f"0 - {traj.t_end:g} s", fontsize=8)
        for j in range(len(q_d)):
            ax_q.axhspan(q_d[j] - traj.settle_tol, q_d[j] + traj.settle_tol, color="0.5", alpha=0.25, lw=0)
        if traj.reached:
            for ax in (ax_q, ax_tau):
                ax.axvline(traj.settle_time, color="k", ls=":", lw=1.0)
        ax_q.text(0.98, 0.95, _settle_text(traj), transform=ax_q.transAxes, ha="right", va="top",
                  fontsize=7, color="k" if traj.ok else "red",
                  bbox={"boxstyle": "round,pad=0.2", "fc": "white", "ec": "none", "alpha": 0.85})
    angles = [rf"$\theta_{j}$" for j in range(q.shape[1])]
    axes[0, 0].set_ylabel(f"{', '.join(angles)} [rad]")
    axes[1, 0].set_ylabel(r"$\tau$ [N m]", color=TAU_TEXT)
    if legend:
        handles, labels = _signal_handles(q.shape[1]), [*angles, r"$\tau$ (applied)"]
        if traj.params.tau_max is not None:
            handles.append(Line2D([], [], color=TAU_TEXT, ls="--", lw=0.8))
            labels.append(rf"$\pm\tau_{{max}} = \pm{traj.params.tau_max:g}$ N m")
        axes[0, 0].legend(handles, labels, fontsize=7, loc="best", framealpha=0.85)
    if title:
        where.suptitle(wrapped(title, _inches(where), 10), fontsize=10)
    return list(axes.ravel())


def transient_samples(traj: Trajectory) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict]:
    """``(t, q, tau, style)`` of the first :data:`TRANSIENT_S` of ``traj`` for its transient panel:
    the fine samples of :attr:`Trajectory.transient` where the run has them (its output grid
    otherwise, then drawn with a dot at each sample, so that a coarse grid shows as one)."""
    fine = traj.transient
    if fine is not None and len(fine.t) > 1:
        return fine.t, fine.q, fine.tau, {}
    sel = traj.t <= TRANSIENT_S + 1e-12
    dots = {"marker": ".", "ms": 3} if np.any(np.diff(traj.t[sel]) > 2 * TRANSIENT_DT) else {}
    return traj.t[sel], traj.q[sel], traj.tau[sel], dots


def _inches(where: Figure | SubFigure) -> float:
    """The width of a figure or subfigure [in]."""
    return where.bbox.width / where.get_figure(root=True).dpi


def _signal_handles(n_q: int = 2) -> list[Line2D]:
    return [Line2D([], [], color=c, lw=1.6) for c in (*(ANGLES[j % len(ANGLES)] for j in range(n_q)), TAU)]


def backbone_axes(ax: Axes, length: float, y_low: float = 0.0) -> None:
    """Equal axes in metres around a backbone of ``length``, the ground drawn at ``y = 0``;
    below it only as far as ``y_low`` (the lowest point drawn)."""
    lim = 1.05 * length
    ax.plot([-lim, lim], [0, 0], color="k", lw=0.8)
    ax.set_xlim(-lim, lim)
    ax.set_ylim(min(0.0, y_low) - 0.05 * length, lim)
    ax.set_aspect("equal")
    ax.set_xlabel("$x$ [m]")
    ax.set_ylabel("$y$ [m]")
    ax.grid(alpha=0.3)


def shape_plot(traj: Trajectory, ax: Axes, title: str = "", n_between: int = 12, legend: bool = True) -> None:
    """The backbone at the start, the end and ``n_between`` times in between (Fig. 4d), the
    times spread by how far the configuration moves (:func:`motion_samples`), so that a
    fast start is not drawn as one line."""
    idx = motion_samples(traj.t, traj.q, n_between + 2)
    xy = backbones(traj.q[idx], traj.params, traj.model_info)
    for pts in xy[1:-1]:
        ax.plot(pts[0], pts[1], color=BETWEEN, lw=1.0)
    ax.plot(xy[0, 0], xy[0, 1], color=START, lw=2.2)
    ax.plot(xy[-1, 0], xy[-1, 1], color=END, lw=2.2)
    ax.plot(xy[[0, -1], 0, -1], xy[[0, -1], 1, -1], "o", color="k", ms=3)
    backbone_axes(ax, traj.params.l, float(np.nanmin(xy[:, 1])))
    if legend:
        handles, labels = _shape_handles(traj.t[idx])
        ax.legend(handles, labels, loc="best", fontsize=7, framealpha=0.85)
    if title:
        ax.set_title(wrapped(title, 0.92 * _inches(ax.get_figure(root=False)), 10), fontsize=10)


def _shape_handles(times: np.ndarray) -> tuple[list[Line2D], list[str]]:
    handles = [Line2D([], [], color=START, lw=2.2), Line2D([], [], color=BETWEEN, lw=1.0),
               Line2D([], [], color=END, lw=2.2)]
    between = f"in between, $t$ = {times[1]:.2g} ... {times[-2]:.3g} s" if len(times) > 2 else "in between"
    return handles, [f"start, $t$ = {times[0]:g} s", between, f"end, $t$ = {times[-1]:g} s"]


def trajectory_figure(traj: Trajectory, kind: str, title: str = "") -> Figure:
    """One run: ``kind`` ``"time"`` (Fig. 4a style) or ``"shape"`` (Fig. 4d style)."""
    if kind == "time":
        fig = new_figure(7.6, 4.6)
        time_plot(traj, fig, title)
        return fig
    fig = new_figure(5.0, 4.2)
    shape_plot(traj, fig.add_subplot(), title)
    return fig


def grid_figure(runs: Sequence[tuple[Trajectory, str, str]], rows: Sequence[Sequence[int]],
                suptitle: str) -> Figure:
    """Figs. 4 and 5: ``rows`` is a list of rows of run indices, each row drawn twice (time
    plots, then shapes); ``runs`` holds ``(trajectory, time title, shape title)``. One legend
    for the whole figure."""
    ncols = max(len(r) for r in rows)
    shape_h = 2.9
    fig = new_figure(5.4 * ncols, (4.4 + shape_h) * len(rows) + 0.5)
    cells = fig.subfigures(2 * len(rows), ncols, squeeze=False,
                           height_ratios=[h for _ in rows for h in (4.4, shape_h)])
    for r, row in enumerate(rows):
        for c, i in enumerate(row):
            traj, t_title, s_title = runs[i]
            time_plot(traj, cells[2 * r, c], t_title, legend=False)
            shape_plot(traj, cells[2 * r + 1, c].subplots(), s_title, legend=False)
    shape_lines, shape_labels = _shape_handles(np.array([0.0, 1.0, 2.0]))
    fig.legend([*_signal_handles(), *shape_lines],
               [r"$\theta_0$", r"$\theta_1$", r"$\tau$", "shape at the start",
                "in between (spaced by motion)", "at the end"],
               loc="outside lower center", ncols=6, fontsize=9, frameon=False)
    fig.suptitle(suptitle, fontsize=12)
    return fig
