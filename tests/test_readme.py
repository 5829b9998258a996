"""The README's Python examples run as written (issue 10: a notebook-style example that runs
as a test), and its numbers are what their commands give (issue 22, point 11)."""

import functools
import re
from collections.abc import Callable
from dataclasses import dataclass

import pytest

from tests.helpers import ROOT

README = ROOT / "README.md"


def python_blocks() -> list[str]:
    text = README.read_text()
    section = text[text.index("### From Python"):]
    section = section[:section.index("\n## ")]
    return re.findall(r"```python\n(.*?)```", section, re.S)


def test_the_readme_python_examples_run(tmp_path, monkeypatch):
    blocks = python_blocks()
    assert len(blocks) >= 2
    monkeypatch.chdir(tmp_path)
    # the Law example runs on CasADi's virtual machine here (its C compile, ~10 s, is timed by
    # benchmarks/laws.py; tests/test_laws.py holds the compile path)
    from sipctl.model import generated

    generated.backend()  # the built-in functions keep their backend (compiled C where there is a compiler)
    monkeypatch.setenv("SIPCTL_BACKEND", "serialized")
    namespace: dict = {}
    for block in blocks:  # one namespace, as in a notebook
        exec(compile(block, str(README), "exec"), namespace)
    assert (tmp_path / "pd.npz").is_file() and (tmp_path / "pd.params.json").is_file()


# --- The README's numbers (issue 22, point 11) ----------------------------------------------
#
# A number in the README that is a result comes from a command a test runs. Each claim below is
# an excerpt of the README with its numbers as fields, formatted to the precision the README
# prints them, and the cheap library call behind the command a user would type; the test fills
# the excerpt from a fresh computation and looks for it in the README (whitespace, line breaks
# included, collapsed), so a number that goes stale fails here with the line to fix. Numbers
# too costly to compute in the suite (benchmarks, timings, studies of minutes) say in the README
# which command and file hold them; the claims of MEASURED check that the file says the same.

def flat(text: str) -> str:
    return " ".join(text.split())


@dataclass(frozen=True)
class Claim:
    name: str
    command: str                  # what a user types to get these numbers
    excerpt: str                  # README text, numbers as str.format fields
    values: Callable[[], dict]    # the library call behind the command


@functools.cache
def run(scenario: str, lqr: bool = False, tau_max: float | None = None):
    """The preset to 60 s (``lqr``: under the LQR design of ``sipctl.control.lqr``, k = 1)."""
    import sipctl

    settings = {} if tau_max is None else {"tau_max": tau_max}
    if lqr:
        from sipctl import control as sc

        settings |= {"controller": "state-feedback", "gains": sc.lqr(sipctl.PhysicalParams(k=1))}
    return sipctl.simulate(scenario, t_final=60, **settings)


def settle(t) -> str:
    return f"{t:#.3g} s" if t is not None else "no"


def sec4c_row() -> dict:
    v = {}
    for c, sc in (("ida", "table1-2"), ("pd", "fig5-pd"), ("fl", "fig5-fl")):
        r = run(sc)
        v |= {f"{c}0": r.rmse[0], f"{c}1": r.rmse[1], f"{c}c": r.control_cost, f"{c}_settle": r.settle_time}
    return v


def ode45_row(t_eval: bool = False) -> dict:
    import numpy as np

    from sipctl.paper import comparison, emulation

    v = {}
    for c, sc in (("ida", "table1-2"), ("pd", "fig5-pd"), ("fl", "fig5-fl")):
        if t_eval:
            r = emulation.ode45(emulation.scenario_loop(sc), 60.0, t_eval=np.linspace(0, 60, 6001))
        else:
            r = emulation.ode45(emulation.scenario_loop(sc), 50.0)
        f = comparison.figures(r.t, r.x, r.tau)
        v |= {f"{c}0": f.rmse0, f"{c}1": f.rmse1, f"{c}c": f.cost}
    return v


def lqr_table() -> dict:
    v = {}
    for i in (1, 2, 3):
        lqr, ida = run(f"table1-{i}", lqr=True), run(f"table1-{i}")
        v |= {f"l{i}s": lqr.settle_time, f"l{i}c": lqr.control_cost, f"l{i}p": lqr.peak_torque,
              f"i{i}s": ida.settle_time, f"i{i}c": ida.control_cost, f"i{i}p": ida.peak_torque}
    return v


def tau_max_table() -> dict:
    starts = ("table1-1", "table1-2", "table1-3", "fig5-pd", "fig5-fl")
    return {f"r{j}c{i}": settle(run(s, tau_max=x).settle_time)
            for j, x in enumerate((None, 100, 20, 5, 2, 1)) for i, s in enumerate(starts)}


def stability_bounds() -> dict:
    import sipctl

    return {"k1": sipctl.stability(k=1)["kp_min"], "k2": sipctl.stability(k=2)["kp_min"]}


def family_bounds() -> dict:
    """kp_min at k = 1, K_B = 10 of each member (its generated stability_boundary, serialised)."""
    import numpy as np

    from tests.helpers import load_member

    params = [1.0, 1.0, 0.1, 9.81, 0.1, 1.0, np.inf]
    gains = [10.0, 25.0, 1.0]
    return {name.replace("-", "_"): float(load_member(name)["stability_boundary"](params, gains)[1])
            for name in ("affine-tip", "affine-uniform", "pcc-tip", "quadratic-tip", "quadratic-uniform")}


def export_facts() -> dict:
    import re

    from sipctl.export import cexport

    nodes = re.fullmatch(r"Gauss-Legendre quadrature with (\d+) nodes", cexport.quadrature_rule())
    return {"n": len(cexport.reference_vectors(cexport.law("pd"))), "nodes": nodes and nodes[1]}


ROW = " / ".join(["{%s0:.4f}", "{%s1:.4f}", "{%sc:.4f}"])  # RMSE theta0 / RMSE theta1 / cost
ROW4 = ROW.replace(".4f", ".4g")  # the emulation's: as report.md prints it
LQR_ROW = ("{l%ds:.3g} s | {l%dc:.%dg} N m s | {l%dp:.2g} N m | {i%ds:.3g} s | {i%dc:.%dg} N m s |"
           " {i%dp:.%dg} N m |")
TAU_MAX_ROWS = ("none (the paper's)", "100 N m", "20 N m", "5 N m", "2 N m", "1 N m")


def controllers(row: str) -> str:
    return " | ".join(row % (c, c, c) for c in ("ida", "pd", "fl")) + " |"


def lqr_row(i: int, start: str, digits: tuple[int, int, int]) -> str:
    lc, ic, ip = digits
    return f"| {i}, `{start}` | " + LQR_ROW % (i, i, lc, i, i, i, ic, i, ip)


CLAIMS = [
    Claim("sec4c-ours", "sipctl reproduce (report.md, first table)",
          "| ours: 60 s, uniform 0.01 s, Radau IIA 1e-6 | " + controllers(ROW), sec4c_row),
    Claim("sec4c-settling", "sipctl reproduce (report.md, first table)",
          "the slowest (Table I test 2, which is Fig. 5's IDA-PBC run) at {ida_settle:.3g} s, "
          "PD at {pd_settle:.3g} s, FL at {fl_settle:.3g} s", sec4c_row),
    Claim("sec4c-costs", "sipctl reproduce (report.md, first table)",
          "cost PD < FL < IDA-PBC ({flc:.3g} against {idac:.3g})", sec4c_row),
    Claim("sec4c-ode45", "sipctl reproduce (report.md, Sec. IV-C study (b), T = 50 s)",
          "| MATLAB `ode45` defaults, its own output points, T = 50 s (emulated) | " + controllers(ROW4),
          ode45_row),
    Claim("sec4c-ode45-grid", "sipctl reproduce (report.md, Sec. IV-C study (c))",
          "on a 0.01 s grid it gives {ida0:.4g} / {ida1:.4g} (IDA-PBC)", lambda: ode45_row(t_eval=True)),
    Claim("settle-table1-2", "sipctl simulate --scenario table1-2 --json",
          "IDA-PBC) settle at {ida_settle:.3g} s, so `reproduce`", sec4c_row),
    Claim("lqr-table", "sipctl simulate --scenario table1-N [--controller state-feedback --K ...]"
                       " --t-final 60",
          " ".join((lqr_row(1, "[pi/4, -pi/4]", (3, 3, 2)), lqr_row(2, "q_sv", (3, 3, 3)),
                    lqr_row(3, "[2 pi, -6 pi]", (2, 1, 3)))), lqr_table),
    Claim("lqr-example", "the Python example of python-control", "# {l1s:.3g} against {i1s:.3g} s",
          lqr_table),
    Claim("tau-max-table", "sipctl simulate --scenario S --t-final 60 --tau-max X",
          " ".join(f"| {name} | " + " | ".join(f"{{r{j}c{i}}}" for i in range(5)) + " |"
                   for j, name in enumerate(TAU_MAX_ROWS)), tau_max_table),
    Claim("kp-bounds", "sipctl stability --k 1 --json, sipctl stability --k 2 --json",
          "`K_P > {k1:.4g}` for `k = 1` and `K_P > {k2:.3g}` for `k = 2`", stability_bounds),
    Claim("family-boundary", "sipctl stability --model M --k 1 --json (kp_min at K_B = 10)",
          "| `affine-tip` | `1/10` | {affine_tip:.4g} | stabilise | | `affine-uniform` | `1/20` | "
          "{affine_uniform:.3g} | stabilise | | `pcc-tip` | none (fully actuated) | {pcc_tip:.3g} | "
          "stabilise | | `quadratic-tip` | `1/10` | {quadratic_tip:.4g} |", family_bounds),
    Claim("family-boundary-q", "sipctl stability --model quadratic-uniform --k 1 --json",
          "| `quadratic-uniform` | `(13 + sqrt(79))/420 = 0.0521` | {quadratic_uniform:.3g} | stabilise |",
          family_bounds),
    Claim("export-vectors", "sipctl export --json (vectors)", "`vectors_<c>.h/.csv` ({n} reference vectors",
          export_facts),
    Claim("export-quadrature", "sipctl export --controller pd (sip_pd.h)", "| PD ({nodes}-node quadrature) |",
          export_facts),
]


@pytest.mark.parametrize("claim", CLAIMS, ids=[c.name for c in CLAIMS])
def test_the_readme_says_what_its_command_gives(claim):
    expected = flat(claim.excerpt.format(**claim.values()))
    text = flat(README.read_text())
    if expected not in text:  # show the README from where it stops agreeing
        words = expected.split(" ")
        n = max((i for i in range(1, len(words)) if " ".join(words[:i]) in text), default=0)
        at = text.find(" ".join(words[:n])) if n else -1
        reads = text[at:at + len(expected) + 20] if n else "(no text like it)"
        pytest.fail(f"README.md is stale: `{claim.command}` gives\n  {expected}\nwhere the README"
                    f" reads\n  {reads}")


@dataclass(frozen=True)
class Measured:
    """A measured number (a benchmark, a timing): the README's excerpt and the excerpt of the
    file the command wrote, which must say the same; rerunning the command and committing its
    file without the README fails here."""

    file: str
    readme: str
    recorded: str


MEASURED = [
    *(Measured("benchmarks/laws.md", row, row) for row in (
        "| built-in ida-pbc (generated C, radau) | 0.01162 | 1 | 8.4e-05 | |",
        "| sipctl.Law, compiled at run time (radau) | 0.01138 | 0.979 | 8.4e-05 | |",
        "| sipctl.Law on CasADi's virtual machine (radau) | 0.07446 | 6.41 | 8.4e-05 | (1 repeat) |",
        "| Python callable tau(t, x) (scipy-radau) | 0.4172 | 35.9 | 0.00033 | (6655 calls) |",
        "| Python callable tau(t, x) (scipy-lsoda) | 0.07379 | 6.35 | 0.014 | (2528 calls) |",
        "| Python callable tau(t, x) (scipy-bdf) | 0.3192 | 27.5 | 0.017 | (3180 calls) |",
        "A new law's first use: building its CasADi functions 0.96 s, generating and compiling"
        " their C 4.7 s")),
    Measured("benchmarks/results.md",
             "| Table I test 2, 10 s | 9.8 ms (9e-9); 6.3 ms at rtol 1e-5 (1.3e-7) | 0.66 s, LSODA"
             " 1e-8 (4.6e-7) | 67x; 105x |",
             "| table1-2 | 0.0098 | 9.1e-09 | 0.658 | 4.6e-07 | solve_ivp LSODA, rtol = atol ="
             " 1e-08, FD Jacobian "
             "| **67x** | 0.0063 (rtol 1e-05, error 1.3e-07) | **105x** |"),
    Measured("benchmarks/results.md",
             "| Fig. 5 PD, 10 s | 5.6 ms (9e-9); 4.1 ms at rtol 1e-5 (4.3e-7) | 0.43 s, LSODA 1e-9"
             " (1.4e-7) | 76x; 103x |",
             "| fig5-pd | 0.0056 | 9.1e-09 | 0.426 | 1.4e-07 | solve_ivp LSODA, rtol = atol ="
             " 1e-09, FD Jacobian "
             "| **76x** | 0.0041 (rtol 1e-05, error 4.3e-07) | **103x** |"),
    Measured("benchmarks/results.md",
             "| Fig. 5 FL, 10 s | 3.0 ms (1.8e-8); 2.6 ms at rtol 1e-5 (3.4e-7) | 0.12 s, LSODA"
             " 1e-7 (2.1e-7) | 40x; 46x |",
             "| fig5-fl | 0.0030 | 1.8e-08 | 0.118 | 2.1e-07 | solve_ivp LSODA, rtol = atol ="
             " 1e-07, FD Jacobian "
             "| **40x** | 0.0026 (rtol 1e-05, error 3.4e-07) | **46x** |"),
    Measured("benchmarks/results.md", "| 73.5 s, 136 runs/s | 1.70 runs/s (extrapolated) | 80x |",
             "| sipctl basin | 136 | 73.5 | | baseline looped | 1.70 | 5893 (extrapolated) | Ratio:"
             " **80x**."),
    Measured("benchmarks/results.md", "| `sipctl simulate --scenario table1-2 --json`, warm cache | 0.33 s |",
             "warm caches: **0.33 s**"),
    Measured("benchmarks/results.md", "| `make derive` (23 proofs + code generation) | 34 s |",
             "34.3 s (ok: True)"),
    Measured("benchmarks/results.md", "with 5,759 right-hand sides and 498 Jacobians for 757 steps",
             "| table1-2 | 757 / 35 | 1666 | 5759 | 498 |"),
    Measured("benchmarks/results.md", "the process's CPU time was 1.59 x its wall time in the last run",
             "1.59 x the wall time"),
    Measured("benchmarks/results.md", "6 of the 10,000 starts are reported diverged", "[0, 9994, 6, 0]"),
    Measured("benchmarks/nmpc.md", "the RTI solve takes 3.31 ms (median), 4.34 ms (p99), 14.7 ms at most",
             "| 3.31 | 4.34 | 14.7 | 14.7 | 0 | yes | 2.4 | 1.2859 |"),
    Measured("benchmarks/nmpc.md", "warm-started IPOPT to convergence takes 16.3 ms (median), 600"
                                   " of its 601 solves",
             "| 16.3 | 20.7 | 31.8 | 21.6 | 600 | no | 2.4 | 1.2798 |"),
    *(Measured("benchmarks/family.md", row, row) for row in (
        "| `pcc-tip`, `(0.5)` | 5.71 s / 124.75 N m | 10.14 s / 2.59 N m | 4.72 s / 1.22 N m |",
        "| `affine-uniform`, `(0.5, -0.3)` | 1.89 s / 87.33 N m | 3.17 s / 1.01 N m | 5.60 s / 0.29 N m |",
        "| `quadratic-uniform`, `(0.3, -0.2, 0.1)` | 1.96 s / 58.22 N m | 3.23 s / 0.65 N m | "
        "5.60 s / 0.21 N m |",
        "| `quadratic-tip`, `(0.5, -0.3, 0.1)` | failed: integrator failed at t = 0.0064624 s: Required step",
    )),
    *(Measured("benchmarks/family.md", readme, recorded) for readme, recorded in (
        ("the paper's tip mass leaves a slow unactuated mode (settles 22.61 s)",
         "| `affine-tip` | settles 22.61 s |"),
        ("settles in 2.42 s (`affine-uniform`)", "| `affine-uniform` | settles 2.42 s |"),
        ("and 2.71 s (`quadratic-uniform`)", "| `quadratic-uniform` | settles 2.71 s |"),
        ("rings at about 5 Hz and settles 5.71 s", "| `pcc-tip` | settles 5.71 s |"),
        ("124.75 N m, for all", "| `affine-tip` | settles 22.61 s | 124.75 N m |"),
        ("`| pcc-tip | ida-pbc | 1.02 / 2.2e-06 | 0.13 / 1.3e-03 |`",
         "| pcc-tip | ida-pbc | 1.02 / 2.2e-06 | 0.13 / 1.3e-03 |"),
    )),
    Measured("benchmarks/nmpc.md", "differ by at most 0.046 rad in the angles (`int tau^2 dt`"
                                   " 1.2859 against 1.2798)",
             "differ by at most 0.046 rad in the angles"),
]


@pytest.mark.parametrize("m", MEASURED, ids=[f"{m.file}:{m.readme[:30]}" for m in MEASURED])
def test_a_measured_readme_number_is_the_one_its_file_records(m):
    assert flat(m.recorded) in flat((ROOT / m.file).read_text()), f"{m.file} no longer says {m.recorded!r}"
    assert flat(m.readme) in flat(README.read_text()), (
        f"README.md no longer says {m.readme!r} (what {m.file} records as {m.recorded!r})")
