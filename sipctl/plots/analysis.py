"""The analyses of the paper as figures: the equilibria of eq. (2) (Fig. 2), closed-loop
stability of the vertical over ``k x K_P`` (Fig. 3) and its map from ``sipctl sweep gains``."""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
from matplotlib.axes import Axes
from matplotlib.colors import ListedColormap
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

from sipctl.model import stability as analysis
from sipctl.params import PhysicalParams
from sipctl.plots.common import (
    STABLE,
    STABLE_FILL,
    UNSTABLE,
    UNSTABLE_FILL,
    boundary_legend,
    cell_edges,
    new_figure,
)

if TYPE_CHECKING:
    from sipctl.model.equilibrium import Equilibrium
    from sipctl.model.stability import StabilityMap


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


INSET_NEAR = 0.02  # a mark this close to the boundary (in axes widths) gets a zoomed inset ...
INSET_SLOTS = ((0.45, 0.6, 0.32, 0.3), (0.45, 0.13, 0.32, 0.3))  # ... in these places (axes fractions)


def stability_figure(smap: StabilityMap, marks: Sequence[tuple[float, float, str]] = ()) -> Figure:
    """Fig. 3: sampled ``(k, K_P)`` points, stable (green circles) or unstable (red crosses)
    by the eigenvalues of (23), under the exact boundary ``K_P > kp_min(k)`` (drawn up to its
    asymptote ``k = k_min``). A mark that sits on the boundary at this scale (Table I's
    ``k = 1``, ``K_P = 25`` is 0.02 N m right of the asymptote) gets a zoomed inset that shows
    which side it is on."""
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
    near = [(k, kp, text, d) for k, kp, text in marks if (d := _to_boundary(ax, smap, k, kp)) < INSET_NEAR]
    for (k, kp, text, d), slot in zip(near, INSET_SLOTS, strict=False):
        _zoom(ax, smap, k, kp, text, 3 * max(d, 1e-4), slot)
    ax.set_xlabel("stiffness $k$ [N m]")
    ax.set_ylabel("$K_P$")
    ax.grid(alpha=0.3)
    boundary_legend(ax)
    ax.set_title(f"Fig. 3: closed-loop stability of the vertical with IDA-PBC (21), $K_B = {smap.K_B:g}$",
                 fontsize=11)
    return fig


def _fractions(ax: Axes, k: np.ndarray, kp: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
    return (np.asarray(k) - x0) / (x1 - x0), (np.asarray(kp) - y0) / (y1 - y0)


def _to_boundary(ax: Axes, smap: StabilityMap, k: float, kp: float) -> float:
    """How far ``(k, kp)`` is from the boundary (the drawn curve and the asymptote), in axes
    fractions."""
    ok = np.isfinite(smap.kp_curve)
    cx, cy = _fractions(ax, smap.k_curve[ok], smap.kp_curve[ok])
    mx, my = _fractions(ax, np.array([k, smap.k_min]), np.array([kp, kp]))
    curve = float(np.min(np.hypot(cx - mx[0], cy - my[0]))) if cx.size else np.inf
    return min(curve, abs(mx[0] - mx[1]))


def _zoom(ax: Axes, smap: StabilityMap, k: float, kp: float, text: str, half: float,
          slot: tuple[float, float, float, float]) -> None:
    """An inset of ``ax`` around the mark ``(k, kp)``, ``half`` an axes fraction each side of it
    (scaled to the inset's shape), with the samples, the boundary and the asymptote."""
    (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
    hx, hy = half * (x1 - x0), half * (y1 - y0) * slot[3] / slot[2]
    ins = ax.inset_axes(slot, xlim=(k - hx, k + hx), ylim=(kp - hy, kp + hy))
    s = smap.stable
    ins.scatter(smap.k[s], smap.K_P[s], s=22, facecolors="none", edgecolors=STABLE)
    ins.scatter(smap.k[~s], smap.K_P[~s], s=22, c=UNSTABLE, marker="x", lw=1.0)
    ins.plot(smap.k_curve, smap.kp_curve, color="k", lw=1.8)
    ins.axvline(smap.k_min, color="0.3", ls="--", lw=1.0)
    ins.plot([k], [kp], "*", color="tab:purple", ms=13, mec="white", mew=0.8, zorder=5)
    ins.set_xlim(k - hx, k + hx)
    ins.set_ylim(kp - hy, kp + hy)
    ins.tick_params(labelsize=7)
    ins.set_facecolor("white")
    ok = np.isfinite(smap.kp_curve)
    margin = kp - float(np.interp(k, smap.k_curve[ok], smap.kp_curve[ok])) if ok.any() else np.nan
    ins.set_title(f"zoom: {text}\n$k - k_{{\\min}} = {k - smap.k_min:.3g}$, "
                  f"$K_P - K_{{P,\\min}}(k) = {margin:.3g}$", fontsize=8,
                  bbox={"boxstyle": "square,pad=0.15", "fc": "white", "ec": "none"})
    ax.indicate_inset_zoom(ins, edgecolor="tab:purple", alpha=0.8)


def gain_map_figure(gm) -> Figure:
    """``sipctl sweep gains``: the Fig. 3 map from the eigenvalues of (23), one cell per grid
    point (green stable, red unstable), with the exact boundary of the derivation drawn from
    its closed form on a fine ``k`` grid up to the asymptote ``k = m g l / 10``."""
    fig = new_figure(7.5, 6.0)
    ax = fig.add_subplot()
    cmap = ListedColormap([UNSTABLE_FILL, STABLE_FILL])
    ax.pcolormesh(cell_edges(gm.k), cell_edges(gm.K_P), gm.stable_linearisation.T.astype(float),
                  cmap=cmap, vmin=0, vmax=1, shading="flat", rasterized=True)
    edges_k, edges_p = cell_edges(gm.k), cell_edges(gm.K_P)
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
    boundary_legend(ax, [(Patch(fc=STABLE_FILL, ec="none"), f"stable, eigenvalues of (23): {n_stable}"),
                          (Patch(fc=UNSTABLE_FILL, ec="none"), f"unstable: {n_unstable}")])
    nk, npp = gm.stable_linearisation.shape
    ax.set_title(f"Fig. 3 gain map, $K_B = {gm.meta['K_B']:g}$, $K_V = {gm.meta['K_V']:g}$, "
                 f"{nk} x {npp} grid: {len(bad)} disagreements off the boundary", fontsize=10)
    return fig
