"""``python -m benchmarks.family`` (``make bench``): each member's controllers run (issue 21).

One run per member, start and controller (IDA-PBC, PD, FL with their default gains: Table I's
``k = 1`` row, Sec. IV-B's), ``t_final = "auto"`` on SciPy's Radau with the member's generated
closed loop and Jacobian, as ``sipctl simulate --model M --controller C --q0 ... --t-final auto``
runs it. Writes ``benchmarks/family.md``: the settling time and peak torque of each (the README's
table of the family's runs), the status and message of a run that fails, the steps and the wall
time (the member's C compiled before, so not in it). Times are reported, never asserted.
"""

from __future__ import annotations

import time
from pathlib import Path

import sipctl

OUT = Path(__file__).with_name("family.md")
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
    OUT.write_text("\n".join(lines + timing) + "\n")
    print(f"wrote {OUT}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
