"""``sipctl assess`` (issue 19): the four controllers under ideal and realistic conditions,
each row the run its command gives."""

import json
import shlex

import numpy as np
import pytest

import sipctl
from sipctl.paper.assessment import IDEAL, REALISTIC, Conditions, assess
from tests.helpers import assert_one_line_error, json_of
from tests.helpers import sipctl as cli

QUICK = Conditions("realistic", tau_max=5.0, control_rate=200.0, noise_std=(0.01, 0.01), seed=2, delay=0.003)


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    out = tmp_path_factory.mktemp("assess")
    return out, assess(out, realistic=QUICK, controllers=("pd", "lqr"), t_final=2.0, studies=True,
                       budget_grid=(2, 2), delay_max=0.004, delay_resolution=0.002)


def test_every_row_is_the_run_of_its_command(quick):
    _, res = quick
    assert len(res.rows) == 2 * 2 * 3  # conditions x controllers x Table I's starts
    for row in (res.rows[0], res.rows[4], res.rows[7], res.rows[-1]):
        args = shlex.split(row["command"])
        assert args[:2] == ["sipctl", "simulate"]
        run = json_of(cli(*args[1:], "--json"))
        assert run["peak_torque"] == pytest.approx(row["peak_torque"], rel=1e-12)
        assert run["control_cost"] == pytest.approx(row["cost"], rel=1e-12)
        assert (run["settle_time"] if run["reached"] else None) == row["settle_time_s"]
    realistic = [r for r in res.rows if r["condition"] == "realistic"]
    assert all(r["peak_torque"] <= 5.0 for r in realistic)
    assert any(r["time_saturated_s"] > 0 for r in realistic)  # LQR asks for more than 5 N m


def test_the_ideal_rows_are_the_papers_runs(quick):
    _, res = quick
    row = next(r for r in res.rows
               if r["condition"] == "ideal" and r["controller"] == "pd" and r["start"] == "q_sv")
    tr = sipctl.simulate("fig5-pd", t_final=2.0)
    assert row["peak_torque"] == tr.peak_torque and row["rmse"] == [float(v) for v in tr.rmse]
    assert row["tau_squared"] == pytest.approx(np.trapezoid(tr.tau**2, tr.t), rel=1e-12)


def test_the_report_and_its_files(quick):
    out, res = quick
    text = (out / "report.md").read_text()
    assert "## Ideal: continuous control" in text and "## Realistic: tau_max = 5 N m, 200 Hz" in text
    assert "![torque budget](budget.png)" in text and "![delay margin](delay.png)" in text
    data = json.loads((out / "assess.json").read_text())
    assert data["conditions"]["realistic"]["delay"] == 0.003 and len(data["runs"]) == 12
    assert set(data["studies"]["delay"]["by_controller"]) == {"pd", "lqr"}
    for f in ("budget.png", "delay.png", "budget.npz", "delay.npz"):
        assert (out / f).stat().st_size > 1000


def test_the_default_realistic_set_is_the_one_stated():
    assert REALISTIC.settings() == {"tau_max": 20.0, "control_rate": 200.0, "noise_std": (0.01, 0.01),
                                    "seed": 0, "delay": 0.005}
    assert IDEAL.settings() == {}


@pytest.mark.parametrize("args, words", [
    (["--tau-max", "-1"], "--tau-max"), (["--control-rate", "0"], "--control-rate"),
    (["--delay", "-0.1"], "--delay"), (["--noise-std", "-1", "0"], "--noise-std"),
    (["--budget-grid", "3"], "--budget-grid"), (["--k", "stiff"], "--k")])
def test_assess_refuses_bad_settings_in_one_line(tmp_path, args, words):
    assert_one_line_error(cli("assess", "--out", tmp_path / "a", *args), words)
    assert not (tmp_path / "a").exists()  # nothing written before the settings are checked


def test_the_commands_carry_every_number_exactly():
    """A row's command gave 6 digits (--k 1.23457, --seed 1.23457e+07): another run."""
    cond = Conditions("realistic", tau_max=20.123456789, control_rate=200.0, noise_std=(0.0123456789, 0.01),
                      seed=12345678, delay=0.0051234567)
    flags = cond.flags()
    assert flags == ["--tau-max", "20.123456789", "--control-rate", "200", "--noise-std", "0.0123456789 0.01",
                     "--seed", "12345678", "--delay", "0.0051234567"]
    from sipctl.paper.assessment import _exact

    assert _exact(1.2345678) == "1.2345678" and _exact(2.0) == "2"
    assert _exact(0.1 + 0.2) == "0.30000000000000004"
