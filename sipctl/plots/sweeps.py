"""The sweeps as figures: the basin of attraction and the robustness study."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from matplotlib.colors import ListedColormap
from matplotlib.figure import Figure
from matplotlib.patches import Patch

from sipctl.params import PhysicalParams
from sipctl.plots.common import (
    boundary_legend,
    cell_edges,
    gains_text,
    math_label,
    new_figure,
    pair,
    pixel_cells,
    wrapped,
)


def _gains_text(name: str, gains: Sequence[float]) -> str:
    from sipctl.model.catalogue import controller

    return gains_text(controller(name, tuple(gains)))


MARKERS = ("o", "^", "s", "D", "v", "P")  # one per marked start, in order


def start_label(q0: Sequence[float], text: str) -> str:
    """The legend entry of a marked start: ``Table I start $[\\pi/4, {-}\\pi/4]$``, and for a
    solved start such as ``q_sv`` its value too."""
    label = f"Table I start {math_label(text)}"
    return label + (f" $= [{q0[0]:.3f}, {q0[1]:.3f}]$" if not any(c in text for c in "[]") else "")


def basin_figure(res, starts: Sequence[tuple[Sequence[float], str]] = ()) -> Figure:
    """Basin of attraction (``sipctl sweep basin``), one cell per start at rest (each the same
    whole number of pixels, :func:`~sipctl.plots.common.pixel_cells`): coloured by
    the settling time (:mod:`sipctl.metrics`) where the run settled at ``q_d``; grey where it
    completed without settling by ``t_final``; black where it diverged or the integrator
    failed; white where it has not run (an interrupted sweep). ``starts`` are marked where
    they fall inside the grid: ``(q0, text)`` pairs, such as Table I's starts
    (:func:`sipctl.presets.table1_starts`)."""
    fig = new_figure(7.8, 6.4)
    ax = fig.add_subplot()
    e0, e1 = cell_edges(res.th0), cell_edges(res.th1)
    status = np.asarray(res.status)
    settled = res.done & res.reached
    t = np.where(settled, res.time_to_reach, np.nan)
    kind = np.full(status.shape, np.nan)
    kind[(status == 1) & ~res.reached] = 0  # completed, never settled
    kind[status >= 2] = 1  # diverged or failed
    box = (e0[0], e0[-1], e1[0], e1[-1])  # one image per layer, a pixel block per cell: no seams, no blur
    ax.imshow(kind.T, cmap=ListedColormap(["0.78", "black"]), vmin=0, vmax=1, origin="lower", extent=box,
              aspect="auto", interpolation="nearest")
    im = ax.imshow(t.T, cmap="viridis", origin="lower", extent=box, aspect="auto", interpolation="nearest")
    meta = res.meta
    fig.colorbar(im, ax=ax, label=rf"settling time [s] ($|q - q_d| \leq {meta['tol']:g}$ rad to the end)")
    params = PhysicalParams(**meta["params"])
    extra = []
    for (q0, text), marker in zip(starts, MARKERS, strict=False):
        if e0[0] <= q0[0] <= e0[-1] and e1[0] <= q0[1] <= e1[-1]:
            ax.plot([q0[0]], [q0[1]], marker, ms=9, mfc="white", mec="black", mew=1.2, ls="none",
                    label=start_label(q0, text))
    n_not, n_bad, n_pending = int(np.sum(kind == 0)), int(np.sum(kind == 1)), int(np.sum(status == 0))
    extra.append((Patch(fc="0.78", ec="0.5"), f"not settled by {meta['t_final']:g} s ({n_not})"))
    extra.append((Patch(fc="black"), f"diverged or failed ({n_bad})"))
    if n_pending:
        extra.append((Patch(fc="white", ec="0.5"), f"not run yet ({n_pending})"))
    ax.set_xlim(e0[0], e0[-1])
    ax.set_ylim(e1[0], e1[-1])
    ax.set_xlabel(r"start $\theta_0$ [rad]")
    ax.set_ylabel(r"start $\theta_1$ [rad]")
    boundary_legend(ax, extra)
    done = int(res.done.sum())
    frac = float(res.reached[res.done].mean()) if done else 0.0
    who = _gains_text(meta["controller"], meta["gains"])
    ax.set_title(f"Basin of attraction of $q_d$ = {pair(meta['q_d'])}: {who}, $k = {params.k:g}$\n"
                 f"{100 * frac:.1f} % of {done} starts settle within {meta['tol']:g} rad "
                 f"by {meta['t_final']:g} s", fontsize=9)
    pixel_cells(fig, ax, status.shape)
    return fig


CAUSE_STYLE = {  # marker, colour of each cause of sipctl.sweeps.CAUSES in the robustness figure
    "settled": ("o", "tab:green"), "no equilibrium at q_d": ("s", "tab:purple"),
    "q_d not stabilised": ("x", "tab:red"), "diverged or failed": ("D", "black"),
    "not settled by t_final": ("^", "tab:orange")}


def _span(v: np.ndarray, pad: float = 0.04) -> tuple[float, float]:
    """Axis limits around the finite values ``v``."""
    v = v[np.isfinite(v)]
    lo, hi = (float(v.min()), float(v.max())) if v.size else (0.0, 1.0)
    d = (hi - lo) * pad or 0.5 * max(abs(lo), 1.0)
    return lo - d, hi + d


def _feature_label(name: str) -> str:
    return {"k/(m g l)": r"$k / (m g l)$", "beta": r"$\beta$"}.get(name, f"${name}$")


def robustness_figure(res) -> Figure:
    """``sipctl sweep robustness``: which plants the controller holds, and why the others fail.

    Top left: every plant at its ``k/(m g l)`` (the stiffness ratio of the closed-loop bound)
    and the sampled parameter that, after it, best separates success from failure
    (:meth:`~sipctl.sweeps.plant_mismatch.RobustnessResult.separation`), marked by its cause
    (:data:`sipctl.sweeps.CAUSES`); the solid line is the exact stability boundary over those
    axes (the zero level of the generated linearisation's largest real eigenvalue, the other
    parameters nominal), the dashed one IDA-PBC's ``k = k_min = m g l / 10`` of the generated
    ``stability_boundary`` (``sipctl stability``). Top right: the failures by cause. Bottom: the
    success rate binned over each feature, ordered by how well it separates."""
    from sipctl.sweeps import CAUSES

    meta = res.meta
    d = res.status > 0
    features, order = res.features(), list(res.separation())
    fig = new_figure(12, 8.2)
    rows = fig.add_gridspec(2, 1, height_ratios=[2.3, 1])
    top, bottom = rows[0].subgridspec(1, 2, width_ratios=[2.2, 1]), rows[1].subgridspec(1, len(order))
    side = top[1].subgridspec(2, 1, height_ratios=[1.3, 1])
    ax, bars, key = fig.add_subplot(top[0]), fig.add_subplot(side[0]), fig.add_subplot(side[1])
    x_name = "k/(m g l)"
    y_name = next(n for n in order if n != x_name)
    x, y = features[x_name], features[y_name]
    for code, name in enumerate(CAUSES[1:], start=1):
        sel = d & (res.cause == code)
        if sel.any():
            marker, color = CAUSE_STYLE[name]
            ax.plot(x[sel], y[sel], marker, color=color, ms=4.5 if marker != "x" else 5, alpha=0.75,
                    ls="none", mfc=color if marker in "x^" else "none" if code > 1 else color,
                    label=f"{name} ({int(sel.sum())})")
    (x_lo, x_hi), (y_lo, y_hi) = _span(x[d]), _span(y[d])
    k_min = res.k_min_ratio()
    if y_name in ("k", "m"):  # over these axes the linearisation's boundary is exact for every plant
        rx, ry = np.linspace(x_lo, x_hi, 241), np.linspace(y_lo, y_hi, 61)
        if k_min is not None and x_lo < k_min < x_hi:  # crowd towards the asymptote
            rx = np.unique(np.r_[rx, k_min + (x_hi - k_min) * np.geomspace(1e-6, 1e-2, 40)])
        v = res.stability_grid(y_name, rx, ry)
        margin = np.where(v.held, v.max_real_eig, np.nan).reshape(ry.size, rx.size)
        if np.any(margin < 0) and np.any(margin > 0):
            ax.contour(rx, ry, margin, levels=[0.0], colors="black", linewidths=1.4)
            ax.plot([], [], "-", color="black", lw=1.4,
                    label="exact boundary (linearisation (23))")
    if k_min is not None and x_lo < k_min < x_hi:
        ax.axvline(k_min, color="black", ls="--", lw=0.9,
                   label=f"$k = m g l / 10$ ({k_min:g}): no $K_P$ holds left")
    ax.set_xlim(x_lo, x_hi)
    ax.set_ylim(y_lo, y_hi)
    ax.set_xlabel(rf"plant {_feature_label(x_name)}")
    ax.set_ylabel(rf"plant {_feature_label(y_name)}")
    ax.grid(True, alpha=0.25)

    counts = np.bincount(res.cause[d], minlength=len(CAUSES))[1:]
    names = list(CAUSES[1:])
    bars.barh(np.arange(len(names)), counts, color=[CAUSE_STYLE[n][1] for n in names])
    for i, c in enumerate(counts):
        bars.annotate(f"{c}", (c, i), xytext=(3, 0), textcoords="offset points", va="center", fontsize=8)
    bars.set_yticks(np.arange(len(names)), names, fontsize=8)
    bars.invert_yaxis()
    bars.set_xlim(0, 1.18 * max(1, counts.max()))
    bars.set_xlabel("plants")
    bars.set_title("how each run ended", fontsize=9)
    handles, labels = ax.get_legend_handles_labels()  # the scatter's key, where the bars leave room
    key.axis("off")
    key.legend(handles, labels, fontsize=8, loc="center", frameon=False)

    separation = res.separation()
    for j, name in enumerate(order):
        a = fig.add_subplot(bottom[j])
        v = features[name][d]
        ok = res.success[d]
        finite = np.isfinite(v)
        if finite.any() and np.ptp(v[finite]) > 0:
            edges = np.linspace(v[finite].min(), v[finite].max(), 11)
            idx = np.clip(np.digitize(v[finite], edges) - 1, 0, 9)
            n_bin = np.bincount(idx, minlength=10)
            rate = np.bincount(idx, weights=ok[finite], minlength=10) / np.maximum(n_bin, 1)
            a.bar(edges[:-1], 100 * np.where(n_bin > 0, rate, np.nan), width=np.diff(edges), align="edge",
                  color="tab:green", alpha=0.7, edgecolor="white")
            if name == x_name and k_min is not None:
                a.axvline(k_min, color="black", ls="--", lw=0.9)
        a.set_ylim(0, 105)
        a.set_xlabel(_feature_label(name))
        a.set_title(f"separation |2 AUC - 1| = {separation[name]:.2f}" if j == 0 else
                    f"separation {separation[name]:.2f}", fontsize=8)
        a.tick_params(labelsize=7)
        if j == 0:
            a.set_ylabel("settled [%]")
        else:
            a.set_yticklabels([])
    rate = float(res.success[d].mean()) if d.any() else 0.0
    who = _gains_text(meta["controller"], meta["gains"])
    fig.suptitle(wrapped(f"Robustness, {who}, $q_d$ = {pair(meta['q_d'])}: "
                 f"{int(d.sum())} plants, m, D, k, $\\beta$ each x (1 + {meta['spread']:g} u), u ~ U(-1, 1) "
                 f"independently; {100 * rate:.1f} % settle within {meta['tol']:g} rad by "
                 f"{meta['t_final']:g} s", 11.5, 10), fontsize=10)
    return fig


def _limit_axis(ax, tau_max: np.ndarray) -> np.ndarray:
    """x positions of the limits on a log axis, ``inf`` (no limit) drawn at twice the largest
    finite one and labelled so."""
    finite = tau_max[np.isfinite(tau_max)]
    top = 2 * finite.max() if finite.size else 1.0
    x = np.where(np.isfinite(tau_max), tau_max, top)
    ax.set_xscale("log")
    ax.set_xticks(x, [f"{v:g}" if np.isfinite(v) else "none" for v in tau_max])
    ax.minorticks_off()
    ax.set_xlabel(r"actuator limit $\tau_{max}$ [N m]")
    return x


def budget_figure(res) -> Figure:
    """``sipctl sweep budget``: per controller, one curve of the share of starts (at rest, on
    the grid) that settle at ``q_d`` against the actuator limit ``tau_max`` (left; right axis:
    the basin's area), and the median settling time of those that do (right)."""
    fig = new_figure(11, 4.4)
    ax, at = fig.subplots(1, 2)
    meta = res.meta
    rate, med = res.success_rate(), res.median_time_to_reach()
    x = _limit_axis(ax, res.tau_max)
    _limit_axis(at, res.tau_max)
    for i, (name, marker) in enumerate(zip(res.controllers, MARKERS * 3, strict=False)):
        ax.plot(x, 100 * rate[i], marker=marker, label=str(name))
        at.plot(x, med[i], marker=marker, label=str(name))
    ax.set_ylim(-3, 103)
    ax.set_ylabel("starts that settle at $q_d$ [%]")
    area = ax.secondary_yaxis("right", functions=(lambda p: p / 100 * res.box_area(),
                                                  lambda a: 100 * a / res.box_area()))
    area.set_ylabel(r"basin area [rad$^2$]")
    at.set_ylabel(f"median settling time of those [s] (horizon {meta['t_final']:g} s)")
    for a in (ax, at):
        a.grid(True, alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    (a0, b0), (a1, b1) = meta["th0_range"], meta["th1_range"]
    n0, n1 = meta["grid"]
    k = PhysicalParams(**meta["params"]).k
    fig.suptitle(f"Torque budget: {n0} x {n1} starts at rest, $\\theta_0 \\in [{a0:.3g}, {b0:.3g}]$, "
                 f"$\\theta_1 \\in [{a1:.3g}, {b1:.3g}]$ rad, $k = {k:g}$; settled: within "
                 f"{meta['tol']:g} rad of $q_d$ = {pair(meta['q_d'])} by {meta['t_final']:g} s", fontsize=9)
    return fig


def delay_figure(res) -> Figure:
    """``sipctl sweep delay``: the delay margin of each controller (bars) from each start
    (groups); a bar with an arrow reaches ``d_max`` (the margin is at least that), a cross marks
    a controller that does not settle even without delay; the whiskers run up to the smallest
    delay tried above the margin that did not settle."""
    meta = res.meta
    fig = new_figure(max(6.5, 1.6 + 1.9 * len(res.starts)), 4.4)
    ax = fig.add_subplot()
    n_c = len(res.controllers)
    width = 0.8 / n_c
    colors = [f"C{i}" for i in range(n_c)]
    for i, name in enumerate(res.controllers):
        x = np.arange(len(res.starts)) + (i - (n_c - 1) / 2) * width
        m = 1e3 * res.margin[i]
        hi = 1e3 * np.where(np.isfinite(res.failing[i]), res.failing[i], res.margin[i])
        ax.bar(x, np.nan_to_num(m), width * 0.9, color=colors[i], label=str(name))
        ok = np.isfinite(m)
        ax.errorbar(x[ok], m[ok], yerr=[np.zeros(ok.sum()), (hi - m)[ok]], fmt="none", ecolor="black",
                    capsize=3, lw=0.8)
        ax.plot(x[~ok], np.zeros((~ok).sum()), "x", color=colors[i], ms=9, mew=2)
        top = ok & ~np.isfinite(res.failing[i])
        ax.plot(x[top], m[top], "^", color="black", ms=6)
    ax.set_xticks(np.arange(len(res.starts)), [math_label(t) for t in meta["start_labels"]])
    ax.set_xlabel("start (at rest)")
    ax.set_ylabel("delay margin [ms]")
    ax.set_ylim(0, 1.12e3 * meta["d_max"])
    ax.grid(True, axis="y", alpha=0.3)
    ax.legend(fontsize=8, ncols=min(4, n_c), loc="upper left")
    sensor = meta["sensor"]
    extra = ", ".join(f"{k} = {v}" for k, v in sensor.items() if v not in (None, [], "measured"))
    fig.suptitle(f"Delay margin at {meta['control_rate']:g} Hz (bisection to "
                 f"{1e3 * meta['resolution']:g} ms, "
                 f"up to {1e3 * meta['d_max']:g} ms; ^: at least that, x: not even at 0)\n"
                 + (f"sensor: {extra}; " if extra else "") + f"settled: within {meta['tol']:g} rad "
                 f"by {meta['t_final']:g} s", fontsize=9)
    return fig


def noise_figure(res) -> Figure:
    """``sipctl sweep noise``: per controller, the final error ``max |q(T) - q_d|`` of every
    noise draw (dots; log scale) with the settling band, and the share of draws that settled."""
    meta = res.meta
    fig = new_figure(7.5, 4.4)
    ax = fig.add_subplot()
    rng = np.random.default_rng(0)  # only the horizontal jitter of the dots
    for i in range(len(res.controllers)):
        d = res.status[i] > 0
        e = res.final_error[i, d]
        x = i + rng.uniform(-0.15, 0.15, e.size)
        ax.plot(x, e, "o", ms=4, alpha=0.7, color=f"C{i}")
        rate = float(res.reached[i, d].mean()) if d.any() else 0.0
        ax.annotate(f"{100 * rate:.0f} % settled", (i, 1.0), xycoords=("data", "axes fraction"),
                    xytext=(0, -12), textcoords="offset points", ha="center", fontsize=8)
    ax.axhline(meta["tol"], color="black", ls="--", lw=0.8, label=f"settling band {meta['tol']:g} rad")
    ax.set_yscale("log")
    ax.set_xticks(np.arange(len(res.controllers)), [str(c) for c in res.controllers])
    ax.set_ylabel(r"final error $\max |q(T) - q_d|$ [rad]")
    ax.grid(True, axis="y", alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    std = meta["sensor"]["noise_std"]
    fig.suptitle(f"{meta['n']} noise draws (seeds {meta['seed']}..{meta['seed'] + meta['n'] - 1}), noise std "
                 f"{std} at {meta['control_rate']:g} Hz, delay {1e3 * meta['delay']:g} ms, from "
                 f"{pair(meta['q0'])}, {meta['t_final']:g} s", fontsize=9)
    return fig
