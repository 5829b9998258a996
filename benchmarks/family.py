"""``python -m benchmarks.family`` (``make bench``): each member's controllers run (issue 21).

One run per member, start and controller (IDA-PBC, PD, FL with their default gains: Table I's
``k = 1`` row, Sec. IV-B's), ``t_final = "auto"`` on SciPy's Radau with the member's generated
closed loop and Jacobian, as ``sipctl simulate --model M --controller C --q0 ... --t-final auto``
runs it. Writes ``benchmarks/family.md``: the settling time and peak torque of each (the README's
table of the family's runs), the status and message of a run that fails, the steps and the wall
time (the member's C compiled before, so not in it); and ``benchmarks/family.png``, the
idealisation at a glance: IDA-PBC (Table I's ``k = 1`` gains) on the paper's model and on the
members it stabilises, each from the same bent start (constant curvature ``theta0 = 0.5``, the
other angles 0, at rest), 40 s: the largest angle error (what settling measures), the tip's angle
``phi(1) = A^T q`` (the actuated coordinate) and the torque. Times are reported,
never asserted.
"""

from __future__ import annotations

import time
from pathlib import Path

import sipctl

OUT = Path(__file__).with_name("family.md")
FIGURE = Path(__file__).with_name("family.png")
COMPARED = ("affine-tip", "pcc-tip", "affine-uniform", "quadratic-uniform")
RUNS = (("pcc-tip", (0.5,)), ("affine-uniform", (0.5, -0.3)), ("quadratic-uniform", (0.3, -0.2, 0.1)),
        ("quadratic-tip", (0.5, -0.3, 0.1)))
CONTROLLERS = ("ida-pbc", "pd", "fl")


def cell(traj) -> str:
    """``settles / peak torque`` of a run that reached, else its status and message."""
    if traj.reached:
        return f"{traj.settle_time:.2f} s / {traj.peak_torque:.2f} N m"
    return f"{traj.status}: {traj.message}"


def main() -> int:
    lines = ["# The family's controllers, measured (`python -m benchmarks.family`)", "",
             "`t_final = auto`, default gains, SciPy's Radau on each member's generated closed loop; "
             "wall time per run with the member's C already compiled.", "",
             "| member, start | " + " | ".join(CONTROLLERS) + " |", "|---|---|---|---|"]
    timing = ["", "| member | controller | steps | wall time (s) |", "|---|---|---|---|"]
    for name, q0 in RUNS:
        sipctl.simulate(model=name, q0=q0, t_final=0.01)  # compile once, outside the timings
        cells = []
        for ctrl in CONTROLLERS:
            if name == "quadratic-tip" and ctrl != "ida-pbc":
                cells.append("")
                continue
            t0 = time.perf_counter()
            traj = sipctl.simulate(model=name, controller=ctrl, q0=q0, t_final="auto")
            wall = time.perf_counter() - t0
            cells.append(cell(traj))
            timing.append(f"| {name} | {ctrl} | {traj.stats.get('steps')} | {wall:.2f} |")
            print(f"{name} {ctrl}: {cells[-1]} ({wall:.2f} s)", flush=True)
        start = ", ".join(f"{v:g}" for v in q0)
        lines.append(f"| `{name}`, `({start})` | " + " | ".join(cells) + " |")
    rows = figure()
    methods = integrators()
    compared = ["", "IDA-PBC from theta0 = 0.5 (the other angles 0, at rest), 40 s "
                "(`benchmarks/family.png`):", "",
                "| model | settles | peak torque |", "|---|---|---|", *rows]
    OUT.write_text("\n".join(lines + timing + compared + methods) + "\n")
    print(f"wrote {OUT} and {FIGURE}")
    return 0


def integrators() -> list[str]:
    """SciPy's Radau, LSODA and BDF at the default tolerance (rtol = atol = 1e-6) on each member's
    runs over 10 s (0.2 s for quadratic-tip's open loop): wall time and the largest state error
    against Radau at 1e-11, as table rows."""
    import numpy as np

    out = ["", "SciPy's integrators at rtol = atol = 1e-6 over 10 s: wall time (s) / largest state error "
           "against scipy-radau at 1e-11:", "",
           "| member | controller | scipy-radau | scipy-lsoda | scipy-bdf |", "|---|---|---|---|---|"]
    for name, q0 in (*RUNS[:3], ("quadratic-tip", (0.3, -0.2, 0.1))):
        for ctrl in (CONTROLLERS if name != "quadratic-tip" else ("none",)):
            horizon = 0.2 if name == "quadratic-tip" else 10.0
            kw = {"model": name, "controller": ctrl, "q0": q0, "t_final": horizon}
            ref = sipctl.simulate(**kw, integrator="scipy-radau", rtol=1e-11, atol=1e-11)
            cells = []
            for method in ("scipy-radau", "scipy-lsoda", "scipy-bdf"):
                t0 = time.perf_counter()
                traj = sipctl.simulate(**kw, integrator=method)
                wall = time.perf_counter() - t0
                n = min(len(traj.x), len(ref.x))
                cells.append(f"{wall:.2f} / {np.max(np.abs(traj.x[:n] - ref.x[:n])):.1e}")
            out.append(f"| {name} | {ctrl} | " + " | ".join(cells) + " |")
    return out


def figure() -> list[str]:
    """:data:`FIGURE` (module docstring); its runs as table rows."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from sipctl.model.catalogue import model

    fig, (ax_err, ax_phi, ax_tau) = plt.subplots(1, 3, figsize=(15, 4.2), constrained_layout=True)
    rows: list[str] = []
    for name in COMPARED:
        info = model(name)
        q0 = (0.5,) + (0.0,) * (info.n_q - 1)
        traj = sipctl.simulate(model=None if name == "affine-tip" else name, controller="ida-pbc", q0=q0,
                               t_final=40.0, dt=0.005)
        label = f"{name} (the paper's)" if name == "affine-tip" else name
        settle = f"settles {traj.settle_time:.2f} s" if traj.reached else "not settled by 40 s"
        ax_err.semilogy(traj.t, np.max(np.abs(traj.q - traj.q_d), axis=1), label=f"{label}: {settle}")
        rows.append(f"| `{name}` | {settle} | {traj.peak_torque:.2f} N m |")
        early = traj.t <= 1.0
        ax_phi.plot(traj.t[early], traj.q[early] @ np.asarray(info.A), label=label)
        early = traj.t <= 0.3
        ax_tau.plot(traj.t[early], traj.tau[early], label=label)
    ax_err.axhline(traj.settle_tol, color="k", lw=0.8, ls=":", label=f"settling band {traj.settle_tol:g} rad")
    ax_err.set(xlabel="t [s]", ylabel=r"$\max_i |\theta_i - \theta_{d,i}|$ [rad]",
               title="IDA-PBC (21), Table I's k = 1 gains, from theta0 = 0.5")
    ax_phi.set(xlabel="t [s]", ylabel=r"tip angle $\phi(1) = A^T q$ [rad]",
               title="the actuated coordinate, first 1 s")
    ax_tau.set(xlabel="t [s]", ylabel=r"$\tau$ [N m]",
               title=r"torque, first 0.3 s ($\tau(0) = -(K_B K_P - k/2) A^T q_0$ for all)")
    for ax in (ax_err, ax_phi, ax_tau):
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.savefig(FIGURE, dpi=120)
    plt.close(fig)
    return rows


if __name__ == "__main__":
    raise SystemExit(main())
