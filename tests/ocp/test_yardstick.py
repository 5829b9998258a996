"""The yardstick (issue 20, point 3): the optimum spends less than every controller that reaches
by the same horizon under the same limit, and its Pareto front behaves as an optimum must."""

import numpy as np
import pytest

import sipctl
from sipctl.ocp import yardstick as ys
from tests.helpers import assert_one_line_error
from tests.helpers import sipctl as cli

START = ((np.pi / 4, -np.pi / 4), "[pi/4, -pi/4]")


# one worker computes the module's fixture once (pytest-xdist --dist loadgroup)
pytestmark = pytest.mark.xdist_group("yardstick")


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    out = tmp_path_factory.mktemp("yardstick")
    said: list[str] = []
    res = ys.yardstick(t_final=3.0, tau_grid=(None, 1.5), controllers=("lqr", "pd", "nmpc"), intervals=12,
                       substeps=1, pareto_horizons=(2.0, 3.0), pareto_tau=(None, 1.5), starts=[START],
                       out_dir=out, progress=said.append)
    return res, out, said


def test_the_optimum_is_below_every_controller_that_reaches(small):
    res, _, _ = small
    reached = 0
    for row in res.rows:
        opt = row["optimum"]
        assert opt["success"], opt
        for run in row["runs"].values():
            if run["reached"]:
                reached += 1
                assert opt["best"] < run["effort"]  # tau_max 1.5: LQR 1.5503 against 1.5480 (2 N = 24)
        if "best_from" not in opt:
            assert opt["effort_2n"] <= opt["effort"] * (1 + 1e-6)  # a finer hold can only do better
    assert reached >= 2  # LQR and NMPC settle from Table I test 1's start by 3 s


def test_the_pareto_front_falls_with_the_horizon(small):
    """Every horizon with the table's hold length (here 0.25 s): a longer horizon can rest at q_d
    (an equilibrium at tau = 0) for its extra intervals, so the optimal effort does not rise with
    T (to the solver's tolerance and its local optima: 0.5 %)."""
    res, _, _ = small
    assert [p["intervals"] for p in res.pareto[:2]] == [8, 12]
    for tau in (None, 1.5):
        efforts = [p["best"] for p in res.pareto if p["tau_max"] == tau]
        assert len(efforts) == 2 and efforts[1] <= efforts[0] * 1.005


def test_a_front_point_that_is_the_tables_problem_is_not_solved_twice(small):
    """At the table's start, horizon and hold length the front's point is the table's own
    optimum: its solve is reused (here T = 3 s, two limits), so 2 optima + 6 runs + 2 new points."""
    res, _, said = small
    assert len(said) == 10 and all(line.startswith("[") and "/10]" in line for line in said)
    for tau, row in zip((None, 1.5), res.rows, strict=True):
        point = next(p for p in res.pareto if p["tau_max"] == tau and p["t_final"] == 3.0)
        assert point["best"] == row["optimum"]["best"] and point["status"] == row["optimum"]["status"]


def test_a_looser_limit_gets_a_tighter_limits_optimum_when_its_own_is_worse():
    """The NLP is not convex: measured, from q_sv in 10 s the solve without a limit ended at 6.68
    and the one under 2 N m at 5.74, which is feasible without a limit. The looser problem gets
    the tighter one's optimum, marked, its own kept; a failed looser solve gets it too."""
    group = [(2.0, {"success": True, "best": 5.742}), (5.0, {"success": False, "status": "Infeasible"}),
             (np.inf, {"success": True, "best": 6.678})]
    ys._carry_over(group)
    (_, tight), (_, failed), (_, free) = group
    assert "best_from" not in tight
    assert failed["success"] and failed["best"] == 5.742 and failed["best_from"] == 2.0
    assert free["best"] == 5.742 and free["own_best"] == 6.678 and free["best_from"] == 2.0
    group = [(2.0, {"success": True, "best": 5.0}), (np.inf, {"success": True, "best": 4.0})]
    ys._carry_over(group)
    assert "best_from" not in group[1][1] and group[1][1]["best"] == 4.0
    same = 1.2457 * (1 + 1e-9)
    group = [(2.0, {"success": True, "best": 1.2457}), (np.inf, {"success": True, "best": same})]
    ys._carry_over(group)  # the same optimum to the solver's tolerance: not marked
    assert "best_from" not in group[1][1]


def test_the_report_and_its_files(small):
    res, out, _ = small
    text = (out / "yardstick.md").read_text()
    assert "| [pi/4, -pi/4] | none |" in text and "(x" in text and "Pareto front" in text
    assert (out / "pareto.png").stat().st_size > 10_000 and (out / "yardstick.json").is_file()
    header, rows = res.table()
    assert len(rows) == 2 and len(header) == 3 + 3


def test_bad_settings_are_one_line_errors():
    with pytest.raises(sipctl.ParameterError, match="unknown controller"):
        ys.yardstick(controllers=("bogus",), starts=[START])
    with pytest.raises(sipctl.ParameterError, match="tau_max"):
        ys.yardstick(tau_grid=(-1,), starts=[START])
    assert_one_line_error(cli("yardstick", "--tau-grid", "fast"), "--tau-grid")
