"""``python -m benchmarks.variants [NAME=VALUE ...]``: one Table I test 2 run (10 s, IDA-PBC,
rtol = atol = 1e-6) on a variant of the generated driver, built at run time by
:func:`sipctl.simulation.radau.radau5_attempt` from the generated closed loop (``xdot_ida_pbc`` and
``closed_loop_jacobian_ida_pbc``, serialised) with module constants of :mod:`sipctl.simulation.radau`
overridden (``THET=0.1``, ``NEWTON_TOL=10``, ...), compiled alone with ``$CC $CFLAGS``
(default ``-O2``). Prints the counts (attempts, accepted, Newton iterations, RHS, Jacobians),
the end-state error against SciPy Radau at 1e-12 and the time in the driver.

``--callgrind`` runs the same under ``valgrind --tool=callgrind`` and prints the instructions
executed inside the driver, the measure used in ``benchmarks/levers.md`` (reproducible on a
shared machine, where wall time is not).
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import casadi as ca
import numpy as np

from benchmarks import baseline
from sipctl.model import generated
from sipctl.model.calls import BufferedCall
from sipctl.simulation import radau

P = [1.0, 1.0, 0.1, 9.81, 0.1, 1.0, float("inf")]  # m l D g beta k, no actuator limit


def build(overrides: dict[str, str], folder: Path) -> ca.Function:
    for key, value in overrides.items():
        setattr(radau, key, type(getattr(radau, key))(value))
    radau._kernels.cache_clear()
    xdot = generated.load("xdot_ida_pbc", "serialized")
    jac = generated.load("closed_loop_jacobian_ida_pbc", "serialized")
    attempt = radau.radau5_attempt(xdot, "radau_attempt_ida_pbc", jac)
    drv = radau._integrate(attempt, "integrate_radau_ida_pbc")
    cg = ca.CodeGenerator("variant.c", {"with_header": False})
    cg.add(drv)
    cg.generate(str(folder) + "/")
    flags = os.environ.get("CFLAGS", "-O2").split()
    cc = generated.find_compiler() or "cc"
    source, lib = str(folder / "variant.c"), str(folder / "variant.so")
    subprocess.run([cc, *flags, "-shared", "-fPIC", source, "-o", lib, "-lm"], check=True)
    return ca.external("integrate_radau_ida_pbc", str(folder / "variant.so"))


def run(fn: ca.Function) -> tuple[np.ndarray, np.ndarray]:
    call = BufferedCall(fn)
    s = radau.initial_state(0.0, 1e-4, [*baseline.Q_LEFT, 0.0, 0.0])
    counts = np.zeros(5)
    while s[0] < 10.0 * (1 - 1e-12):
        S, R = call(s, 10.0, [1e-6, 1e-6], [0.0, 0.0], P, [10.0, 25.0, 1.0], P)
        R = R.reshape(len(radau.RECORD), -1, order="F")
        counts += [np.count_nonzero(R[2] > 0), np.count_nonzero(R[0] > 0.5), *R[-3:].sum(axis=1)]
        s = S[-radau.STATE_SIZE:].copy()
    return s[2:6], counts


def main(argv: list[str]) -> int:
    overrides = dict(a.split("=", 1) for a in argv if "=" in a)
    if "--callgrind" in argv:
        with tempfile.TemporaryDirectory() as tmp:
            out = Path(tmp) / "cg.out"
            cmd = ["valgrind", "--tool=callgrind", "--toggle-collect=integrate_radau_*",
                   f"--callgrind-out-file={out}", sys.executable, "-m", "benchmarks.variants", "--once",
                   *[a for a in argv if a != "--callgrind"]]
            subprocess.run(cmd, check=True, capture_output=True)
            total = [ln for ln in subprocess.run(["callgrind_annotate", str(out)], capture_output=True,
                                                 text=True).stdout.splitlines() if "PROGRAM TOTALS" in ln]
            print(f"{overrides or 'default'}: {total[0].split()[0]} instructions inside the driver")
        return 0
    with tempfile.TemporaryDirectory() as tmp:
        fn = build(overrides, Path(tmp))
        x, counts = run(fn)
        if "--once" in argv:
            return 0
        times = []
        for _ in range(10):
            t = time.perf_counter()
            run(fn)
            times.append(time.perf_counter() - t)
    from sipctl.model.catalogue import controller
    from sipctl.params import PhysicalParams
    from sipctl.simulation.runner import simulate
    ref = simulate(controller("ida-pbc"), PhysicalParams(), baseline.Q_LEFT, integrator="scipy-radau",
                   rtol=1e-12, atol=1e-12)
    tried, acc, newton, rhs, jac = counts.astype(int)
    print(f"{overrides or 'default'}: attempts {tried}, accepted {acc}, Newton iterations {newton}, "
          f"RHS {rhs}, "
          f"Jacobians {jac}; end-state error {np.max(np.abs(x - ref.x[-1])):.1e}; driver "
          f"{min(times) * 1e3:.2f} ms (min of 10)")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
