"""The optimal swing-up (``sipctl optimal``) beside the controllers' runs from the same start."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from matplotlib.figure import Figure

from sipctl.plots.common import new_figure, pair


def optimal_figure(res, runs: Mapping[str, object] = ()) -> Figure:
    """``theta0``, ``theta1`` and the torque of the optimum ``res``
    (:class:`sipctl.ocp.collocation.OptimalResult`; the held torque as steps) and of each
    of ``runs`` (name -> :class:`~sipctl.simulation.trajectory.Trajectory` over the same
    horizon), each labelled with its effort ``int tau^2 dt``."""
    fig = new_figure(9, 7.5)
    axes = fig.subplots(3, 1, sharex=True)
    runs = dict(runs)
    for i, (name, tr) in enumerate(runs.items()):
        label = f"{name}: {tr.effort:.3g} N$^2$m$^2$s" + ("" if tr.reached else ", not settled")
        for j in range(2):
            axes[j].plot(tr.t, tr.q[:, j], color=f"C{i + 1}", lw=1, label=label if j == 0 else None)
        axes[2].plot(tr.t, tr.tau, color=f"C{i + 1}", lw=1)
    label = f"optimum: {res.effort:.3g} N$^2$m$^2$s"
    # re-simulated (smooth) where that replay reaches q_d; else the optimum's own nodes (an open-loop
    # replay of the unstable plant over a long horizon drifts off: it is not the optimum's path)
    smooth = res.dense_t is not None and res.verify.get("reaches")
    t, x = (res.dense_t, res.dense_x) if smooth else (res.t, res.x)
    for j in range(2):
        axes[j].plot(t, x[:, j], color="black", lw=2, label=label if j == 0 else None)
    axes[2].step(res.t, np.r_[res.u, res.u[-1:]], where="post", color="black", lw=2)
    axes[0].set_ylabel(r"$\theta_0$ [rad]")
    axes[1].set_ylabel(r"$\theta_1$ [rad]")
    axes[2].set_ylabel(r"$\tau$ [N m]")
    axes[2].set_xlabel("t [s]")
    taus = [np.abs(res.u).max(), *(np.abs(tr.tau).max() for tr in runs.values())]
    if max(taus) > 20 * taus[0]:  # a controller's start transient would flatten the optimum
        axes[2].set_ylim(-3 * taus[0], 3 * taus[0])
        axes[2].annotate("clipped: the controllers' peaks are larger", (0.01, 0.02), xycoords="axes fraction",
                         fontsize=7)
    for ax in axes:
        ax.grid(True, alpha=0.3)
    axes[0].legend(fontsize=7, loc="upper right")
    s = res.settings
    limit = s["params"]["tau_max"]
    fig.suptitle(f"Optimal swing-up ({s['objective']}): from {pair(s['q0'])} to {pair(s['q_d'])} at rest in "
                 f"{res.t[-1]:g} s, " + (f"|tau| <= {limit:g} N m, " if limit is not None else "")
                 + f"{s['intervals']} held torques; verified end error "
                   f"{res.verify.get('end_error', np.nan):.2g}",
                 fontsize=9)
    return fig


def pareto_figure(res) -> Figure:
    """The Pareto front of :class:`sipctl.ocp.yardstick.YardstickResult`: the optimal ``int
    tau^2 dt`` against the horizon ``T``, one curve per actuator limit (log scale; a horizon
    with no optimum under a limit is left out of its curve and marked at the bottom)."""
    fig = new_figure(7, 4.5)
    ax = fig.subplots()
    limits = list(dict.fromkeys(p["tau_max"] for p in res.pareto))
    for i, tau in enumerate(limits):
        pts = [p for p in res.pareto if p["tau_max"] == tau]
        ok = [p for p in pts if p.get("success")]
        label = "no limit" if tau is None else rf"$|\tau| \leq {tau:g}$ N m"
        ax.plot([p["t_final"] for p in ok], [p["best"] for p in ok], "o-", color=f"C{i}", label=label)
        for p in pts:
            if not p.get("success"):
                ax.plot(p["t_final"], 0.02, "x", color=f"C{i}", transform=ax.get_xaxis_transform())
    values = [p["best"] for p in res.pareto if p.get("success")]
    if values and max(values) > 10 * min(values):
        ax.set_yscale("log")
    ax.set_xlabel("horizon T [s]")
    ax.set_ylabel(r"optimal $\int \tau^2\,dt$ [N$^2$m$^2$s]")
    ax.set_title(f"Pareto front from {pair(res.pareto_start)} to q_d at rest (x: no optimum found)",
                 fontsize=9)
    ax.legend(fontsize=8)
    ax.grid(True, which="both", alpha=0.3)
    return fig
