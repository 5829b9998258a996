"""What the CLI prints for people (issue 12): ``--help`` that explains every option (point 6);
aligned, rounded, named values, CLI names and gains by their paper names (point 7); a
resumed sweep's ETA from this process's rate (point 9); ``stability --KP`` with the
eigenvalues its JSON has (point 10). In-process, small runs."""

import argparse
import io
import json
import re

import pytest

from sipctl.cli import progress
from sipctl.cli.parser import all_subparsers, build_parser
from sipctl.simulation.integrators import INTEGRATORS
from tests.helpers import sipctl

LONG_FLOAT = re.compile(r"\d\.\d{7,}")  # 7.0200000000000005, -0.04611196855471261


def run(*args) -> tuple[int, str, str]:
    proc = sipctl(*args)
    return proc.returncode, proc.stdout, proc.stderr


def leaves():
    parser = build_parser()
    return [(p.prog, p) for p in all_subparsers(parser)]


@pytest.mark.parametrize("prog, parser", leaves(), ids=[name for name, _ in leaves()])
def test_every_option_of_every_command_has_help(prog, parser):
    for action in parser._actions:
        if isinstance(action, argparse._HelpAction) or not action.option_strings:
            continue
        assert action.help and action.help.strip(), f"{prog} {action.option_strings[0]} has no help"
    text = parser.format_help()
    assert "MODEL.md" not in text  # a file users do not have
    assert "FILE.params.json" not in text  # what --out writes is <stem>.params.json


def helps_of(parser) -> str:
    return "\n".join(f"{' '.join(a.option_strings)}: {a.help}" for a in parser._actions if a.help)


def test_help_names_the_choices_and_defaults_it_used_to_leave_out():
    helps = {prog: helps_of(p) for prog, p in leaves()}
    for prog in ("sipctl simulate", "sipctl reproduce"):
        assert all(name in helps[prog] for name in INTEGRATORS), prog
    assert "default 0" in next(line for line in helps["sipctl sweep robustness"].splitlines()
                               if line.startswith("--seed"))
    assert "traj.csv -> traj.params.json" in helps["sipctl simulate"]
    for prog in ("sipctl sweep basin", "sipctl sweep robustness", "sipctl simulate"):
        assert "state-feedback" in helps[prog] and "K_B (> 0; default 10)" in helps[prog], prog


def test_scenarios_are_a_table_with_cli_names_and_named_gains():
    code, out, _ = run("scenarios")
    assert code == 0
    lines = out.splitlines()
    assert lines[0].split() == ["scenario", "controller", "k", "start", "q0", "[rad]", "gains", "horizon",
                                "paper"]
    t2 = next(line for line in lines if line.startswith("table1-2"))
    assert "K_B = 10, K_P = 25, K_V = 1" in t2 and "{" not in out and "ida_pbc" not in out
    gains_at = {line.index("K_") for line in lines[1:8] if "K_" in line}
    assert len(gains_at) == 1  # one column


def test_sweep_summaries_are_aligned_rounded_and_named():
    code, out, _ = run("-q", "sweep", "robustness", "--controller", "ida-pbc", "--n", "2",
                       "--t-final", "0.2", "--spread", "0.1")
    assert code == 0
    assert "gains" in out and "K_B = 10, K_P = 25, K_V = 1" in out
    assert "m = 1, l = 1, D = 0.1, g = 9.81, beta = 0.1, k = 1" in out
    assert not LONG_FLOAT.search(out) and "{" not in out and "ida_pbc" not in out, out
    rows = [line for line in out.splitlines() if line.startswith("  ")]
    settings = rows[:rows.index(next(r for r in rows if r.strip().startswith("runs")))]
    assert len({len(r) - len(r[2:].split("  ", 1)[1].lstrip()) for r in settings}) == 1  # values in a column


def test_stability_with_a_gain_prints_the_eigenvalues_of_its_json():
    code, out, _ = run("stability", "--KP", "5")
    assert code == 0 and "unstable" in out
    line = next(line for line in out.splitlines() if "eigenvalues of (23) at" in line)
    code, js, _ = run("stability", "--KP", "5", "--json")
    for re_, im in json.loads(js)["eigenvalues"]:
        assert im == 0 and f"{re_:.4g}" in line
    code, out, _ = run("stability", "--KP", "25")
    line = next(line for line in out.splitlines() if "eigenvalues of (23) at" in line)
    assert re.search(r"-300 \+- 460\.\di", line), line  # a complex pair, once


def test_simulate_names_its_gains_and_rounds():
    code, out, _ = run("simulate", "--scenario", "fig5-pd", "--t-final", "0.2")
    assert code == 0
    assert "gains K_P = 3, K_D = 0.01" in out and not LONG_FLOAT.search(out), out


def test_eta_after_a_resume_is_from_this_process_rate(monkeypatch):
    clock = [0.0]
    monkeypatch.setattr(progress.time, "perf_counter", lambda: clock[0])
    progress.set_verbosity(progress.NORMAL)
    bar = progress.ProgressBar("sweep basin", stream=io.StringIO())
    bar(50, 100)  # 50 runs from the file
    assert "left" not in bar.text(50, 100)  # no rate yet: no ETA, not "about 0 s left"
    clock[0] = 10.0
    assert "about 40 s left" in bar.text(60, 100)  # 10 runs in 10 s, 40 to go


def test_plot_titles_name_the_controller_and_its_gains():
    from sipctl import plots, sweeps
    from sipctl.model.catalogue import controller
    from sipctl.params import PhysicalParams

    res = sweeps.robustness(controller("ida-pbc"), PhysicalParams(), spread=0.1, n=1, t_final=0.1)
    title = plots.robustness_figure(res)._suptitle.get_text()
    assert "IDA-PBC ($K_B$ = 10, $K_P$ = 25, $K_V$ = 1)" in title and "ida_pbc" not in title, title


def test_simulate_animate_mp4_from_the_command_line_is_an_mp4(tmp_path):
    from sipctl import plots

    if not plots.ffmpeg_available():
        pytest.skip("no ffmpeg on the PATH")
    out = tmp_path / "a.mp4"  # point 12: refused by the output check of the merged main
    code, _, err = run("-q", "simulate", "--controller", "pd", "--t-final", "0.2", "--animate", out)
    assert code == 0, err
    assert out.read_bytes()[4:8] == b"ftyp"


def test_the_stability_formula_reads_as_the_paper_writes_it():
    from sipctl.cli.text import math_text as _math_text

    assert _math_text("(3*g**2*l**2 - 92*g*k*l*m)/(24*K_B*(g*l*m - 10*k))") == \
        "(3 g^2 l^2 - 92 g k l m)/(24 K_B (g l m - 10 k))"


def test_a_run_that_has_not_settled_says_by_when_and_how_to_go_on():
    code, out, _ = run("simulate", "--scenario", "table1-2", "--t-final", "1")
    assert code == 0 and "did not settle within 0.05 rad of q_d = [0, 0] by t = 1 s" in out
    assert "hint: a longer --t-final, or --t-final auto" in out
    code, out, _ = run("simulate", "--scenario", "table1-3", "--t-final", "auto")
    assert code == 0 and "reached q_d" in out and "hint" not in out


def test_settings_marked_in_a_message_are_the_only_words_spelt_as_options():
    """A library error marks the words that are settings (sipctl.errors.setting): Python prints
    the names, the command line its options, and no other word is touched (the fixed-step
    limit used to read "the adaptive --integrator (--integrator radau)")."""
    import pickle

    import sipctl as lib
    from sipctl.errors import ParameterError, setting

    with pytest.raises(ParameterError) as caught:
        lib.simulate(integrator="rk4", h=1e-9)
    text = str(caught.value)
    assert "use a larger h or the adaptive integrator (integrator radau)" in text
    assert "\x1f" not in text and caught.value.parameters == ("h", "integrator")
    again = pickle.loads(pickle.dumps(caught.value))  # as a Dask worker's error arrives
    assert str(again) == text and again.render(str.upper) == caught.value.render(str.upper)
    done = sipctl("simulate", "--integrator", "rk4", "--h", "1e-9")
    assert done.returncode == 2
    assert "use a larger --h or the adaptive integrator (--integrator radau)" in done.stderr
    assert "steps of --h = 1e-09 s" in done.stderr
    err = ParameterError(f"{setting('box')} box: choose a smaller {setting('box')}")
    assert str(err) == "box box: choose a smaller box" and err.render(lambda n: "--" + n) == \
        "--box box: choose a smaller --box"


def test_a_gain_is_named_by_the_option_that_set_it():
    """A gain out of range is named by the option the user wrote: --KP, or --pd-kp for PD's
    K_P (the paper's name K_P is both); a law's own constraint by the paper's name (K_B > 0)."""
    for args, option in ((("--KB", "0"), "K_B must be > 0"), (("--KP", "1e300"), "--KP must be at most"),
                         (("--controller", "pd", "--pd-kp", "1e300"), "--pd-kp must be at most")):
        done = sipctl("simulate", *args)
        assert done.returncode == 2 and option in done.stderr, done.stderr
