"""``python -m benchmarks`` (``make bench``): sipctl against the plain SciPy baseline.

Measures, in one run, medians over ``--repeats``: (1) one 10 s closed-loop trajectory for
``table1-2``, ``fig5-pd``, ``fig5-fl`` on both sides, each checked against a tight reference
(SciPy Radau at rtol = atol = 1e-12 on the generated right-hand side), with sipctl's per-run
breakdown (right-hand sides, Jacobians, Newton iterations, steps; time in the generated driver
and around it; the cost of the function evaluations alone, the limit of the method); (2) the
basin sweep, ``--grid`` x ``--grid`` starts, 10 s each, with an accuracy check on a subset;
(3) ``sipctl simulate --scenario table1-2 --json`` as a whole process, warm cache, and its
pieces; (4) ``make derive`` wall time. Prints the ratios and writes ``benchmarks/results.md``
(with ``benchmarks/levers.md``, the record of what was tried). Times are reported, never
asserted.
"""

from __future__ import annotations

import argparse
import inspect
import os
import platform
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from importlib import metadata
from pathlib import Path

import numpy as np

from benchmarks import baseline
from sipctl.model import generated
from sipctl.model.calls import BufferedCall
from sipctl.model.catalogue import controller
from sipctl.params import PhysicalParams
from sipctl.simulation import radau
from sipctl.simulation.runner import simulate
from sipctl.sweeps.basin_of_attraction import basin

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = {"table1-2": ("ida-pbc", (10.0, 25.0, 1.0)), "fig5-pd": ("pd", (3.0, 0.01)),
             "fig5-fl": ("fl", (1.0, 1.0))}
# the baseline's candidates, cheapest first within a method; the fastest that meets 1e-6 wins
CANDIDATES = [("LSODA", 1e-6), ("LSODA", 1e-7), ("LSODA", 1e-8), ("LSODA", 1e-9), ("LSODA", 1e-10),
              ("BDF", 1e-7), ("BDF", 1e-8), ("BDF", 1e-9), ("Radau", 1e-6), ("Radau", 1e-7),
              ("Radau", 1e-8), ("Radau", 1e-9)]
TARGET_ERROR = 1e-6


def timed(fn):
    t = time.perf_counter()
    out = fn()
    return time.perf_counter() - t, out


def machine() -> dict:
    cpu = "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    versions = {name: metadata.version(name) for name in ("numpy", "scipy", "casadi")}
    return {"nproc": os.cpu_count(), "cpu": cpu, "python": platform.python_version(),
            "platform": platform.platform(), "versions": versions,
            "loadavg_start": os.getloadavg(),
            "openblas": {k: os.environ.get(k) for k in ("OPENBLAS_CORETYPE", "OPENBLAS_L2_SIZE",
                                                         "OPENBLAS_NUM_THREADS")}}


SIPCTL_CANDIDATES = (1e-6, 1e-5, 1e-4)  # sipctl calibrated like the baseline: fastest within 1e-6


def unit_costs(ctrl, params, states: np.ndarray, repeats: int = 5) -> dict:
    """Microseconds per evaluation, in generated C, of the closed loop ``xdot_<c>`` and of
    ``closed_loop_jacobian_<c>`` (xdot and d qdd/dx), mapped over ``states`` (n, 4)."""
    n = len(states)
    out = {}
    for key, fname in (("rhs_us", f"xdot_{ctrl.name}"), ("jacobian_us", f"closed_loop_jacobian_{ctrl.name}")):
        call = BufferedCall(generated.function(fname).map(n))
        args = (states.ravel(), np.zeros(2 * n), np.tile(params.vector(), n), np.tile(ctrl.gains.vector(), n),
                np.tile(params.vector(), n))
        call(*args)
        out[key] = 1e6 * min(timed(lambda c=call, a=args: c(*a))[0] for _ in range(repeats)) / n
    return out


def driver_time(ctrl, params, rtol: float, repeats: int) -> float:
    """Seconds inside the generated driver alone for the run ``simulate()`` makes (the same
    ``integrate_radau_<c>`` calls, without dense output, torques or bookkeeping)."""
    call = BufferedCall(ctrl.function("integrate_radau"))
    args = ([0.0, 0.0], params.vector(), ctrl.gains.vector(), params.vector())

    def once() -> None:
        s = radau.initial_state(0.0, 1e-4, [*baseline.Q_LEFT, 0.0, 0.0])
        while s[0] < 10.0 * (1 - 1e-12):
            S, _ = call(s, 10.0, [rtol, rtol], *args)
            s = S[-radau.STATE_SIZE:].copy()
    once()
    return statistics.median(timed(once)[0] for _ in range(repeats))


def single(name: str, repeats: int, log) -> dict:
    ctrl_name, gains = SCENARIOS[name]
    ctrl, params = controller(ctrl_name), PhysicalParams()
    t_ref, ref = timed(lambda: simulate(ctrl, params, baseline.Q_LEFT, integrator="scipy-radau",
                                        rtol=1e-12, atol=1e-12))
    x_ref = ref.x[-1]
    rtol_default = inspect.signature(simulate).parameters["rtol"].default
    mine = {}
    for tol in SIPCTL_CANDIDATES:
        runs = [simulate(ctrl, params, baseline.Q_LEFT, rtol=tol, atol=tol) for _ in range(repeats + 1)][1:]
        mine[tol] = (statistics.median(tr.wall_time_s for tr in runs), runs[-1],
                     float(np.max(np.abs(runs[-1].x[-1] - x_ref))))
        log(f"    sipctl rtol=atol={tol:g}: {mine[tol][0] * 1e3:.2f} ms, end-state error {mine[tol][2]:.1e}")
    fast_tol = min((t for t in mine if mine[t][2] <= TARGET_ERROR), key=lambda t: mine[t][0])
    t_ours, tr, ours_err = mine[rtol_default]
    chosen = None
    for method, tol in CANDIDATES:  # calibrate the baseline: fastest setting within 1e-6
        dt, sol = timed(lambda m=method, t=tol: baseline.simulate(ctrl_name, gains=gains, method=m,
                                                                 rtol=t, atol=t))
        err = float(np.max(np.abs(sol.y[:, -1] - x_ref)))
        log(f"    baseline {method} rtol=atol={tol:g}: {dt:.2f} s, end-state error {err:.1e}")
        if err <= TARGET_ERROR and (chosen is None or dt < chosen[2]):
            chosen = (method, tol, dt, err)
    if chosen is None:
        raise RuntimeError(f"{name}: no baseline setting reached {TARGET_ERROR:g}")
    method, tol = chosen[:2]
    base = [timed(lambda: baseline.simulate(ctrl_name, gains=gains, method=method, rtol=tol, atol=tol))
            for _ in range(repeats)]
    base_sol = base[-1][1]
    base_err = float(np.max(np.abs(base_sol.y[:, -1] - x_ref)))
    t_base = statistics.median(dt for dt, _ in base)
    st = tr.stats
    unit = unit_costs(ctrl, params, tr.x)
    t_driver = driver_time(ctrl, params, rtol_default, repeats)
    limit = 1e-6 * (st["rhs_evaluations"] * unit["rhs_us"] + st["jacobians"] * unit["jacobian_us"])
    lsoda_limit = 1e-6 * base_sol.nfev * unit["rhs_us"]  # its nfev includes the FD Jacobians
    return {"scenario": name, "reference_s": t_ref, "sipctl_s": t_ours, "sipctl_error": ours_err,
            "sipctl_rtol": rtol_default, "sipctl_fast_rtol": fast_tol, "sipctl_fast_s": mine[fast_tol][0],
            "sipctl_fast_error": mine[fast_tol][2],
            "stats": {k: st[k] for k in ("accepted", "rejected", "newton_iterations", "rhs_evaluations",
                                         "jacobians", "calls")},
            "driver_s": t_driver, "unit": unit, "limit_s": limit,
            "baseline_nfev": int(base_sol.nfev), "baseline_njev": int(base_sol.njev),
            "lsoda_count_limit_s": lsoda_limit,
            "baseline_s": t_base, "baseline_error": base_err,
            "baseline_setting": f"solve_ivp {method}, rtol = atol = {tol:g}, FD Jacobian",
            "ratio": t_base / t_ours, "ratio_fast": t_base / mine[fast_tol][0]}


def basin_sweep(n: int, subset: int, log) -> dict:
    """``sipctl.sweeps.basin_of_attraction``: ``n`` x ``n`` starts over its default range, IDA-PBC, 10 s each,
    default tolerance; accuracy checked on ``subset`` random starts against single runs at
    1e-11; the baseline (``solve_ivp`` looped) measured on the subset and extrapolated."""
    ctrl, params = controller("ida-pbc"), PhysicalParams()
    cpu0 = resource.getrusage(resource.RUSAGE_SELF)
    t_ours, res = timed(lambda: basin(ctrl, params, grid=(n, n), t_final=10.0))
    cpu1 = resource.getrusage(resource.RUSAGE_SELF)
    cpu = (cpu1.ru_utime - cpu0.ru_utime) + (cpu1.ru_stime - cpu0.ru_stime)
    th0, th1 = np.meshgrid(res.th0, res.th1, indexing="ij")
    starts = np.column_stack([th0.ravel(), th1.ravel()])
    pick = np.random.default_rng(0).choice(len(starts), subset, replace=False)
    method, tol = "LSODA", 1e-9  # the baseline's table1-2 setting
    times, errs, base_errs = [], [], []
    for i in pick:
        dt, sol = timed(lambda i=i: baseline.simulate("ida-pbc", q0=starts[i], method=method,
                                                     rtol=tol, atol=tol))
        times.append(dt)
        ref = simulate(ctrl, params, starts[i], rtol=1e-11, atol=1e-11)
        base_errs.append(float(np.max(np.abs(sol.y[:, -1] - ref.x[-1]))))
        errs.append(abs(res.final_error.ravel()[i] - float(np.max(np.abs(ref.x[-1, :2])))))
    t_base = float(np.mean(times)) * n * n
    log(f"    baseline: {subset} of {n * n} runs measured ({np.sum(times):.1f} s), extrapolated")
    return {"n": n * n, "grid": n, "sipctl_s": t_ours, "sipctl_per_s": n * n / t_ours, "cpu_s": cpu,
            "baseline_s_extrapolated": t_base, "baseline_per_s": n * n / t_base, "subset": subset,
            "baseline_setting": f"solve_ivp {method}, rtol = atol = {tol:g}",
            "max_error_subset": float(np.max(errs)), "baseline_max_error_subset": float(np.max(base_errs)),
            "ratio": t_base / t_ours, "reached": int(res.reached.sum()),
            "status_counts": np.bincount(res.status.ravel(), minlength=4).tolist()}


def startup(repeats: int) -> dict:
    """``sipctl simulate --scenario table1-2 --json`` as a whole process (warm caches), and the
    pieces it is made of: the interpreter, ``import numpy``, ``import casadi``, the CLI's imports."""
    py = sys.executable
    cli = [py, "-m", "sipctl", "simulate", "--scenario", "table1-2", "--json"]
    subprocess.run(cli, capture_output=True, cwd=ROOT, check=True)  # warm the caches

    def median(cmd) -> float:
        def once():
            return subprocess.run(cmd, capture_output=True, cwd=ROOT, check=True)
        return statistics.median(timed(once)[0] for _ in range(repeats))
    pieces = {"python -c pass": [py, "-c", "pass"], "import numpy": [py, "-c", "import numpy"],
              "import numpy, casadi": [py, "-c", "import numpy, casadi"],
              "import sipctl.cli, sipctl.settings": [py, "-c", "import sipctl.cli, sipctl.settings"]}
    return {"command": "python -m sipctl simulate --scenario table1-2 --json", "median_s": median(cli),
            "pieces": {k: median(v) for k, v in pieces.items()}}


def derive_time() -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        t = time.perf_counter()
        proc = subprocess.run([sys.executable, "-m", "derive", "--out", tmp], cwd=ROOT,
                              capture_output=True, text=True)
        return {"wall_s": time.perf_counter() - t, "ok": proc.returncode == 0,
                "tail": proc.stdout.strip().splitlines()[-1:] if proc.stdout else []}


def write(results: dict, path: Path) -> None:
    m = results["machine"]
    lines = ["# Benchmarks: sipctl against a plain NumPy/SciPy baseline", "",
             f"Command: `{results['command']}` ({results['date']}, {results['total_s']:.0f} s). "
             "Medians over the repeats; every time is measured on this run, none is asserted.", "",
             f"Machine: {m['nproc']} cores, {m['cpu']}; Python {m['python']}, "
             + ", ".join(f"{k} {v}" for k, v in m["versions"].items())
             + f"; load average at start {m['loadavg_start'][0]:.2f} (other processes on the machine "
             "share its 2 cores and slow both sides). OPENBLAS variables: "
             + (", ".join(f"{k}={v}" for k, v in m["openblas"].items() if v) or "none set") + ".", "",
             "## 1. One 10 s closed-loop trajectory from the left equilibrium (k = 1)", "",
             "Reference: SciPy Radau, rtol = atol = 1e-12, on the generated right-hand side and Jacobian. "
             "The baseline is calibrated each run: the fastest of its candidate settings whose end state is "
             "within 1e-6 of the reference. sipctl: `simulate()` with its defaults (rtol = atol = 1e-6), and "
             "calibrated the same way over rtol = atol in {1e-6, 1e-5, 1e-4} (the last two columns).", "",
             "| scenario | sipctl default (s) | error | baseline (s) | error | baseline setting | ratio "
             "| sipctl calibrated (s) | ratio |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in results["single"]:
        lines.append(f"| {r['scenario']} | {r['sipctl_s']:.4f} | {r['sipctl_error']:.1e} | "
                     f"{r['baseline_s']:.3f} "
                     f"| {r['baseline_error']:.1e} | {r['baseline_setting']} | **{r['ratio']:.0f}x** "
                     f"| {r['sipctl_fast_s']:.4f} (rtol {r['sipctl_fast_rtol']:g}, error "
                     f"{r['sipctl_fast_error']:.1e}) | **{r['ratio_fast']:.0f}x** |")
    lines += ["", "Target: >= 100x. Per-run breakdown of sipctl's default run (counts from the generated "
              "driver's records; unit costs measured on the run's own states in generated C):", "",
              "| scenario | accepted / rejected steps | Newton iterations | RHS evaluations | Jacobians "
              "| Newton matrices formed | RHS (us) | Jacobian (us) | in the C driver (s) | rest of "
              "`simulate()` (s) "
              "| evaluations alone (s) | LSODA's nfev at our RHS cost (s) |",
              "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in results["single"]:
        st, u = r["stats"], r["unit"]
        lines.append(f"| {r['scenario']} | {st['accepted']} / {st['rejected']} | {st['newton_iterations']} "
                     f"| {st['rhs_evaluations']} | {st['jacobians']} | {st['accepted'] + st['rejected']} "
                     f"| {u['rhs_us']:.2f} | {u['jacobian_us']:.2f} | {r['driver_s']:.4f} "
                     f"| {max(0.0, r['sipctl_s'] - r['driver_s']):.4f} | {r['limit_s']:.4f} "
                     f"| {r['lsoda_count_limit_s']:.4f} ({r['baseline_nfev']} RHS) |")
    lines += ["", "\"Newton matrices formed\": one per attempt, the real and the complex 2 x 2 Schur "
              "systems of the eigenbasis solve (closed form, no pivoting; there is no LU to reuse). "
              "\"Evaluations alone\" is RHS x its cost + Jacobians x theirs: what this method's function "
              "evaluations cost with nothing else, the limit of Radau IIA at these step counts. The last "
              "column is the limit of a method that needed only LSODA's evaluations (the baseline's count at "
              "its calibrated setting, finite-difference Jacobians included) at sipctl's cost per RHS. The "
              "unit costs come from a mapped call of the generated function over the run's own states, "
              "which adds the map's per-call overhead: an upper bound, which can exceed the driver's own "
              "time."]
    b = results["basin"]
    lines += ["", f"## 2. Basin sweep: {b['grid']} x {b['grid']} starts, IDA-PBC, 10 s each", "",
              "sipctl: `sipctl.sweeps.basin(..., grid=(n, n), t_final=10)` with its default tolerance "
              "(rtol = atol = 1e-6), generated `integrate_batch_ida_pbc` (64 runs x 250 attempts per C "
              "call, 2 "
              "threads; lanes refill as runs finish, padding costs nothing). Baseline: `solve_ivp` "
              "looped over "
              f"single runs, {b['baseline_setting']}; measured on {b['subset']} random starts and "
              f"extrapolated.",
              "", "| | trajectories / s | time for all (s) |", "|---|---|---|",
              f"| sipctl basin | {b['sipctl_per_s']:.0f} | {b['sipctl_s']:.1f} |",
              f"| baseline looped | {b['baseline_per_s']:.2f} | {b['baseline_s_extrapolated']:.0f} "
              f"(extrapolated) |",
              "", f"Ratio: **{b['ratio']:.0f}x**. Target: 10,000 runs in < 30 s: "
              f"**{'met' if b['sipctl_s'] < 30 and b['n'] >= 10000 else 'missed'}** "
              f"({b['sipctl_s']:.1f} s for "
              f"{b['n']}). Accuracy on the subset: the sweep's final error |q(10)| against single runs at "
              f"rtol = atol = 1e-11 differs by at most {b['max_error_subset']:.1e} (the baseline's end "
              f"states by "
              f"{b['baseline_max_error_subset']:.1e}). Status counts (pending, ok, diverged, failed): "
              f"{b['status_counts']}; settled within 0.05 rad by 10 s: {b['reached']}. CPU time of the "
              f"process during the sweep: {b['cpu_s']:.1f} s, {b['cpu_s'] / b['sipctl_s']:.2f} x the wall "
              "time (2.0 when the batch's two threads each have a core; less when other processes hold one).",
              "", "## 3. Start-up and derivation", "",
              f"- `{results['startup']['command']}` as a whole process, warm caches: "
              f"**{results['startup']['median_s']:.2f} s** (median; target <= 0.3 s). Its pieces, each a "
              "process of its own: "
              "" + ", ".join(f"`{k}` {v:.2f} s" for k, v in results["startup"]["pieces"].items())
              + ".",
              f"- `make derive` (`python -m derive --out <tmp>`, proofs + code generation): "
              f"{results['derive']['wall_s']:.1f} s (ok: {results['derive']['ok']}).", ""]
    if results.get("notes"):
        lines += ["## Notes on this run", "", *results["notes"], ""]
    levers = ROOT / "benchmarks" / "levers.md"
    if levers.is_file():
        lines += [levers.read_text().rstrip(), ""]
    path.write_text("\n".join(lines))


def notes(results: dict) -> list[str]:
    """Plain words on the targets that were missed, and by how much (from this run)."""
    out = []
    for r in results["single"]:
        if r["ratio"] < 100:
            need = r["baseline_s"] / 100
            out.append(f"- {r['scenario']}: {r['ratio']:.0f}x at the default tolerance, "
                       f"{r['ratio_fast']:.0f}x "
                       f"calibrated; 100x needs {need * 1e3:.2f} ms against {r['sipctl_s'] * 1e3:.2f} ms "
                       f"({r['sipctl_s'] / need:.1f}x too slow). Of that, {r['driver_s'] * 1e3:.2f} ms "
                       f"is the "
                       f"generated driver, whose function evaluations alone cost "
                       f"{r['limit_s'] * 1e3:.2f} ms.")
    b = results["basin"]
    if b["sipctl_s"] >= 30 or b["n"] < 10000:
        out.append(f"- Basin: {b['sipctl_s']:.1f} s for {b['n']} runs ({b['sipctl_per_s']:.0f} runs/s; "
                   "the target needs 333 runs/s).")
    if results["startup"]["median_s"] > 0.3:
        out.append(f"- Start-up: {results['startup']['median_s']:.2f} s against 0.3 s; the interpreter and "
                   "`import numpy` alone take the share shown above.")
    if results["machine"]["loadavg_start"][0] > 0.5:
        out.append("- Other processes were running on the 2 cores during this run (load average above): "
                   "all times, both sides, are inflated and noisy.")
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks", description=__doc__)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--grid", type=int, default=100, help="basin sweep: grid x grid starts")
    parser.add_argument("--subset", type=int, default=10, help="baseline runs measured for the basin")
    parser.add_argument("--skip-derive", action="store_true")
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results.md")
    args = parser.parse_args(argv)

    def log(msg: str) -> None:
        print(msg, flush=True)

    start = time.perf_counter()
    results = {"machine": machine(), "command": "make bench (python -m benchmarks "
               + " ".join(argv if argv is not None else sys.argv[1:]) + ")",
               "date": time.strftime("%Y-%m-%d %H:%M"), "single": []}
    for name in SCENARIOS:
        log(f"[{name}] one trajectory, {args.repeats} repeats")
        r = single(name, args.repeats, log)
        results["single"].append(r)
        log(f"  sipctl {r['sipctl_s']:.4f} s (error {r['sipctl_error']:.1e}), "
            f"baseline {r['baseline_s']:.2f} s "
            f"(error {r['baseline_error']:.1e}, {r['baseline_setting']}): {r['ratio']:.0f}x")
    log(f"[basin] {args.grid} x {args.grid} starts")
    results["basin"] = basin_sweep(args.grid, args.subset, log)
    b = results["basin"]
    log(f"  sipctl {b['sipctl_s']:.1f} s ({b['sipctl_per_s']:.0f} runs/s), baseline "
        f"{b['baseline_per_s']:.2f} runs/s (extrapolated): {b['ratio']:.0f}x")
    log("[start-up]")
    results["startup"] = startup(args.repeats)
    log(f"  {results['startup']['command']}: {results['startup']['median_s']:.2f} s")
    if args.skip_derive:
        results["derive"] = {"wall_s": float("nan"), "ok": None}
    else:
        log("[derive] python -m derive --out <tmp>")
        results["derive"] = derive_time()
        log(f"  {results['derive']['wall_s']:.1f} s")
    results["total_s"] = time.perf_counter() - start
    results["notes"] = notes(results)
    write(results, args.out)
    log(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
