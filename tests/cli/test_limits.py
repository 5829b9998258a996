"""Limits on every size and number (issue 9): runs that do not fit in memory are refused
before they start, with the estimate and the limit; integers only where integers are meant;
numbers that overflow are one line and exit code 2, never an internal error, a NaN in the
JSON or a RuntimeWarning with a source line."""

import json
import math
import resource
import subprocess
import sys

import pytest

from sipctl import limits
from sipctl.angles import parse_integer
from sipctl.errors import ParameterError
from sipctl.model import equilibrium
from sipctl.params import Gains, PhysicalParams
from tests.helpers import assert_one_line_error, sipctl
from tests.helpers import main_every_warning as main  # every warning an error


def assert_refused(result, fragment: str) -> None:
    code, _, err = result
    assert code == 2, (code, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1 and fragment in lines[0], err


def _address_space_2gb() -> None:
    resource.setrlimit(resource.RLIMIT_AS, (2 << 30, 2 << 30))  # an old sipctl fails fast, not the machine


@pytest.mark.parametrize("args", [
    ["simulate", "--t-final", "1e9"],
    ["simulate", "--dt", "1e-300"],
    ["simulate", "--dt", "1e-9", "--t-final", "1"],
    ["sweep", "basin", "--grid", "100000", "100000"],
    ["sweep", "robustness", "--n", "1e9"],
    ["sweep", "gains", "--grid", "100000", "100000"],
    ["sweep", "basin", "--t-final", "1e9", "--grid", "2", "2"],
])
def test_what_does_not_fit_in_memory_is_refused_with_the_estimate_and_the_limit(args):
    proc = subprocess.run([sys.executable, "-m", "sipctl", *args], capture_output=True, text=True,
                          timeout=120, preexec_fn=_address_space_2gb)
    assert_one_line_error(proc, "needs about")
    assert "more than the limit of" in proc.stderr


def test_the_memory_limit_can_be_set(monkeypatch):
    monkeypatch.setenv("SIPCTL_MAX_MEMORY", "1M")  # 1001 samples fit, 2001 do not
    assert main("simulate", "--controller", "pd", "--t-final", "10", "--json")[0] == 0
    assert_refused(main("simulate", "--controller", "pd", "--t-final", "20"), "limit of 1 MB")
    monkeypatch.setenv("SIPCTL_MAX_MEMORY", "lots")
    assert_refused(main("simulate", "--t-final", "1"), "SIPCTL_MAX_MEMORY must be a size")
    assert limits.human(3 * 2**30) == "3 GB" and limits.samples(10, 0.01) == 1002


@pytest.mark.parametrize("args, fragment", [
    (["sweep", "basin", "--grid", "2.7", "3.2"], "grid must be an integer, got '2.7'"),
    (["sweep", "gains", "--grid", "2.5", "3"], "grid must be an integer"),
    (["sweep", "robustness", "--n", "2.5"], "n must be an integer"),
    (["sweep", "robustness", "--n", "0"], "n must be an integer >= 1"),
    (["sweep", "robustness", "--seed", "-1"], "seed must be an integer >= 0"),
    (["sweep", "robustness", "--seed", "1.5"], "seed must be an integer"),
])
def test_integers_only_where_integers_are_meant(args, fragment):
    horizon = [] if args[1] == "gains" else ["--t-final", "0.1"]  # short, were the run to start
    assert_refused(main(*args, *horizon), fragment)


def test_parse_integer():
    assert parse_integer("100", "n") == 100 and parse_integer("1e3", "n") == 1000
    assert parse_integer(7, "n") == 7
    assert parse_integer("18446744073709551615", "seed") == 2**64 - 1  # exact, not through a float
    for bad in ("2.7", True, "pi", "nan"):
        with pytest.raises(ParameterError):
            parse_integer(bad, "n")


@pytest.mark.parametrize("args, fragment", [
    (["stability", "--KP", "1e308"], "KP (K_P) must be at most 1e+09"),
    (["stability", "--m", "1e308"], "m must be at most 1e+06"),
    (["equilibria", "--m", "1e308", "--json"], "m must be at most 1e+06"),
    (["simulate", "--q0", "1e308", "0"], "q0 must be within"),
    (["simulate", "--qd", "1e300", "0"], "q_d must be within"),
    (["simulate", "--dq0", "0", "-1e7"], "dq0 must be within"),
    (["equilibria", "--tau", "1e308"], "tau must be at most"),
    (["simulate", "--KP", "\udcff"], "KP must be a number"),  # a non-UTF-8 byte, as Python decodes argv
    (["sweep", "gains", "--kp-range", "0", "1e308"], "K_P values must be finite"),
    (["sweep", "basin", "--th0-range", "-1e9", "1e9", "--grid", "2", "2", "--t-final", "0.1"],
     "th0-range must be within"),  # the CLI names its flag (the library: th0_range)
])
def test_numbers_that_overflow_are_one_line_and_exit_2(args, fragment):
    assert_refused(main(*args), fragment)


def test_a_non_utf8_argument_from_the_shell_is_one_line_and_exit_2():
    proc = subprocess.run([sys.executable, "-m", "sipctl", "simulate", "--KP", b"\xff"], capture_output=True,
                          text=True, timeout=120)
    assert_one_line_error(proc, "KP must be a number")


@pytest.mark.parametrize("text, fragment", [
    ("KP = " + "9" * 400, "KP is out of range (an integer of about 400 digits)"),
    ("q0 = [" + "9" * 400 + ", 0]", "q0 is out of range"),
    ("m = " + "9" * 5000, "an integer with too many digits"),
])
def test_config_numbers_too_long_for_a_float_are_one_line_and_exit_2(tmp_path, text, fragment):
    cfg = tmp_path / "run.toml"
    cfg.write_text(text + "\n")
    assert_refused(main("simulate", "--config", cfg), fragment)


def test_stability_without_gravity_is_answered_in_valid_json():
    code, out, err = main("stability", "--g", "0", "--json")
    assert code == 0, err
    report = json.loads(out)
    assert report["k_over_lgm"] is None and report["open_loop_stable"] is True  # k > 0 holds it up
    code, out, err = main("stability", "--g", "0")
    assert code == 0 and "undefined (l g m = 0)" in out and err == ""


def test_equilibria_refuse_a_box_their_start_grid_cannot_cover():
    assert_refused(main("equilibria", "--box", "1e4", "1e4"), "choose a smaller --box")


def test_the_equilibrium_start_grid_scales_with_the_box():
    assert equilibrium.start_grid(equilibrium.DEFAULT_BOX) == equilibrium.DEFAULT_STARTS
    assert equilibrium.start_grid((1.0, 1.0)) == equilibrium.DEFAULT_STARTS  # never coarser
    assert equilibrium.start_grid((8 * math.pi, 16 * math.pi)) == (81, 161)  # the spacing is kept
    with pytest.raises(ParameterError, match="Newton starts"):
        equilibrium.start_grid((1e4, 1e4))


def test_equilibria_in_a_larger_box_say_how_they_searched(monkeypatch):
    code, out, err = main("equilibria", "--box", "20", "30", "--json")
    assert code == 0 and err == ""  # inside the verified domain (24 pi x 48 pi): no warning
    res = json.loads(out)
    assert res["starts"] == list(equilibrium.start_grid((20, 30)))
    assert [e["stable"] for e in res["equilibria"]] == [True, False, True]
    from sipctl.model import generated  # a box beyond the verified domain says so, in one line

    monkeypatch.setattr(generated, "verified_domain", lambda: {"theta0": 15.0, "theta1": 30.0})
    code, out, err = main("equilibria", "--box", "20", "30", "--json")
    assert code == 0 and "verified domain" in err and len(err.strip().splitlines()) == 1, err


def test_parameters_and_gains_have_ranges():
    with pytest.raises(ParameterError, match="at most 1e\\+06"):
        PhysicalParams(k=-2e6)
    with pytest.raises(ParameterError, match="at most 1e\\+09"):
        Gains("pd", (1e10, 1.0), ("kp", "kd"))
    assert PhysicalParams(m=1e6, l=1e-3, g=0.0).m == 1e6


def test_sizes_that_overflow_before_their_check_are_refused_in_one_line():
    """Issue 24, point 4: each of these was an internal error, exit 1 (an OverflowError or NumPy's
    "Maximum allowed size exceeded" before the size check); exit 2 and one line now."""
    for args, words in ((("sweep", "robustness", "--n", "1e308"), "memory"),
                        (("sweep", "gains", "--grid", "1e308", "1"), "memory"),
                        (("simulate", "--control-rate", "1e300", "--t-final", "1"), "memory"),
                        (("equilibria", "--box", "1e308", "1"), "Newton starts")):
        assert_one_line_error(sipctl(*args), words)
