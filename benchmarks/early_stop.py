"""``python -m benchmarks.early_stop`` (``make bench``): exact early stops against full runs (issue 23).

The README's basin sweep (``sipctl sweep basin --grid 100 100``: 10,000 starts at rest, 60 s
each, IDA-PBC with Table I's gains) run twice in one process, in alternating order per
``--k``: with early stops (:mod:`sipctl.simulation.certificate`) and with ``early_stop=False``.
Checks that ``reached``, the settling time and ``status`` are identical for every start (exits 1
if not), and reports how many runs stopped early, the simulated time not integrated, the step
attempts and the wall times side by side. Writes ``benchmarks/early_stop.md``. Times are
reported, never asserted.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

from sipctl.model.catalogue import controller
from sipctl.params import PhysicalParams
from sipctl.sweeps.basin_of_attraction import basin

OUT = Path(__file__).with_name("early_stop.md")


def measure(k: float, grid: int, t_final: float) -> dict:
    """Both sweeps at stiffness ``k`` (Table I's gains for it), the full one first."""
    params = PhysicalParams(k=k)
    ctrl = controller("ida-pbc", None, params)
    runs = {}
    for early in (False, True):
        t0, c0 = time.perf_counter(), time.process_time()
        res = basin(ctrl, params, grid=(grid, grid), t_final=t_final, early_stop=early)
        runs[early] = (res, time.perf_counter() - t0, time.process_time() - c0)
    (full, wall_f, cpu_f), (early, wall_e, cpu_e) = runs[False], runs[True]
    same = {"reached": bool(np.array_equal(full.reached, early.reached)),
            "time_to_reach": bool(np.array_equal(full.time_to_reach, early.time_to_reach, equal_nan=True)),
            "status": bool(np.array_equal(full.status, early.status))}
    summary = early.early_stop_summary()
    return {"k": k, "gains": list(ctrl.gains.values), "grid": grid, "t_final": t_final, "same": same,
            "reached": int(full.reached.sum()), "runs": grid * grid, "stopped": summary["stopped_early"],
            "saved_s": summary["simulated_s_saved"], "saved_fraction": summary["simulated_fraction_saved"],
            "wall_full": wall_f, "wall_early": wall_e, "cpu_full": cpu_f, "cpu_early": cpu_e,
            "c": (early.meta.get("certificate") or {}).get("c") if isinstance(early.meta.get("certificate"),
                                                                                dict) else None,
            "peak_differs": int(np.sum(np.abs(full.peak_torque - early.peak_torque) > 0))}


def render(rows: list[dict]) -> str:
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    lines = ["# Exact early stops (issue 23, point 1): `python -m benchmarks.early_stop`", "",
             f"One process, load average {load:.2f} at the end, 2 cores shared with other work. Each row: "
             "the basin sweep run in full (`early_stop=False`) and with early stops, same process; "
             "`reached`, settling time and `status` compared start by start.", "",
             "| k (gains) | starts, horizon | identical reached / settling / status | reached "
             "| stopped early | simulated time saved | wall full | wall early | saved "
             "| CPU full | CPU early |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        ident = " / ".join("yes" if r["same"][k] else "NO" for k in ("reached", "time_to_reach", "status"))
        gains = ", ".join(f"{v:g}" for v in r["gains"])
        lines.append(f"| {r['k']:g} ({gains}) | {r['runs']:,}, {r['t_final']:g} s "
                     f"| {ident} | {r['reached']:,} | {r['stopped']:,} | {r['saved_s']:,.0f} s "
                     f"({100 * r['saved_fraction']:.1f} %) | {r['wall_full']:.1f} s "
                     f"| {r['wall_early']:.1f} s "
                     f"| {100 * (1 - r['wall_early'] / r['wall_full']):.1f} % | {r['cpu_full']:.1f} s "
                     f"| {r['cpu_early']:.1f} s |")
    differs = ", ".join(f"{r['peak_differs']} (k = {r['k']:g})" for r in rows)
    lines += ["", "Peak torque of the stopped runs: over `[0, t_stop]` (a lower bound); it differed from "
              f"the full run's in {differs} runs.", ""]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.early_stop", description=__doc__)
    parser.add_argument("--grid", type=int, default=100, help="starts per axis (default 100: 10,000)")
    parser.add_argument("--t-final", type=float, default=60.0, help="horizon [s] (default 60, the README's)")
    parser.add_argument("--k", type=float, nargs="+", default=[1.0, 2.0], help="stiffnesses (default 1 2)")
    parser.add_argument("--out", type=Path, default=OUT)
    args = parser.parse_args(argv)
    rows = []
    for k in args.k:
        rows.append(measure(k, args.grid, args.t_final))
        print(rows[-1], flush=True)
    text = render(rows)
    args.out.write_text(text)
    print(text)
    return 0 if all(all(r["same"].values()) for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
