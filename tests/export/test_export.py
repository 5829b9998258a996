"""``sipctl export`` (issue 13): the exported C package builds with the system compiler, its
own C test passes, and the exported law equals ``ctrl_<c>`` of ``generated/``; float really
computes in float and says what it loses; the C closed loop integrates what it says it does;
bad input is one line and exit 2, with nothing left behind.

Exports are module-scoped fixtures (a few seconds each); without a C compiler or ``make``
the tests that build C are skipped with the reason. The module's builds share a compile cache
(``compile_cache``): an export's self-test and the test's own build of the same package
compile each of its sources once (the plant's C takes 4-7 s at -O2).
"""

import csv
import json
import os
import re
import shlex
import shutil
import subprocess
import sys

import numpy as np
import pytest

import sipctl
from sipctl.cli import commands as cli
from sipctl.errors import OutputError, ParameterError
from sipctl.export import cexport
from sipctl.model import generated
from sipctl.model.catalogue import model
from tests.helpers import ROOT

CC, MAKE = cexport.toolchain()
MISSING = "C compiler (cc, gcc, clang)" if CC is None else "make"
needs_c = pytest.mark.skipif(CC is None or MAKE is None, reason=f"no {MISSING} on the path")
pytestmark = pytest.mark.xdist_group("export")  # one worker makes each export of `exports` once

# ``CACHE_CC CC ARGS``: ``CC ARGS`` but for a compile to an object (``-c SRC -o OBJ``), whose
# object is kept under the SHA-256 of the command, the source and the headers beside it (the
# build's folder: the package's own headers), and copied on the next same compile, as ccache does.
CACHE_CC = """#!/bin/sh
obj= src= compile= prev=
for a in "$@"; do
    [ "$prev" = -o ] && obj=$a
    case $a in -c) compile=1 ;; *.c) src=$a ;; esac
    prev=$a
done
[ -n "$compile" ] && [ -n "$obj" ] && [ -n "$src" ] || exec "$@"
key=$( { printf '%s\\n' "$@"; cat "$src" "$(dirname "$src")"/*.h; } 2>/dev/null | sha256sum | cut -c1-64)
if [ -f {cache}/"$key".o ]; then exec cp {cache}/"$key".o "$obj"; fi
"$@" || exit $?
cp "$obj" {cache}/"$key".$$ && mv {cache}/"$key".$$ {cache}/"$key".o
"""


@pytest.fixture(scope="module", autouse=True)
def compile_cache(tmp_path_factory):
    """The module's builds (:func:`cexport.build`, the export's self-test, :func:`run_c_test`)
    compile with the compiler of :func:`cexport.toolchain` (``CC`` or cc, gcc, clang) through
    :data:`CACHE_CC`: a source compiled with the same command, source and headers (the self-test's
    scratch copy, then the published package) is compiled once."""
    if CC is None:
        yield
        return
    folder = tmp_path_factory.mktemp("cc-cache")
    script = folder / "cache-cc"
    script.write_text(CACHE_CC.replace("{cache}", shlex.quote(str(folder))))
    script.chmod(0o755)
    toolchain = cexport.toolchain

    def cached():
        cc, make = toolchain()
        return (None if cc is None else f"{shlex.quote(str(script))} {cc}"), make

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(cexport, "toolchain", cached)
        yield


@pytest.fixture(scope="module")
def exports(tmp_path_factory):
    """``(controller, precision, with_model) -> package folder``, exported once per module."""
    made = {}

    def get(controller, precision="double", with_model=False):
        key = (controller, precision, with_model)
        if key not in made:
            out = tmp_path_factory.mktemp("export") / f"{controller}-{precision}"
            # the self-test builds in a scratch copy; the tests below build the package itself
            cexport.export(controller, out, precision=precision, with_model=with_model,
                           check=precision == "float")
            made[key] = out
        return made[key]

    return get


def read_vectors(package, c):
    with open(package / f"vectors_{c}.csv") as fh:
        rows = list(csv.DictReader(fh))
    return rows


def run_c_test(package, c):
    """Build the package in place with the system compiler (``make test``), then return the
    per-vector results of ``test_<c> --print``."""
    cc, make = cexport.toolchain()  # through the module's compile cache
    made = subprocess.run([make, "-C", str(package), f"CC={cc}", "test"], capture_output=True, text=True)
    assert made.returncode == 0, made.stdout + made.stderr
    assert f"test_{c}: ok" in made.stdout
    proc = subprocess.run([str(package / f"test_{c}"), "--print"], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    return np.loadtxt(proc.stdout.splitlines()[1:], delimiter=",", ndmin=2)


@needs_c
@pytest.mark.parametrize("controller", ["ida-pbc", "pd", "fl", "state-feedback"])
def test_exported_law_equals_the_generated_law(exports, controller):
    """make test passes, and tau of the exported C equals ctrl_<c> of generated/ (the
    runtime's backend) to 1e-12 at every reference vector, both interfaces."""
    lw = cexport.law(controller)
    package = exports(controller, with_model=controller == "pd")
    results = run_c_test(package, lw.c)
    ctrl = generated.function(f"ctrl_{lw.generated}")
    gains = list(lw.gains)
    for row, (_, tau, tau_array, _) in zip(read_vectors(package, lw.c), results[:, :4], strict=True):
        x = [float(row[k]) for k in ("theta0", "theta1", "dtheta0", "dtheta1")]
        q_d = [float(row["theta0_d"]), float(row["theta1_d"])]
        params = [float(row[k]) for k in model().parameter_names]  # tau_max too
        expected = float(ctrl(x, q_d, params, [float(row[g]) for g in gains]))
        assert abs(tau - expected) <= 1e-12 * max(1.0, abs(expected)), (row["source"], tau, expected)
        assert abs(tau_array - expected) <= 1e-12 * max(1.0, abs(expected)), row["source"]


@needs_c
def test_exported_plant_equals_the_generated_forward_dynamics(exports):
    package = exports("pd", with_model=True)
    results = run_c_test(package, "pd")
    fd = generated.function("sip_forward_dynamics")
    for row, xdot in zip(read_vectors(package, "pd"), results[:, 4:8], strict=True):
        x = [float(row[k]) for k in ("theta0", "theta1", "dtheta0", "dtheta1")]
        params = [float(row[k]) for k in model().parameter_names]  # tau_max too
        expected = np.asarray(fd(x, float(row["tau"]), params)[1]).ravel()
        assert np.all(np.abs(xdot - expected) <= 1e-12 * np.maximum(1.0, np.abs(expected))), row["source"]


def test_reference_vectors_come_from_the_paper_runs_and_include_theta1_zero():
    v = cexport.reference_vectors(cexport.law("fl"))
    for run in cexport.VECTOR_RUNS:
        assert any(s.startswith(f"{run} t=") for s in v.source), run
    zero = [i for i, s in enumerate(v.source) if "theta1 := 0" in s]
    assert len(zero) >= 5 and all(v.x[i, 1] == 0.0 for i in zero)
    assert np.any(np.all(v.x == 0, axis=1))  # rest at the target
    assert set(v.params[:, 5]) == {1.0, 2.0}  # both stiffnesses of Table I
    assert np.all(np.isfinite(v.tau)) and np.abs(v.tau).max() > 100  # the large start transients


@needs_c
def test_the_c_test_fails_on_a_wrong_reference(exports, tmp_path):
    """The package's test is not a formality: one reference value off by 1e-9 fails it."""
    package = tmp_path / "pkg"
    shutil.copytree(exports("ida-pbc"), package)
    header = package / "vectors_ida_pbc.h"
    text = header.read_text()
    head, rest = text.split("static const double vec_tau[VEC_N] = {", 1)
    first, tail = rest.split(",", 1)
    header.write_text(f"{head}static const double vec_tau[VEC_N] = {{{float(first) + 1e-9!r},{tail}")
    proc = subprocess.run([MAKE, "-C", str(package), f"CC={CC}", "test"], capture_output=True, text=True)
    assert proc.returncode != 0
    assert "vector 0 (table1-1 t=0 s)" in proc.stderr and "FAILED" in proc.stderr


@needs_c
def test_library_has_no_mutable_globals(exports):
    """No writable data (nm: B/b bss, D/d data) in the law's or the plant's object: re-entrant."""
    nm = shutil.which("nm")
    if nm is None:
        pytest.skip("no nm on the path")
    package = exports("pd", with_model=True)
    subprocess.run([MAKE, "-C", str(package), f"CC={CC}", "sip_pd.o", "sip_pd_model.o"], check=True,
                   capture_output=True)
    for obj in ("sip_pd.o", "sip_pd_model.o"):
        symbols = subprocess.run([nm, str(package / obj)], capture_output=True, text=True, check=True).stdout
        writable = [line for line in symbols.splitlines() if re.match(r"\S*\s+[BbDdGgSs]\s", line)]
        assert not writable, (obj, writable)
        source = (package / obj.replace(".o", ".c")).read_text()
        assert not re.search(r"\b(malloc|calloc|realloc|free)\b", source)


@needs_c
def test_float_export_computes_in_float_and_reports_the_loss(exports):
    package = exports("fl", "float")
    man = json.loads((package / "export.json").read_text())
    loss = man["float_vs_double"]
    assert man["precision"] == "float" and loss is not None
    # really single precision (a double law would be exact), and within the documented tolerance
    assert 1e-7 < loss["max_rel_error"] < man["tolerance"]["rel"]
    assert f"{loss['max_abs_error']:.3g} N m" in (package / "README.md").read_text()
    # the project README's export table says the same (issue 22, point 11: it said 1.7e-3 N m,
    # measured on the generated code of before the 72-node rule and the 128 vectors)
    rel = f"{loss['max_rel_error']:.1e}".replace("e-0", "e-")
    row = "| FL (quadrature, `B~` and its Schur complement) |"
    readme = " ".join((ROOT / "README.md").read_text().split())
    said = readme.split(row)[1][:80] if row in readme else ""
    assert f"| max {loss['max_abs_error']:.2g} N m, {rel} relative |" in said, said
    header = (package / "sip_fl.h").read_text()
    assert "float sip_fl_tau(const float q[2], const float qd[2], const float q_ref[2]" in header
    # no arithmetic is promoted to double: -Wdouble-promotion finds nothing in the law
    proc = subprocess.run([CC, "-std=c99", "-O2", "-Wdouble-promotion", "-c", str(package / "sip_fl.c"),
                           "-o", os.devnull], capture_output=True, text=True)
    assert proc.returncode == 0 and "double-promotion" not in proc.stderr, proc.stderr
    run_c_test(package, "fl")


@needs_c
def test_closed_loop_samples_hold_and_integrate_as_documented(exports):
    """The C closed loop: samples at k / rate; tau of each row is the law at that row's state;
    RK4 at the default 10 substeps is converged (40 agree to 1e-7; measured 1.5e-8); a faster control rate
    comes closer to the toolkit's continuous control."""
    import sipctl

    package = exports("pd", with_model=True)
    run = cexport.closed_loop(package, t_final=2.0)
    assert run.ok and len(run.t) == 2001 and np.array_equal(run.t, np.arange(2001) / 1000.0)
    ctrl = generated.function("ctrl_pd")
    p = run.params.vector()
    for i in (0, 7, 500, 2000):
        expected = float(ctrl(run.x[i], [0, 0], p, [3.0, 0.01]))
        assert run.tau[i] == pytest.approx(expected, rel=1e-13, abs=1e-13)
    fine = cexport.closed_loop(package, t_final=2.0, substeps=40)
    assert np.abs(fine.x - run.x).max() < 1e-7
    smooth = sipctl.simulate("fig5-pd", t_final=2.0, dt=0.1, rtol=1e-10, atol=1e-10)
    errors = []
    for rate in (100.0, 1000.0):
        c = cexport.closed_loop(package, t_final=2.0, rate=rate, every=int(rate / 10))
        assert np.allclose(c.t, smooth.t)
        errors.append(np.abs(c.x - smooth.x).max())
    assert errors[1] < errors[0] / 5  # zero-order hold error falls with the period (first order)


@needs_c
def test_closed_loop_reports_divergence_and_keeps_the_samples(exports):
    package = exports("pd", with_model=True)
    run = cexport.closed_loop(package, t_final=5.0, rate=5.0, substeps=10, gains={"K_P": 3000.0})
    assert run.status == "diverged" and "diverged" in run.message
    assert 0 < len(run.t) < 26 and np.all(np.isfinite(run.x))


@needs_c
def test_closed_loop_refuses_a_run_too_long_before_it_starts(exports):
    """Issue 24, point 4: closed_loop(t_final=1e9) had no size check (still running after 60 s)."""
    import time

    package = exports("pd", with_model=True)
    start = time.perf_counter()
    for kwargs in ({"t_final": 1e9}, {"t_final": 10.0, "rate": 1e300}):
        with pytest.raises(ParameterError, match="RK4 steps, more than the limit"):
            cexport.closed_loop(package, **kwargs)
    assert time.perf_counter() - start < 5


# --- bad input --------------------------------------------------------------------------------

def export_cli(*args, capsys):
    code = cli.main(["export", *map(str, args)])
    err = capsys.readouterr().err.strip().splitlines()
    return code, err


@pytest.mark.parametrize("controller", ["bogus", "none"])
def test_unknown_controller_is_one_line_and_exit_2(tmp_path, capsys, controller):
    code, err = export_cli("--controller", controller, "--out", tmp_path / "x", capsys=capsys)
    assert code == 2 and len(err) == 1 and "choose from ida-pbc, pd, fl, state-feedback" in err[0]
    assert not (tmp_path / "x").exists()


def test_a_broken_compiler_is_an_environment_problem_exit_2(tmp_path, capsys, monkeypatch):
    """Issue 24, point 4: a compiler that fails made export exit 3 (for runs that failed); a
    compiler that cannot build a trivial program is the machine's problem: exit 2, one line."""
    monkeypatch.setenv("CC", "/bin/false")
    cexport._check_compiler.cache_clear()
    try:
        code, err = export_cli("--controller", "pd", "--out", tmp_path / "x", capsys=capsys)
    finally:
        cexport._check_compiler.cache_clear()
    errors = [e for e in err if e.startswith("sipctl: error")]
    assert code == 2 and len(errors) == 1 and "does not compile a trivial program" in errors[0], err
    assert not (tmp_path / "x").exists()


def test_unusable_destinations_are_one_line_and_exit_2(tmp_path, capsys):
    full = tmp_path / "full"
    full.mkdir()
    (full / "notes.txt").write_text("mine")
    afile = tmp_path / "afile"
    afile.write_text("")
    for out, fragment in ((full, "not empty (--force"), (afile, "it is a file"),
                          (tmp_path / "missing" / "x", "does not exist")):
        code, err = export_cli("--controller", "pd", "--out", out, capsys=capsys)
        assert code == 2 and len(err) == 1 and fragment in err[0], err
    code, err = export_cli("--controller", "pd", "--out", full, "--force", capsys=capsys)
    assert code == 2 and "replaces only a previous export" in err[0]
    assert (full / "notes.txt").read_text() == "mine"  # --force never deletes what is not an export
    code, err = export_cli("--controller", "pd", "--out", tmp_path / "y", "--precision", "half",
                           capsys=capsys)
    assert code == 2 and "unknown precision 'half'" in err[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile", "full"]


def test_unwritable_parent_is_refused_before_any_work(tmp_path, monkeypatch):
    monkeypatch.setattr(cexport.os, "access", lambda path, mode: False)  # root ignores modes
    with pytest.raises(OutputError, match="is not writable"):
        cexport.check_destination(tmp_path / "x")


def test_a_failed_self_test_leaves_nothing(tmp_path, monkeypatch):
    """A package that fails its own test is not published, and no temporary folder stays."""
    if CC is None or MAKE is None:
        pytest.skip("no C compiler or make: the self-test does not run")
    monkeypatch.setitem(cexport.TOLERANCE, "double", (-1.0, 0.0))  # no result can pass
    with pytest.raises(cexport.ExportError, match="failed its own test"):
        cexport.export("ida-pbc", tmp_path / "x")
    assert list(tmp_path.iterdir()) == []


def test_force_replaces_a_previous_export(exports, tmp_path, capsys):
    out = tmp_path / "pkg"
    shutil.copytree(exports("ida-pbc"), out)
    (out / "stale.o").write_text("")
    code = cli.main(["export", "--controller", "ida-pbc", "--out", str(out), "--force", "--json"])
    summary = json.loads(capsys.readouterr().out)
    assert code == 0 and summary["controller"] == "ida-pbc" and summary["out"] == str(out)
    assert not (out / "stale.o").exists() and (out / "sip_ida_pbc.c").is_file()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["pkg"]  # the old copy is gone


def test_export_writes_an_empty_folder_and_documents_it(tmp_path):
    out = tmp_path / "empty"
    out.mkdir()
    result = cexport.export("ida-pbc", out)
    man = json.loads((out / "export.json").read_text())
    assert sorted(man["files"]) == sorted(p.name for p in out.iterdir())
    assert result.vectors == man["vectors"] > 100
    header = (out / "sip_ida_pbc.h").read_text()
    assert ("double sip_ida_pbc_tau(const double q[2], const double qd[2], const double q_ref[2],\n"
            "                       const double params[7], double K_B, double K_P, double K_V);") in header
    assert "this law reads k" in header  # eq. (21) uses only the stiffness
    readme = (out / "README.md").read_text()
    for fragment in ("make test", "1 kHz", "vectors_ida_pbc.h", "no backbone integral"):
        assert fragment in readme
    assert not re.search(r"@[A-Z_]+@", readme)


def test_every_law_has_one_entry_and_matching_gains():
    for name, lw in cexport.laws().items():
        assert cexport.law(name) is lw and cexport.law(lw.generated) is lw
        f = generated.load(f"ctrl_{lw.generated}", "serialized")
        assert tuple(f.name_in()) == cexport.LAW_INPUTS and f.size1_in(3) == len(lw.gains)
    with pytest.raises(ParameterError):
        cexport.law("none")


def test_export_help_explains():
    proc = subprocess.run([sys.executable, "-m", "sipctl", "export", "--help"], capture_output=True,
                          text=True)
    assert proc.returncode == 0
    for flag in ("--controller", "--out", "--force", "--precision", "--with-model", "--json"):
        assert flag in proc.stdout


@needs_c
def test_bench_times_every_exported_function(exports):
    timings = cexport.bench(exports("pd", with_model=True), calls=2000)
    assert set(timings) == {"sip_pd_tau", "sip_pd_ctrl", "sip_pd_xdot"}
    assert all(0 < ns < 1e6 for ns in timings.values())


@needs_c
def test_the_exported_c_closed_loop_matches_sampled_control_in_the_toolkit(exports):
    """The export's C program (law at 1 kHz, zero-order hold, RK4 substeps) and
    ``sipctl.simulate(..., control_rate=1000)`` (the same hold, adaptive Radau IIA) are the same
    discrete closed loop: they agree to the RK4 substeps' error, which falls as they shrink."""
    package = exports("pd", with_model=True)
    toolkit = sipctl.simulate("fig5-pd", t_final=2, control_rate=1000, rtol=1e-10, atol=1e-10)
    errors = []
    for substeps in (10, 40):
        c = cexport.closed_loop(package, t_final=2, rate=1000, every=10, substeps=substeps)
        np.testing.assert_allclose(c.t, toolkit.t, rtol=0, atol=1e-12)
        errors.append(np.abs(c.x - toolkit.x).max())
        assert np.abs(c.tau - toolkit.tau).max() < 1e-9
    assert errors[1] < 1e-9 < errors[0] < 1e-6  # RK4: 4^4 = 256 times smaller with 4x the substeps


@needs_c
def test_the_exported_c_clips_the_torque_as_the_toolkit_does(exports):
    """An actuator limit (the plant's tau_max, issue 19) in the exported C plant and closed loop
    is the toolkit's: Fig. 5's PD at 1 kHz with 1 N m, saturated most of the run, agrees with
    ``sipctl.simulate(..., control_rate=1000, tau_max=1)`` as the unlimited loop does; the C's
    ``tau`` is the applied torque."""
    package = exports("pd", with_model=True)
    toolkit = sipctl.simulate("fig5-pd", t_final=2, control_rate=1000, tau_max=1, rtol=1e-10, atol=1e-10)
    assert toolkit.time_saturated > 1.0 and np.max(np.abs(toolkit.tau)) == 1.0
    limited = sipctl.PhysicalParams(tau_max=1)
    c = cexport.closed_loop(package, t_final=2, rate=1000, every=10, substeps=40, params=limited)
    np.testing.assert_allclose(c.t, toolkit.t, rtol=0, atol=1e-12)
    assert np.abs(c.x - toolkit.x).max() < 1e-9
    assert np.abs(c.tau - toolkit.tau).max() < 1e-7
    held = toolkit.saturated
    assert held.sum() > 100 and np.array_equal(c.tau[held], toolkit.tau[held])  # exactly +-1 N m
    free = sipctl.simulate("fig5-pd", t_final=2, control_rate=1000, rtol=1e-10, atol=1e-10)
    assert np.abs(free.x - toolkit.x).max() > 1e-2  # the limit changes the run


@needs_c
def test_the_exported_closed_loop_refuses_an_actuator_limit_that_is_not_positive(exports):
    """A tau_max <= 0 would flip the torque's sign in the clip: refused, exit 2; inf is no limit."""
    package = exports("pd", with_model=True)
    prog = cexport.build(package, "closed_loop_pd") / "closed_loop_pd"
    for limit in ("-1", "0"):
        done = subprocess.run([str(prog), "--plant", "1", "1", "0.1", "9.81", "0.1", "1", limit],
                              capture_output=True, text=True)
        assert done.returncode == 2 and "tau_max (--params, --plant) must be > 0" in done.stderr
    paper = ["1", "1", "0.1", "9.81", "0.1", "1", "inf"]
    done = subprocess.run([str(prog), "--t-final", "0.01", "--params", *paper], capture_output=True,
                          text=True)
    assert done.returncode == 0, done.stderr


def test_each_exported_closed_loop_starts_from_its_paper_run():
    """The closed-loop program of each law starts where the paper runs it from ``q_sv``:
    IDA-PBC Table I test 2, PD and FL their runs of Fig. 5; state feedback (no paper run)
    Table I test 1."""
    from sipctl.export import cexport

    assert {n: lw.closed_loop for n, lw in cexport.laws().items()} == {
        "ida-pbc": "table1-2", "pd": "fig5-pd", "fl": "fig5-fl", "state-feedback": "table1-1"}


@pytest.mark.parametrize("kwargs, fragment", [
    ({"q_d": (1e308, 0.0)}, "q_d must be within +-1e+06"),
    ({"q0": np.array([[0.1], [0.2]])}, "q0 must be 2 finite numbers, got array([[0.1], [0.2]])"),
    ({"dq0": (0.0, float("nan"))}, "dq0 must be 2 finite numbers"),
    ({"t_final": "soon"}, "t_final must be a number"),
    ({"rate": -1.0}, "rate must be > 0"),
    ({"substeps": 2.5}, "substeps must be an integer"),
])
def test_closed_loop_checks_its_arguments_before_it_builds(tmp_path, monkeypatch, kwargs, fragment):
    """Issue 24, point 5: the closed loop's settings are checked as a run's are (a target of
    1e308 was handed to the C program); nothing is built for a bad one."""
    (tmp_path / cexport.MARKER).write_text(json.dumps({"with_model": True, "controller": "pd"}))

    def never(*_args):
        raise AssertionError("built with bad settings")

    monkeypatch.setattr(cexport, "build", never)
    with pytest.raises(ParameterError) as caught:
        cexport.closed_loop(tmp_path, **kwargs)
    assert fragment in str(caught.value), str(caught.value)


OWN_LAW = '''
import casadi as ca

import sipctl


def _sat_pd(q, dq, q_d, g, model):
    e = (q[0] - q_d[0]) + (q[1] - q_d[1]) / 2
    G = model.G(q)  # the generated gravity vector: backbone integrals
    return -g["K"] * ca.tanh(e) - g["D"] * (dq[0] + dq[1] / 2) + 0.1 * (G[0] + G[1] / 2)


def sat_pd():
    return sipctl.Law("sat_pd", ("K", "D"), _sat_pd, defaults=(3.0, 0.5))


NO_DEFAULTS = sipctl.Law("no_defaults_pd", ("K",), lambda q, dq, q_d, g, model: -g["K"] * q[0])
'''


@needs_c
def test_an_exported_law_of_one_s_own_builds_and_passes_its_own_vectors(tmp_path):
    """Issue 22, point 2: ``sipctl export --controller FILE.py:NAME`` (before: "not yet supported",
    exit 2) writes the law's C, vectors from the law itself with its defaults, and passes its
    self-test; the C equals the law's ``ctrl`` to 1e-12, both interfaces; its closed-loop program
    is the toolkit's sampled control of the law."""
    from tests.helpers import json_of
    from tests.helpers import sipctl as cli_run

    (tmp_path / "my_laws.py").write_text(OWN_LAW)
    ref, out = f"{tmp_path / 'my_laws.py'}:sat_pd", tmp_path / "pkg"
    man = json_of(cli_run("export", "--controller", ref, "--out", out, "--with-model", "--json"))
    assert man["check"]["passed"] and man["check"]["max_abs_error"] <= 1e-12
    assert man["controller"] == "sat_pd" and man["user_law"]["reference"] == ref
    assert man["quadrature"] is not None  # it calls the model's G: the domain is stated
    results = run_c_test(out, "sat_pd")
    ctrl = sipctl.laws.ctrl_function(sipctl.laws.load_law(ref))
    rows = read_vectors(out, "sat_pd")
    assert {(float(r["K"]), float(r["D"])) for r in rows} == {(3.0, 0.5)}  # the law's defaults
    for row, (_, tau, tau_array, _) in zip(rows, results[:, :4], strict=True):
        x = [float(row[k]) for k in ("theta0", "theta1", "dtheta0", "dtheta1")]
        q_d = [float(row["theta0_d"]), float(row["theta1_d"])]
        params = [float(row[k]) for k in model().parameter_names]
        expected = float(ctrl(x, q_d, params, [3.0, 0.5]))
        assert abs(tau - expected) <= 1e-12 * max(1.0, abs(expected)), (row["source"], tau, expected)
        assert abs(tau_array - expected) <= 1e-12 * max(1.0, abs(expected)), row["source"]
    c = cexport.closed_loop(out, t_final=2, rate=1000, every=10, substeps=40)
    toolkit = sipctl.simulate("table1-2", controller=ref, t_final=2, control_rate=1000, rtol=1e-10,
                              atol=1e-10)
    assert c.controller.label == "sat_pd" and toolkit.controller.label == "sat_pd"
    np.testing.assert_allclose(c.t, toolkit.t, rtol=0, atol=1e-12)
    assert np.abs(c.x - toolkit.x).max() < 1e-8 and np.abs(c.tau - toolkit.tau).max() < 1e-8


def test_a_law_of_one_s_own_without_defaults_is_refused_in_one_line(tmp_path, capsys):
    (tmp_path / "my_laws.py").write_text(OWN_LAW)
    code, err = export_cli("--controller", f"{tmp_path / 'my_laws.py'}:NO_DEFAULTS", "--out", tmp_path / "x",
                           capsys=capsys)
    assert code == 2 and len(err) == 1 and "has no default gains" in err[0], err
    assert not (tmp_path / "x").exists()
