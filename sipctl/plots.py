"""Figures in the style of the paper (Agg backend, no display needed).

- :func:`time_plot`: ``theta0`` (green), ``theta1`` (red) and ``tau`` (yellow) against time,
  Fig. 4a / 5a, with a panel for the start transient and the settling time marked;
- :func:`shape_plot`: the backbone at the start (green), the end (blue) and in between
  (grey), Fig. 4d / 5b; the backbone comes from the generated ``sip_backbone``;
- :func:`equilibria_figure` (Fig. 2), :func:`stability_figure` (Fig. 3),
  :func:`grid_figure` (Figs. 4 and 5), :func:`basin_figure`, :func:`gain_map_figure`,
  :func:`robustness_figure`, :func:`animate` (GIF or MP4).

Every file is written atomically (:mod:`sipctl.io`).
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402
from matplotlib.axes import Axes  # noqa: E402
from matplotlib.backends.backend_agg import FigureCanvasAgg  # noqa: E402
from matplotlib.colors import ListedColormap  # noqa: E402
from matplotlib.figure import Figure, SubFigure  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.patches import Patch  # noqa: E402

from sipctl import analysis, generated  # noqa: E402
from sipctl.analysis import StabilityMap  # noqa: E402
from sipctl.equilibrium import Equilibrium  # noqa: E402
from sipctl.io import ANIMATION_SUFFIXES, OutputError, atomic_write, check_writable  # noqa: E402, F401
from sipctl.params import ParameterError, PhysicalParams  # noqa: E402
from sipctl.trajectory import Trajectory  # noqa: E402

THETA0, THETA1, TAU = "tab:green", "tab:red", "goldenrod"  # the paper's colours
TAU_TEXT = "darkgoldenrod"
START, END, BETWEEN = "tab:green", "tab:blue", "0.7"
STABLE, UNSTABLE = "tab:green", "tab:red"
STABLE_FILL, UNSTABLE_FILL = "#cdebd0", "#f6cccc"  # the gain map's regions
TRANSIENT_S = 0.2  # the start transient's panel: the first 0.2 s of a run ...
TRANSIENT_MIN_HORIZON = 5 * TRANSIENT_S  # ... drawn when the run is at least this long


def new_figure(width: float, height: float, layout: str | None = "constrained") -> Figure:
    fig = Figure(figsize=(width, height), dpi=110, layout=layout)
    FigureCanvasAgg(fig)
    return fig


def save(fig: Figure, path: str | Path) -> Path:
    """Write ``fig`` to ``path`` (format from the suffix), atomically."""
    path = check_writable(path)
    fmt = path.suffix.lstrip(".").lower() or "png"
    return atomic_write(path, lambda tmp: fig.savefig(tmp, format=fmt))


def math_label(text: str) -> str:
    """A start or target as the axes write it: ``[pi/4, -pi/4]`` -> ``$[\\pi/4, -\\pi/4]$``,
    ``[2*pi, -6*pi]`` -> ``$[2\\pi, -6\\pi]$``, ``q_sv`` -> ``$q_{sv}$``."""
    if text == "q_sv":
        return r"$q_{sv}$"
    body = re.sub(r"\*?\bpi\b", r"\\pi", text).replace("-", "{-}")
    return f"${body}$"


def backbones(q: np.ndarray, params: PhysicalParams) -> np.ndarray:
    """Backbone points ``(n, 2, 21)`` (x, y in m) of the configurations ``q`` ``(n, 2)``."""
    q = np.atleast_2d(q)
    n = len(q)
    xy = np.array(generated.function("sip_backbone").map(n)(q.T, params.vector()))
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


# --- time plots (Figs. 4a, 5a) -------------------------------------------------------------


def _limits(values: Sequence[np.ndarray], pad: float = 0.06) -> tuple[float, float]:
    """Axis limits around the finite ``values`` and zero."""
    v = np.concatenate([np.ravel(a) for a in values] + [[0.0]])
    v = v[np.isfinite(v)]
    lo, hi = float(v.min()), float(v.max())
    if hi - lo < 1e-12:
        lo, hi = lo - 1.0, hi + 1.0
    d = (hi - lo) * pad
    return lo - d, hi + d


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
    settling time (:attr:`Trajectory.settle_time`) is marked on the whole-run panels, with
    the ``settle_tol`` band around ``q_d``.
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
        if zoom and c == 0:
            sel = t <= TRANSIENT_S + 1e-12
        else:
            sel = slice(None)
        dots = {"marker": ".", "ms": 3} if zoom and c == 0 else {}
        ax_q.plot(t[sel], q[sel, 0], color=THETA0, lw=1.4, **dots)
        ax_q.plot(t[sel], q[sel, 1], color=THETA1, lw=1.4, **dots)
        ax_tau.plot(t[sel], tau[sel], color=TAU, lw=1.3, **dots)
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
                    lo, hi = _limits([data[after]])
                    full_lo, full_hi = _limits([data])
                    if (full_hi - full_lo) > 1.5 * (hi - lo):
                        ax.set_ylim(lo, hi)
                    ax.axvspan(0.0, TRANSIENT_S, color="0.85", lw=0, zorder=0)
            ax_q.set_title(f"0 - {traj.t_end:g} s", fontsize=8)
        for j in range(2):
            ax_q.axhspan(q_d[j] - traj.settle_tol, q_d[j] + traj.settle_tol, color="0.5", alpha=0.25, lw=0)
        if traj.reached:
            for ax in (ax_q, ax_tau):
                ax.axvline(traj.settle_time, color="k", ls=":", lw=1.0)
        ax_q.text(0.98, 0.95, _settle_text(traj), transform=ax_q.transAxes, ha="right", va="top",
                  fontsize=7, color="k" if traj.ok else "red",
                  bbox={"boxstyle": "round,pad=0.2", "fc": "white", "ec": "none", "alpha": 0.85})
    axes[0, 0].set_ylabel(r"$\theta_0$, $\theta_1$ [rad]")
    axes[1, 0].set_ylabel(r"$\tau$ [N m]", color=TAU_TEXT)
    if legend:
        axes[0, 0].legend(_signal_handles(), [r"$\theta_0$", r"$\theta_1$", r"$\tau$"], fontsize=7,
                          loc="best", framealpha=0.85)
    if title:
        where.suptitle(title, fontsize=10)
    return list(axes.ravel())


def _signal_handles() -> list[Line2D]:
    return [Line2D([], [], color=c, lw=1.6) for c in (THETA0, THETA1, TAU)]


# --- shapes (Figs. 4d, 5b) -------------------------------------------------------------------


def _backbone_axes(ax: Axes, length: float, y_low: float = 0.0) -> None:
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
    xy = backbones(traj.q[idx], traj.params)
    for pts in xy[1:-1]:
        ax.plot(pts[0], pts[1], color=BETWEEN, lw=1.0)
    ax.plot(xy[0, 0], xy[0, 1], color=START, lw=2.2)
    ax.plot(xy[-1, 0], xy[-1, 1], color=END, lw=2.2)
    ax.plot(xy[[0, -1], 0, -1], xy[[0, -1], 1, -1], "o", color="k", ms=3)
    _backbone_axes(ax, traj.params.l, float(np.nanmin(xy[:, 1])))
    if legend:
        handles, labels = _shape_handles(traj.t[idx])
        ax.legend(handles, labels, loc="best", fontsize=7, framealpha=0.85)
    if title:
        ax.set_title(title, fontsize=10)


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


# --- Fig. 2: equilibria --------------------------------------------------------------------------


def _scatter_equilibria(axes: Sequence[Axes], data: list[tuple[float, list[Equilibrium]]],
                        xlabel: str) -> None:
    for j, ax in enumerate(axes):
        for stable, color, marker in ((True, STABLE, "o"), (False, UNSTABLE, "x")):
            xs = [v for v, eqs in data for e in eqs if e.stable == stable]
            ys = [e.theta[j] for _, eqs in data for e in eqs if e.stable == stable]
            ax.scatter(xs, ys, s=10, c=color, marker=marker, lw=0.9)
        ax.set_ylabel(rf"$\bar\theta_{j}$ [rad]")
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel(xlabel)


def equilibria_figure(by_tau: list[tuple[float, list[Equilibrium]]], k: float,
                      by_k: list[tuple[float, list[Equilibrium]]], tau: float,
                      box: tuple[float, float]) -> Figure:
    """Fig. 2: equilibria of eq. (2) (a) over ``tau`` at stiffness ``k``, (b) over ``k`` at
    torque ``tau``; stable (positive definite Hessian of the potential) and unstable."""
    fig = new_figure(11, 7.5)
    axes = fig.subplots(2, 2, sharex="col")
    _scatter_equilibria(axes[:, 0], by_tau, r"torque $\bar\tau$ [N m]")
    _scatter_equilibria(axes[:, 1], by_k, "stiffness $k$ [N m]")
    axes[0, 0].set_title(rf"(a) equilibria for $k = {k:g}$", fontsize=10)
    axes[0, 1].set_title(rf"(b) equilibria for $\tau = {tau:g}$", fontsize=10)
    fig.legend([Line2D([], [], color=STABLE, marker="o", ls="none", ms=4),
                Line2D([], [], color=UNSTABLE, marker="x", ls="none", ms=4)],
               ["stable (Hessian of the potential positive definite)", "unstable"],
               loc="outside lower center", ncols=2, fontsize=9, frameon=False)
    fig.suptitle("Fig. 2: equilibria of eq. (2) and their stability "
                 rf"(box $|\theta_0| \leq {box[0] / np.pi:g}\pi$, $|\theta_1| \leq {box[1] / np.pi:g}\pi$)",
                 fontsize=12)
    return fig


# --- Fig. 3 and the gain map -----------------------------------------------------------------


def _boundary_legend(ax: Axes, extra: Sequence[tuple[object, str]] = ()) -> None:
    """The legend of a gain plot, below the axes (never over the data)."""
    handles, labels = ax.get_legend_handles_labels()
    for h, label in extra:
        handles.append(h)
        labels.append(label)
    ax.legend(handles, labels, fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.13), ncols=2,
              frameon=False)


def stability_figure(smap: StabilityMap, marks: Sequence[tuple[float, float, str]] = ()) -> Figure:
    """Fig. 3: sampled ``(k, K_P)`` points, stable (green circles) or unstable (red crosses)
    by the eigenvalues of (23), under the exact boundary ``K_P > kp_min(k)`` (drawn up to its
    asymptote ``k = k_min``)."""
    fig = new_figure(7.5, 6.2)
    ax = fig.add_subplot()
    s = smap.stable
    ax.scatter(smap.k[s], smap.K_P[s], s=22, facecolors="none", edgecolors=STABLE,
               label="stable (eigenvalues of (23))")
    ax.scatter(smap.k[~s], smap.K_P[~s], s=22, c=UNSTABLE, marker="x", lw=1.0, label="unstable")
    ax.plot(smap.k_curve, smap.kp_curve, color="k", lw=1.8, label=r"exact boundary $K_P = K_{P,\min}(k)$")
    ax.axvline(smap.k_min, color="0.3", ls="--", lw=1.0,
               label=rf"asymptote $k_{{\min}} = m g l / 10 = {smap.k_min:.4g}$")
    if smap.k_open_loop <= smap.k.max():
        ax.axvline(smap.k_open_loop, color="tab:blue", ls=":", lw=1.2,
                   label=rf"open loop stable beyond $k = {smap.k_open_loop:.4g}$, eq. (3)")
    span = smap.K_P.max() - min(smap.K_P.min(), 0.0)
    for k, kp, text in marks:
        ax.plot([k], [kp], "*", color="tab:purple", ms=13, mec="white", mew=0.8, zorder=5)
        ax.annotate(text, (k, kp), textcoords="offset points", xytext=(12, 0.0), va="center", fontsize=8,
                    color="tab:purple", zorder=6,
                    bbox={"boxstyle": "round,pad=0.25", "fc": "white", "ec": "tab:purple", "lw": 0.6})
    ax.set_ylim(min(smap.K_P.min(), 0.0) - 0.03 * span, smap.K_P.max() + 0.03 * span)
    ax.set_xlim(smap.k.min() - 0.05, smap.k.max() + 0.05)
    ax.set_xlabel("stiffness $k$ [N m]")
    ax.set_ylabel("$K_P$")
    ax.grid(alpha=0.3)
    _boundary_legend(ax)
    ax.set_title(f"Fig. 3: closed-loop stability of the vertical with IDA-PBC (21), $K_B = {smap.K_B:g}$",
                 fontsize=11)
    return fig


def _cell_edges(v: np.ndarray) -> np.ndarray:
    """Edges of the cells centred on the grid values ``v`` (for images of grid data)."""
    v = np.asarray(v, dtype=float)
    if v.size == 1:
        return np.array([v[0] - 0.5, v[0] + 0.5])
    mid = (v[1:] + v[:-1]) / 2
    return np.concatenate([[2 * v[0] - mid[0]], mid, [2 * v[-1] - mid[-1]]])


def gain_map_figure(gm) -> Figure:
    """``sipctl sweep gains``: the Fig. 3 map from the eigenvalues of (23), one cell per grid
    point (green stable, red unstable), with the exact boundary of the derivation drawn from
    its closed form on a fine ``k`` grid up to the asymptote ``k = m g l / 10``."""
    fig = new_figure(7.5, 6.0)
    ax = fig.add_subplot()
    cmap = ListedColormap([UNSTABLE_FILL, STABLE_FILL])
    ax.pcolormesh(_cell_edges(gm.k), _cell_edges(gm.K_P), gm.stable_linearisation.T.astype(float),
                  cmap=cmap, vmin=0, vmax=1, shading="flat", rasterized=True)
    edges_k, edges_p = _cell_edges(gm.k), _cell_edges(gm.K_P)
    if gm.stable_linearisation.size <= 900:  # a coarse grid: show where the samples are
        K, KP = np.meshgrid(gm.k, gm.K_P, indexing="ij")
        ax.plot(K.ravel(), KP.ravel(), ".", color="0.3", ms=2, alpha=0.6, label="grid points")
    params = PhysicalParams(**gm.meta["params"])
    k_fine = analysis.boundary_k_grid(gm.k_min, float(edges_k[0]), float(edges_k[-1]), 800)
    kp_fine = analysis.kp_min_curve(params, gm.meta["K_B"], gm.meta["K_V"], k_fine)
    ax.plot(k_fine, kp_fine, color="k", lw=1.8, label=r"exact boundary $K_{P,\min}(k)$, closed form")
    if edges_k[0] <= gm.k_min <= edges_k[-1]:
        ax.axvline(gm.k_min, color="0.3", ls="--", lw=1.0,
                   label=rf"asymptote $k_{{\min}} = m g l / 10 = {gm.k_min:.4g}$")
    bad = gm.disagreements()
    if len(bad):
        ax.plot(gm.k[bad[:, 0]], gm.K_P[bad[:, 1]], "kx", ms=6,
                label="eigenvalues disagree with the boundary")
    ax.set_xlim(edges_k[0], edges_k[-1])
    ax.set_ylim(edges_p[0], edges_p[-1])
    ax.set_xlabel("stiffness $k$ [N m]")
    ax.set_ylabel("$K_P$")
    n_stable = int(gm.stable_linearisation.sum())
    n_unstable = gm.stable_linearisation.size - n_stable
    _boundary_legend(ax, [(Patch(fc=STABLE_FILL, ec="none"), f"stable, eigenvalues of (23): {n_stable}"),
                          (Patch(fc=UNSTABLE_FILL, ec="none"), f"unstable: {n_unstable}")])
    nk, npp = gm.stable_linearisation.shape
    ax.set_title(f"Fig. 3 gain map, $K_B = {gm.meta['K_B']:g}$, $K_V = {gm.meta['K_V']:g}$, "
                 f"{nk} x {npp} grid: {len(bad)} disagreements off the boundary", fontsize=10)
    return fig


# --- sweeps ------------------------------------------------------------------------------------


def _paper_starts(params: PhysicalParams) -> list[tuple[tuple[float, float], str, str]]:
    """Table I's starts for ``params``: ``[pi/4, -pi/4]``, ``q_sv`` (if it exists) and
    ``[2 pi, -6 pi]``, with a marker for each."""
    from sipctl.presets import q_sv

    out = [((math.pi / 4, -math.pi / 4), r"Table I start $[\pi/4, {-}\pi/4]$", "o")]
    try:
        sv = q_sv(params)
        out.append((sv, rf"Table I start $q_{{sv}} = [{sv[0]:.3f}, {sv[1]:.3f}]$", "^"))
    except ParameterError:  # no side equilibrium at this k
        pass
    out.append(((2 * math.pi, -6 * math.pi), r"Table I start $[2\pi, {-}6\pi]$", "s"))
    return out


def _gains_text(name: str, gains: Sequence[float]) -> str:
    from sipctl.controllers import controller

    c = controller(name, tuple(gains))
    named = ", ".join(f"${n}$ = {v:g}" if "_" in n else f"{n} = {v:g}" for n, v in c.gains.to_dict().items())
    return _controller_label(c.name) + (f" ({named})" if named else "")


def basin_figure(res) -> Figure:
    """Basin of attraction (``sipctl sweep basin``), one cell per start at rest: coloured by
    the settling time (:mod:`sipctl.metrics`) where the run settled at ``q_d``; grey where it
    completed without settling by ``t_final``; black where it diverged or the integrator
    failed; white where it has not run (an interrupted sweep). Table I's starts are marked
    where they fall inside the grid."""
    fig = new_figure(7.8, 6.4)
    ax = fig.add_subplot()
    e0, e1 = _cell_edges(res.th0), _cell_edges(res.th1)
    status = np.asarray(res.status)
    settled = res.done & res.reached
    t = np.where(settled, res.time_to_reach, np.nan)
    kind = np.full(status.shape, np.nan)
    kind[(status == 1) & ~res.reached] = 0  # completed, never settled
    kind[status >= 2] = 1  # diverged or failed
    ax.pcolormesh(e0, e1, kind.T, cmap=ListedColormap(["0.78", "black"]), vmin=0, vmax=1, shading="flat",
                  rasterized=True)
    im = ax.pcolormesh(e0, e1, t.T, cmap="viridis", shading="flat", rasterized=True)
    meta = res.meta
    fig.colorbar(im, ax=ax, label=rf"settling time [s] ($|q - q_d| \leq {meta['tol']:g}$ rad to the end)")
    params = PhysicalParams(**meta["params"])
    extra = []
    for q0, label, marker in _paper_starts(params):
        if e0[0] <= q0[0] <= e0[-1] and e1[0] <= q0[1] <= e1[-1]:
            ax.plot([q0[0]], [q0[1]], marker, ms=9, mfc="white", mec="black", mew=1.2, ls="none", label=label)
    n_not, n_bad, n_pending = int(np.sum(kind == 0)), int(np.sum(kind == 1)), int(np.sum(status == 0))
    extra.append((Patch(fc="0.78", ec="0.5"), f"not settled by {meta['t_final']:g} s ({n_not})"))
    extra.append((Patch(fc="black"), f"diverged or failed ({n_bad})"))
    if n_pending:
        extra.append((Patch(fc="white", ec="0.5"), f"not run yet ({n_pending})"))
    ax.set_xlim(e0[0], e0[-1])
    ax.set_ylim(e1[0], e1[-1])
    ax.set_xlabel(r"start $\theta_0$ [rad]")
    ax.set_ylabel(r"start $\theta_1$ [rad]")
    _boundary_legend(ax, extra)
    done = int(res.done.sum())
    frac = float(res.reached[res.done].mean()) if done else 0.0
    who = _gains_text(meta["controller"], meta["gains"])
    ax.set_title(f"Basin of attraction of $q_d$ = {_pair(meta['q_d'])}: {who}, $k = {params.k:g}$\n"
                 f"{100 * frac:.1f} % of {done} starts settle within {meta['tol']:g} rad "
                 f"by {meta['t_final']:g} s", fontsize=9)
    return fig


def _controller_label(name: str) -> str:
    return {"ida_pbc": "IDA-PBC", "pd": "PD", "fl": "FL", "none": "no control",
            "state_feedback": "state feedback"}.get(name, name)


def _pair(v: Sequence[float]) -> str:
    return f"[{float(v[0]):.3g}, {float(v[1]):.3g}]"


def robustness_figure(res) -> Figure:
    """``sipctl sweep robustness``: distributions of RMSE and cost over mismatched plants."""
    fig = new_figure(10, 3.6)
    axes = fig.subplots(1, 3)
    d = res.status > 0
    for ax, data, label in ((axes[0], res.rmse[d, 0], r"RMSE $\theta_0$ [rad]"),
                            (axes[1], res.rmse[d, 1], r"RMSE $\theta_1$ [rad]"),
                            (axes[2], res.cost[d], r"cost $|\int \tau\, dt|$ [N m s]")):
        ax.hist(data[np.isfinite(data)], bins=20, color="tab:blue", alpha=0.8)
        ax.set_xlabel(label)
    axes[0].set_ylabel("plants")
    meta = res.meta
    rate = float(res.success[d].mean()) if d.any() else 0.0
    fig.suptitle(f"Robustness, {_gains_text(meta['controller'], meta['gains'])}: m, D, k, beta within "
                 f"+-{100 * meta['spread']:g}%, "
                 f"{int(d.sum())} plants, success {100 * rate:.1f}%", fontsize=10)
    return fig


# --- animation -----------------------------------------------------------------------------------


def ffmpeg_available() -> bool:
    """Is matplotlib's ffmpeg (``animation.ffmpeg_path``, default ``ffmpeg`` on the PATH) there?"""
    from matplotlib.animation import FFMpegWriter

    return bool(FFMpegWriter.isAvailable())


def check_animation_path(path: str | Path) -> Path:
    """``path`` if an animation can be written there (before anything runs): ``.gif``
    (Pillow) or ``.mp4`` (ffmpeg, which must be installed); :class:`OutputError` otherwise."""
    path = check_writable(path, ANIMATION_SUFFIXES)
    if path.suffix.lower() == ".mp4" and not ffmpeg_available():
        raise OutputError(f"cannot write {path}: MP4 needs ffmpeg, which is not on the PATH; "
                          "install ffmpeg or name the file .gif")
    return path


def animate(traj: Trajectory, path: str | Path, fps: int = 20, max_frames: int = 200,
            max_hold: int = 4) -> Path:
    """The backbone over time as a GIF (Pillow) or MP4 (matplotlib's ``FFMpegWriter``), by
    ``path``'s suffix, written atomically.

    Frames are paced by simulated time warped towards motion (:func:`motion_samples`): a
    fast start transient gets frames in proportion to how far the backbone moves, so it
    plays in slow motion and the slow approach to ``q_d`` faster. Each frame shows its time,
    its playback speed against real time, and where it is on a time line of the run. A sample
    is held for at most ``max_hold`` frames (the slowest motion is ``1 / max_hold`` of a
    sample step per frame; a finer ``dt`` gives a smoother transient). The axes
    are drawn once; each frame redraws only what moves onto that background (Agg blitting).
    """
    path = check_animation_path(path)
    idx = motion_samples(traj.t, traj.q, max_frames, distinct=False)  # a sample held = slow motion
    first = np.concatenate([[True], idx[1:] != idx[:-1]])
    run_start = np.maximum.accumulate(np.where(first, np.arange(len(idx)), 0))
    idx = idx[np.arange(len(idx)) - run_start < max_hold]
    t = traj.t[idx]
    xy = backbones(traj.q[idx], traj.params)
    w = 2  # playback speed, simulated s per shown s, averaged over 2 w frames
    ahead, behind = np.minimum(np.arange(len(t)) + w, len(t) - 1), np.maximum(np.arange(len(t)) - w, 0)
    speed = (t[ahead] - t[behind]) / np.maximum(ahead - behind, 1) * fps
    dpi, length = 80, traj.params.l
    y_low = min(0.0, float(np.nanmin(xy[:, 1]))) - 0.05 * length
    aw = 3.65  # axes width [in]; the height follows the equal aspect of the backbone box
    ah = aw * (1.05 * length - y_low) / (2.1 * length)
    top, below = 0.35, 1.05
    height = math.ceil((top + ah + below) * dpi / 2) * 2 / dpi  # even pixels, as H.264 needs
    fig = new_figure(4.5, height, layout=None)
    fig.set_dpi(dpi)
    ax = fig.add_axes((0.65 / 4.5, below / height, aw / 4.5, ah / height))
    _backbone_axes(ax, length, y_low + 0.05 * length)
    ax.plot(xy[0, 0], xy[0, 1], color=START, lw=1.0, alpha=0.6)
    ax.set_title(f"SIP backbone, {_controller_label(traj.controller.name)}, $k = {traj.params.k:g}$",
                 fontsize=10)
    (line,) = ax.plot([], [], color=END, lw=2.5, animated=True)
    (tip,) = ax.plot([], [], "o", color="k", ms=3, animated=True)
    clock = ax.text(0.03, 0.95, "", transform=ax.transAxes, fontsize=9, va="top", family="monospace",
                    animated=True)
    # the whole run as a time line, filled up to this frame's time
    timeline = fig.add_axes((0.65 / 4.5, 0.28 / height, aw / 4.5, 0.1 / height))
    timeline.set_xlim(traj.t[0], traj.t[-1])
    timeline.set_ylim(0, 1)
    timeline.set_yticks([])
    timeline.tick_params(axis="x", labelsize=7, pad=1, length=2)
    (done,) = timeline.plot([], [], color=END, lw=6, solid_capstyle="butt", animated=True)
    canvas = fig.canvas
    canvas.draw()
    background = canvas.copy_from_bbox(fig.bbox)
    frames = []
    for i in range(len(idx)):
        canvas.restore_region(background)
        line.set_data(xy[i, 0], xy[i, 1])
        tip.set_data([xy[i, 0, -1]], [xy[i, 1, -1]])
        clock.set_text(f"t = {t[i]:7.3f} s\n{_speed_text(speed[i])}")
        done.set_data([traj.t[0], t[i]], [0.5, 0.5])
        for artist in (line, tip, clock):
            ax.draw_artist(artist)
        timeline.draw_artist(done)
        frames.append(np.asarray(canvas.buffer_rgba()).copy())

    if path.suffix.lower() == ".mp4":
        def write(tmp: Path) -> None:
            writer = _FramesToFFMpeg(fps=fps)
            with writer.saving(fig, str(tmp), dpi=fig.dpi):
                for frame in frames:
                    writer.write_frame(frame)
    else:
        def write(tmp: Path) -> None:
            from PIL import Image

            images = [Image.fromarray(f[..., :3]).quantize(colors=128, method=Image.Quantize.FASTOCTREE)
                      for f in frames]
            images[0].save(tmp, format="GIF", save_all=True, append_images=images[1:],
                           duration=int(round(1000 / fps)), loop=0)

    return atomic_write(path, write)


def _frames_writer_class():
    from matplotlib.animation import FFMpegWriter

    class FramesToFFMpeg(FFMpegWriter):
        """matplotlib's ``FFMpegWriter`` fed with frames already rendered (RGBA arrays of the
        figure's size), as its own ``grab_frame`` feeds the pipe after a full redraw."""

        def write_frame(self, rgba: np.ndarray) -> None:
            self._proc.stdin.write(np.ascontiguousarray(rgba).tobytes())

    return FramesToFFMpeg


def _FramesToFFMpeg(fps: int):  # noqa: N802 - a class made on first use (matplotlib.animation is heavy)
    return _frames_writer_class()(fps=fps)


def _speed_text(speed: float) -> str:
    if speed < 0.95:
        return f"slow motion x{speed:.2g}"
    if speed > 1.05:
        return f"fast forward x{speed:.2g}"
    return "real time"
