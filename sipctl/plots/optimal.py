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
    t, x = (res.t, res.x) if res.dense_t is None else (res.dense_t, res.dense_x)  # re-simulated: smooth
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
