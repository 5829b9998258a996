"""Figures in the style of the paper (Agg backend, no display needed).

- :func:`time_plot`: ``theta0`` (green), ``theta1`` (red) and ``tau`` (yellow) against time,
  Fig. 4a / 5a;
- :func:`shape_plot`: the backbone at the start (green), the end (blue) and in between
  (grey), Fig. 4d / 5b; the backbone comes from the generated ``sip_backbone``;
- :func:`equilibria_figure` (Fig. 2), :func:`stability_figure` (Fig. 3),
  :func:`grid_figure` (Figs. 4 and 5), :func:`animate`.

Every file is written atomically (:mod:`sipctl.io`).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402
from matplotlib.axes import Axes  # noqa: E402
from matplotlib.backends.backend_agg import FigureCanvasAgg  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402

from sipctl import generated  # noqa: E402
from sipctl.analysis import StabilityMap  # noqa: E402
from sipctl.equilibrium import Equilibrium  # noqa: E402
from sipctl.io import atomic_write, check_writable  # noqa: E402
from sipctl.params import PhysicalParams  # noqa: E402
from sipctl.trajectory import Trajectory  # noqa: E402

THETA0, THETA1, TAU = "tab:green", "tab:red", "goldenrod"  # the paper's colours
START, END, BETWEEN = "tab:green", "tab:blue", "0.7"
STABLE, UNSTABLE = "tab:green", "tab:red"


def new_figure(width: float, height: float, layout: str | None = "constrained") -> Figure:
    fig = Figure(figsize=(width, height), dpi=110, layout=layout)
    FigureCanvasAgg(fig)
    return fig


def save(fig: Figure, path: str | Path) -> Path:
    """Write ``fig`` to ``path`` (format from the suffix), atomically."""
    path = check_writable(path)
    fmt = path.suffix.lstrip(".").lower() or "png"
    return atomic_write(path, lambda tmp: fig.savefig(tmp, format=fmt))


def backbones(q: np.ndarray, params: PhysicalParams) -> np.ndarray:
    """Backbone points ``(n, 2, 21)`` (x, y in m) of the configurations ``q`` ``(n, 2)``."""
    q = np.atleast_2d(q)
    n = len(q)
    xy = np.array(generated.function("sip_backbone").map(n)(q.T, params.vector()))
    return xy.reshape(2, n, -1).transpose(1, 0, 2)


def _align_zero(ax: Axes, ax2: Axes, tau: np.ndarray) -> None:
    """Put ``tau = 0`` on the right axis level with ``theta = 0`` on the left one."""
    a0, a1 = ax.get_ylim()
    a0, a1 = min(a0, -1e-3 * a1), max(a1, -1e-3 * a0)
    ax.set_ylim(a0, a1)
    t = tau[np.isfinite(tau)]
    lo, hi = (min(float(t.min()), 0.0), max(float(t.max()), 0.0)) if t.size else (-1.0, 1.0)
    frac = -a0 / (a1 - a0)  # where zero sits on the left axis, from the bottom
    scale = max(-lo / frac if frac > 0 else 0.0, hi / (1 - frac) if frac < 1 else 0.0, 1e-9) * 1.05
    ax2.set_ylim(-frac * scale, (1 - frac) * scale)


def time_plot(traj: Trajectory, ax: Axes, title: str = "") -> None:
    """``theta0``, ``theta1`` (rad, left axis) and ``tau`` (N m, right axis) against time."""
    ax.plot(traj.t, traj.x[:, 0], color=THETA0, lw=1.6, label=r"$\theta_0$")
    ax.plot(traj.t, traj.x[:, 1], color=THETA1, lw=1.6, label=r"$\theta_1$")
    ax.axhline(0.0, color="0.6", lw=0.6)
    ax.set_xlabel("time $t$ [s]")
    ax.set_ylabel(r"$\theta_0$, $\theta_1$ [rad]")
    ax.grid(alpha=0.3)
    ax2 = ax.twinx()
    ax2.plot(traj.t, traj.tau, color=TAU, lw=1.3, label=r"$\tau$")
    ax2.set_ylabel(r"torque $\tau$ [N m]", color="darkgoldenrod")
    ax2.tick_params(axis="y", colors="darkgoldenrod")
    _align_zero(ax, ax2, traj.tau)
    handles = [Line2D([], [], color=c, lw=1.6) for c in (THETA0, THETA1, TAU)]
    ax.legend(handles, [r"$\theta_0$", r"$\theta_1$", r"$\tau$"], loc="best", fontsize=8, framealpha=0.8)
    if title:
        ax.set_title(title, fontsize=10)
    if not traj.ok:
        ax.text(0.02, 0.02, traj.status, transform=ax.transAxes, color="red", fontsize=9)


def _backbone_axes(ax: Axes, length: float) -> None:
    """Equal axes in metres around a backbone of ``length``, the ground drawn at ``y = 0``."""
    lim = 1.05 * length
    ax.plot([-lim, lim], [0, 0], color="k", lw=0.8)
    ax.set_xlim(-lim, lim)
    ax.set_ylim(-0.6 * lim, lim)
    ax.set_aspect("equal")
    ax.set_xlabel("$x$ [m]")
    ax.set_ylabel("$y$ [m]")
    ax.grid(alpha=0.3)


def shape_plot(traj: Trajectory, ax: Axes, title: str = "", n_between: int = 12) -> None:
    """The backbone at the start, the end and ``n_between`` times in between (Fig. 4d)."""
    idx = np.unique(np.linspace(0, len(traj.t) - 1, n_between + 2).round().astype(int))
    xy = backbones(traj.x[idx, :2], traj.params)
    for pts in xy[1:-1]:
        ax.plot(pts[0], pts[1], color=BETWEEN, lw=1.0)
    ax.plot(xy[0, 0], xy[0, 1], color=START, lw=2.2, label=f"start, t = {traj.t[idx[0]]:g} s")
    ax.plot(xy[-1, 0], xy[-1, 1], color=END, lw=2.2, label=f"end, t = {traj.t[idx[-1]]:g} s")
    ax.plot(xy[[0, -1], 0, -1], xy[[0, -1], 1, -1], "o", color="k", ms=3)
    _backbone_axes(ax, traj.params.l)
    ax.legend(loc="lower right", fontsize=7, framealpha=0.8)
    if title:
        ax.set_title(title, fontsize=10)


def trajectory_figure(traj: Trajectory, kind: str, title: str = "") -> Figure:
    """One run: ``kind`` ``"time"`` (Fig. 4a style) or ``"shape"`` (Fig. 4d style)."""
    fig = new_figure(6.4, 4.0) if kind == "time" else new_figure(5.0, 4.2)
    (time_plot if kind == "time" else shape_plot)(traj, fig.add_subplot(), title)
    return fig


def grid_figure(runs: Sequence[tuple[Trajectory, str, str]], rows: Sequence[Sequence[int]],
                suptitle: str) -> Figure:
    """Figs. 4 and 5: ``rows`` is a list of rows of run indices, each row drawn twice (time
    plots, then shapes); ``runs`` holds ``(trajectory, time title, shape title)``."""
    ncols = max(len(r) for r in rows)
    fig = new_figure(5.0 * ncols, 3.7 * 2 * len(rows))
    grid = fig.add_gridspec(2 * len(rows), ncols)
    for r, row in enumerate(rows):
        for c, i in enumerate(row):
            traj, t_title, s_title = runs[i]
            time_plot(traj, fig.add_subplot(grid[2 * r, c]), t_title)
            shape_plot(traj, fig.add_subplot(grid[2 * r + 1, c]), s_title)
    fig.suptitle(suptitle, fontsize=12)
    return fig


def _scatter_equilibria(axes: Sequence[Axes], data: list[tuple[float, list[Equilibrium]]],
                        xlabel: str) -> None:
    for j, ax in enumerate(axes):
        for stable, color, marker in ((True, STABLE, "o"), (False, UNSTABLE, "x")):
            xs = [v for v, eqs in data for e in eqs if e.stable == stable]
            ys = [e.theta[j] for _, eqs in data for e in eqs if e.stable == stable]
            ax.scatter(xs, ys, s=10, c=color, marker=marker, lw=0.9,
                       label="stable" if stable else "unstable")
        ax.set_xlabel(xlabel)
        ax.set_ylabel(rf"$\bar\theta_{j}$ [rad]")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="best")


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
    for ax in axes[1]:
        ax.tick_params(labelbottom=True)
    fig.suptitle("Fig. 2: equilibria of eq. (2) and their stability "
                 rf"(box $|\theta_0| \leq {box[0] / np.pi:g}\pi$, $|\theta_1| \leq {box[1] / np.pi:g}\pi$)",
                 fontsize=12)
    return fig


def stability_figure(smap: StabilityMap, marks: Sequence[tuple[float, float, str]] = ()) -> Figure:
    """Fig. 3: sampled ``(k, K_P)`` points, stable (green circles) or unstable (red crosses)
    by the eigenvalues of (23), under the exact boundary ``K_P > kp_min(k)``."""
    fig = new_figure(7.5, 5.2)
    ax = fig.add_subplot()
    s = smap.stable
    ax.scatter(smap.k[s], smap.K_P[s], s=22, facecolors="none", edgecolors=STABLE,
               label="stable (eigenvalues of (23))")
    ax.scatter(smap.k[~s], smap.K_P[~s], s=22, c=UNSTABLE, marker="x", lw=1.0, label="unstable")
    ax.plot(smap.k_curve, smap.kp_curve, color="k", lw=1.8, label=r"exact boundary $K_P = K_{P,\min}(k)$")
    ax.axvline(smap.k_min, color="0.3", ls="--", lw=1.0, label=rf"$k_{{\min}} = {smap.k_min:.4g}$")
    if smap.k_open_loop <= smap.k.max():
        ax.axvline(smap.k_open_loop, color="tab:blue", ls=":", lw=1.2,
                   label=rf"open loop stable beyond $k = {smap.k_open_loop:.4g}$, eq. (3)")
    for k, kp, text in marks:
        ax.plot([k], [kp], "*", color="tab:purple", ms=12)
        ax.annotate(text, (k, kp), textcoords="offset points", xytext=(6, 6), fontsize=8, color="tab:purple")
    ax.set_ylim(min(smap.K_P.min(), 0.0), smap.K_P.max() * 1.02)
    ax.set_xlim(smap.k.min() - 0.05, smap.k.max() + 0.05)
    ax.set_xlabel("stiffness $k$ [N m]")
    ax.set_ylabel("$K_P$")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper right", framealpha=0.9)
    ax.set_title(f"Fig. 3: closed-loop stability of the vertical with IDA-PBC (21), $K_B = {smap.K_B:g}$",
                 fontsize=11)
    return fig


def animate(traj: Trajectory, path: str | Path, fps: int = 20, max_frames: int = 120) -> Path:
    """An animated GIF of the backbone over time, written atomically.

    The axes are drawn once; each frame only redraws the backbone and the clock onto that
    background (Agg blitting), then Pillow writes the frames.
    """
    from PIL import Image

    path = check_writable(path)
    idx = np.unique(np.linspace(0, len(traj.t) - 1, min(max_frames, len(traj.t))).round().astype(int))
    xy = backbones(traj.x[idx, :2], traj.params)
    fig = new_figure(4.5, 4.0, layout=None)
    fig.set_dpi(80)
    fig.subplots_adjust(left=0.16, right=0.96, bottom=0.13, top=0.92)
    ax = fig.add_subplot()
    _backbone_axes(ax, traj.params.l)
    ax.plot(xy[0, 0], xy[0, 1], color=START, lw=1.0, alpha=0.6, label="start")
    ax.set_title(f"SIP backbone, {traj.controller.label}, k = {traj.params.k:g}", fontsize=10)
    (line,) = ax.plot([], [], color=END, lw=2.5, animated=True)
    label = ax.text(0.03, 0.93, "", transform=ax.transAxes, fontsize=9, animated=True)
    canvas = fig.canvas
    canvas.draw()
    background = canvas.copy_from_bbox(fig.bbox)
    frames = []
    for i in range(len(idx)):
        canvas.restore_region(background)
        line.set_data(xy[i, 0], xy[i, 1])
        label.set_text(f"t = {traj.t[idx[i]]:.2f} s")
        ax.draw_artist(line)
        ax.draw_artist(label)
        frames.append(Image.fromarray(np.asarray(canvas.buffer_rgba())[..., :3].copy()))

    def write(tmp: Path) -> None:
        frames[0].save(tmp, format="GIF", save_all=True, append_images=frames[1:],
                       duration=int(1000 / fps), loop=0)

    return atomic_write(path, write)


def basin_figure(res) -> Figure:
    """Basin of attraction (``sipctl sweep basin``): time to reach ``q_d`` per start, grey
    where it was not reached by ``t_final``."""
    fig = new_figure(7.5, 5.2)
    ax = fig.add_subplot()
    t = np.where(res.reached, res.time_to_reach, np.nan)
    extent = (res.th0[0], res.th0[-1], res.th1[0], res.th1[-1])
    ax.imshow(np.where(res.done & ~res.reached, 1.0, np.nan).T, origin="lower", extent=extent,
              aspect="auto", cmap="Greys", vmin=0, vmax=2, interpolation="nearest")
    im = ax.imshow(t.T, origin="lower", extent=extent, aspect="auto", cmap="viridis",
                   interpolation="nearest")
    fig.colorbar(im, ax=ax, label="time to reach $q_d$ [s]")
    meta = res.meta
    ax.set_xlabel(r"start $\theta_0$ [rad]")
    ax.set_ylabel(r"start $\theta_1$ [rad]")
    frac = float(res.reached[res.done].mean()) if res.done.any() else 0.0
    ax.set_title(f"Basin of attraction, {meta['controller']} {meta['gains']}, k = {meta['params']['k']:g}: "
                 f"{100 * frac:.1f}% reach |q - q_d| <= {meta['tol']:g} by {meta['t_final']:g} s (grey: not)",
                 fontsize=9)
    return fig


def gain_map_figure(gm) -> Figure:
    """``sipctl sweep gains``: the Fig. 3 map from the eigenvalues of (23), with the exact
    boundary of the derivation drawn over it."""
    fig = new_figure(7.5, 5.2)
    ax = fig.add_subplot()
    K, KP = np.meshgrid(gm.k, gm.K_P, indexing="ij")
    s = gm.stable_linearisation
    ax.scatter(K[s], KP[s], s=14, facecolors="none", edgecolors=STABLE, label="stable (eigenvalues of (23))")
    ax.scatter(K[~s], KP[~s], s=14, c=UNSTABLE, marker="x", lw=0.8, label="unstable")
    ax.plot(gm.k, gm.kp_min, color="k", lw=1.8, label=r"exact boundary $K_{P,\min}(k)$")
    ax.axvline(gm.k_min, color="0.3", ls="--", lw=1.0, label=rf"$k_{{\min}} = {gm.k_min:.4g}$")
    ax.set_ylim(gm.K_P.min(), gm.K_P.max())
    ax.set_xlabel("stiffness $k$ [N m]")
    ax.set_ylabel("$K_P$")
    ax.legend(fontsize=8, loc="upper right", framealpha=0.9)
    n_bad = len(gm.disagreements())
    ax.set_title(f"Fig. 3 gain map, $K_B = {gm.meta['K_B']:g}$: {n_bad} disagreements off the boundary",
                 fontsize=10)
    return fig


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
    fig.suptitle(f"Robustness, {meta['controller']}: m, D, k, beta within +-{100 * meta['spread']:g}%, "
                 f"{int(d.sum())} plants, success {100 * rate:.1f}%", fontsize=10)
    return fig
