"""Controllers of one's own, timed: a CasADi law compiled at run time (``sipctl.Law``) and a
Python callable ``tau(t, x)`` on SciPy, against the built-in generated IDA-PBC, on Table I
test 2 (10 s from the left equilibrium), all measured side by side in one run.

    python -m benchmarks.laws [--repeats 3] [--out benchmarks/laws.md]

The law is IDA-PBC's eq. (21) written by hand, so every path integrates the same closed loop;
the error of each is its largest state difference over the run against a tight reference
(SciPy Radau at rtol = atol = 1e-12 on the generated closed loop). The compile is timed in a
fresh temporary cache (what a user's first run of a new law pays; later runs load it).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def ida_pbc_by_hand(q, dq, q_d, g, model):
    """Eq. (21) as a CasADi expression."""
    e = (q[0] - q_d[0]) + (q[1] - q_d[1]) / 2
    return (-g["K_B"] * g["K_P"] * e + model.k * (q[0] / 2 + q[1] / 4)
            - g["K_V"] / g["K_B"] * (dq[0] + dq[1] / 2))


def tau_21(t, x):
    """Eq. (21) as a plain Python function, Table I test 2's gains (K_B, K_P, K_V) = (10, 25, 1)."""
    q0, q1, d0, d1 = x
    return -10.0 * 25.0 * (q0 + q1 / 2) + (q0 / 2 + q1 / 4) - 1.0 / 10.0 * (d0 + d1 / 2)


def median_time(fn, repeats: int):
    times, result = [], None
    for _ in range(repeats):
        start = time.perf_counter()
        result = fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times), result


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.laws", description=__doc__)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "laws.md")
    args = parser.parse_args(argv)

    import sipctl
    from sipctl import laws
    from sipctl.model import generated

    scenario, T = "table1-2", 10.0  # Table I test 2, its first 10 s (the preset runs 60 s)
    ref = sipctl.simulate(scenario, t_final=T, integrator="scipy-radau", rtol=1e-12, atol=1e-12)
    rows = []

    def row(name: str, seconds: float, traj, note: str = "") -> None:
        err = float(np.max(np.abs(traj.x - ref.x)))
        rows.append((name, seconds, err, note))
        print(f"{name}: {seconds:.4g} s, error {err:.2g} {note}", file=sys.stderr)

    t_builtin, tr = median_time(lambda: sipctl.simulate(scenario, t_final=T), args.repeats)
    row("built-in ida-pbc (generated C, radau)", t_builtin, tr)

    with tempfile.TemporaryDirectory() as cache:
        os.environ["SIPCTL_CACHE"] = cache
        law = laws.Law("bench_ida_by_hand", ("K_B", "K_P", "K_V"), ida_pbc_by_hand, defaults=(10, 25, 1))
        start = time.perf_counter()
        functions = laws.closed_loop_functions(law)
        t_build = time.perf_counter() - start
        start = time.perf_counter()
        compiled = generated.runtime_library(law.namespace, functions)
        t_compile = time.perf_counter() - start
        start = time.perf_counter()
        generated.runtime_library(law.namespace, functions)
        t_load = time.perf_counter() - start
        laws._compiled.cache_clear()
        laws.compile_law(law)
        t_law, tr = median_time(lambda: sipctl.simulate(scenario, t_final=T, controller=law), args.repeats)
        row("sipctl.Law, compiled at run time (radau)", t_law, tr)
        # the same functions on CasADi's virtual machine (no compiler)
        vm = {f.name(): f for f in functions}
        generated.register(law.namespace, vm)
        t_vm, tr = median_time(lambda: sipctl.simulate(scenario, t_final=T, controller=law), 1)
        row("sipctl.Law on CasADi's virtual machine (radau)", t_vm, tr, "(1 repeat)")
        generated.register(law.namespace, compiled)
        del os.environ["SIPCTL_CACHE"]

    for integrator in ("scipy-radau", "scipy-lsoda", "scipy-bdf"):
        def run(i=integrator):
            return sipctl.simulate(scenario, t_final=T, controller=tau_21, integrator=i)

        t_py, tr = median_time(run, args.repeats)
        row(f"Python callable tau(t, x) ({integrator})", t_py, tr, f"({tr.stats['nfev']} calls)")

    lines = [
        "# Benchmarks: controllers of one's own",
        "",
        f"Command: `python -m benchmarks.laws --repeats {args.repeats}` ({time.strftime('%Y-%m-%d %H:%M')}). "
        "Table I test 2, 10 s from the left equilibrium, IDA-PBC's eq. (21) on every row (by hand on all "
        "but the first), rtol = atol = 1e-6 (the default); medians over the repeats. Error: the largest "
        "state difference over the run against SciPy Radau at 1e-12 on the generated closed loop. "
        f"Machine: {os.cpu_count()} cores, shared (load average at the end "
        f"{os.getloadavg()[0]:.2f}).",
        "",
        "| path | time (s) | x built-in | error | |",
        "|---|---|---|---|---|",
    ]
    for name, seconds, err, note in rows:
        lines.append(f"| {name} | {seconds:.4g} | {seconds / t_builtin:.3g} | {err:.2g} | {note} |")
    lines += [
        "",
        f"A new law's first use: building its CasADi functions {t_build:.2f} s, generating and compiling "
        f"their C {t_compile:.1f} s (in a fresh cache; -O2, with GCC -flto=auto), loading it from the "
        "cache afterwards "
        f"{t_load:.2f} s.",
        "",
    ]
    args.out.write_text("\n".join(lines))
    print(f"wrote {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
