"""The NMPC's time per solve against its sampling period, and real-time iteration against the same
problem solved to convergence at every sample (the baseline), side by side in one run.

    python -m benchmarks.nmpc [--t-final 6] [--out benchmarks/nmpc.md]

Both runs: Table I test 1 (``[pi/4, -pi/4]``, ``k = 1``) at 100 Hz with the default problem
(:class:`sipctl.ocp.nmpc.NMPCSettings`: 1 s horizon on 10 intervals). The fast path is the
default, one SQP step per sample (RTI); beside it the same NLP solved by up to 100 SQP steps
per sample, and IPOPT to convergence at every sample (the baseline: what one would write first).
Accuracy: the largest state difference between the fast and the baseline's closed loops, and
their settling times and ``int tau^2 dt``.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.nmpc", description=__doc__)
    parser.add_argument("--t-final", type=float, default=6.0)
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "nmpc.md")
    args = parser.parse_args(argv)

    from sipctl.ocp.nmpc import NMPC, NMPCSettings
    from sipctl.params import PhysicalParams
    from sipctl.simulation.runner import simulate

    start = (np.pi / 4, -np.pi / 4)
    rows, runs = [], []
    cases = (("real-time iteration (sqpmethod + qrqp, 1 SQP step per sample: the default)",
              NMPCSettings()),
             ("sqpmethod + qrqp to convergence (up to 100 SQP steps per sample)",
              NMPCSettings(iterations=100)),
             ("IPOPT to convergence, warm-started: the baseline", NMPCSettings(solver="ipopt")))
    for label, settings in cases:
        t0 = time.perf_counter()
        tr = simulate(NMPC(settings), PhysicalParams(), start, t_final=args.t_final)
        wall = time.perf_counter() - t0
        s = tr.stats["nmpc"]["solve_time_s"]
        runs.append((tr, s))
        rows.append((label, s, tr, wall))
        print(f"{label}: median {1e3 * s['median']:.3g} ms, p99 {1e3 * s['p99']:.3g} ms, max "
              f"{1e3 * s['max']:.3g} ms, settles {tr.settle_time}", flush=True)
    fast, base = runs[0], runs[-1]
    nq = 2
    dq = float(np.max(np.abs(fast[0].x[:, :nq] - base[0].x[:, :nq])))
    dv = float(np.max(np.abs(fast[0].x[:, nq:] - base[0].x[:, nq:])))
    ratio = base[1]["median"] / fast[1]["median"]
    peak = float(np.max(np.abs(base[0].x[:, nq:])))
    lines = ["# Benchmarks: NMPC", "",
             f"Command: `python -m benchmarks.nmpc --t-final {args.t_final:g}` "
             f"({time.strftime('%Y-%m-%d %H:%M')}). "
             f"Table I test 1 (`[pi/4, -pi/4]`, k = 1), {args.t_final:g} s at 100 Hz (period 10 ms), the "
             "default problem (1 s horizon, 10 intervals, Q = diag(10, 10, 1, 1), R = 1, LQR terminal cost), "
             "sqpmethod + qrqp. Times: the CasADi solver call of each sample (wall clock); the first sample "
             "of each is solved to convergence. Machine: "
             f"{os.cpu_count()} cores, shared (load average at the end {os.getloadavg()[0]:.2f}).", "",
             "| NMPC | median [ms] | p99 [ms] | max [ms] | first [ms] | samples over 10 ms | real-time | "
             "settles [s] | int tau^2 dt | run [s] |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for label, s, tr, wall in rows:
        lines.append(f"| {label} | {1e3 * s['median']:.3g} | {1e3 * s['p99']:.3g} | {1e3 * s['max']:.3g} | "
                     f"{1e3 * s['first']:.3g} | {s['over_period']} | {'yes' if s['real_time'] else 'no'} | "
                     f"{tr.settle_time} | {tr.effort:.5g} | {wall:.2f} |")
    lines += ["", f"Real-time iteration is {ratio:.3g}x faster per sample (median) than the IPOPT baseline; "
              f"their closed loops differ by at most {dq:.2g} rad in the angles and {dv:.2g} rad/s in the "
              f"rates (largest difference over the run; the rates reach {peak:.3g} rad/s)."]
    args.out.write_text("\n".join(lines) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
