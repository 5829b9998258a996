"""The settling definition (issue 8) on trajectories built by hand, and ``t_final="auto"``."""

import math

import numpy as np
import pytest

from sipctl import metrics
from sipctl.model.catalogue import controller
from sipctl.params import PhysicalParams
from sipctl.simulation.runner import simulate
from sipctl.simulation.trajectory import Trajectory

T = np.arange(11) * 1.0  # 0, 1, ..., 10 s


def traj_of(error_theta0, error_theta1=None, status="ok", tol=0.05):
    """A trajectory whose samples have the given errors against q_d = [0.2, -0.1]."""
    q_d = np.array([0.2, -0.1])
    e1 = np.zeros_like(error_theta0) if error_theta1 is None else np.asarray(error_theta1)
    q = q_d + np.column_stack([error_theta0, e1])
    x = np.column_stack([q, np.zeros_like(q)])
    return Trajectory(t=T[:len(q)], x=x, tau=np.zeros(len(q)), controller=controller("pd"),
                      params=PhysicalParams(), q_d=q_d, integrator="hand", status=status, settle_tol=tol)


def test_a_run_that_leaves_and_reenters_the_band_settles_when_it_last_reenters():
    e = [1.0, 0.5, 0.04, 0.01, -0.03, 0.2, -0.06, 0.049, 0.0, -0.01, 0.02]  # out again at t = 5, 6
    tr = traj_of(e)
    assert tr.settle_time == 7.0 and tr.reached
    assert metrics.settling_index(np.abs(e), 0.05) == 7


def test_the_band_is_closed_and_both_coordinates_count():
    tr = traj_of([0.3, 0.05, 0.05, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    assert tr.settle_time == 1.0  # |e| == tol is inside
    tr = traj_of(np.zeros(11), [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -0.051, 0.0, 0.0])
    assert tr.settle_time == 9.0  # theta1 alone leaves the band at t = 8


def test_a_run_that_never_enters_the_band_has_no_settling_time():
    tr = traj_of(np.linspace(1.0, 0.06, 11))
    assert tr.settle_time is None and not tr.reached
    assert tr.final_error == pytest.approx(0.06)


def test_a_run_that_ends_outside_the_band_has_no_settling_time():
    tr = traj_of([0.5, 0.01, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.07])
    assert tr.settle_time is None and not tr.reached


def test_a_run_inside_from_the_start_settles_at_zero():
    assert traj_of(np.full(11, 0.01)).settle_time == 0.0


def test_an_unfinished_integration_has_no_settling_time_even_inside_the_band():
    tr = traj_of(np.full(11, 0.01), status="failed")
    assert tr.settle_time is None and not tr.reached


def test_nan_samples_count_as_outside():
    assert metrics.settling_index(np.array([0.0, np.nan, 0.0]), 0.05) == 2
    assert metrics.settling_index(np.array([0.0, 0.0, np.nan]), 0.05) is None


def test_hold_index_finds_the_first_sample_held_long_enough():
    e = np.array([1.0, 0.01, 0.01, 0.2, 0.01, 0.01, 0.01, 0.01, 0.01, 0.01, 0.01])
    assert metrics.hold_index(T, e, 0.05, hold=2.0) == 6  # inside from t = 4, held 2 s at t = 6
    assert metrics.hold_index(T, e, 0.05, hold=1.0) == 2  # the first streak already holds 1 s
    assert metrics.hold_index(T, e, 0.05, hold=7.0) is None


def test_trajectory_reports_metrics_as_properties_and_a_short_repr():
    tr = traj_of([1.0, 0.5, 0.04, 0.01, -0.03, 0.2, -0.06, 0.049, 0.0, -0.01, 0.02])
    d = tr.to_dict()
    assert d["reached"] is True and d["settle_time_s"] == 7.0 and d["settle_tol"] == 0.05
    assert d["final_error"] == pytest.approx(0.02) and d["final_speed"] == 0.0
    assert tr.rmse.shape == (2,) and tr.q.shape == (11, 2) and tr.dq.shape == (11, 2)
    assert tr.state_names == ("theta0", "theta1", "dtheta0", "dtheta1")
    text = repr(tr)
    assert len(text.splitlines()) <= 4 and "reached" in text and "t = 7 s" in text


def test_t_final_auto_stops_once_settled_and_held_without_rerunning():
    ctrl, p = controller("pd"), PhysicalParams()
    auto = simulate(ctrl, p, (0.3, -0.2), t_final="auto", hold=2.0)
    assert auto.ok and auto.reached and auto.stats["stopped"] == "held"
    assert auto.t[-1] == pytest.approx(auto.settle_time + 2.0, abs=0.011)
    fixed = simulate(ctrl, p, (0.3, -0.2), t_final=float(auto.t[-1]))
    np.testing.assert_allclose(auto.x, fixed.x, atol=1e-6)  # the same run, cut at the hold
    assert auto.settle_time == fixed.settle_time


@pytest.mark.parametrize("integrator", ["scipy-lsoda", "rk4"])
def test_t_final_auto_works_with_every_integrator(integrator):
    tr = simulate(controller("pd"), PhysicalParams(), (0.3, -0.2), t_final="auto", hold=1.0,
                  integrator=integrator, h=1e-3)
    assert tr.ok and tr.reached and tr.t[-1] < 60


def test_t_final_auto_gives_up_at_the_cap_and_says_so():
    tr = simulate(controller("none"), PhysicalParams(), (0.5, 0.0), t_final="auto", t_cap=3.0)
    assert tr.ok and not tr.reached and tr.t[-1] == 3.0 and tr.stats["stopped"] == "cap"
    assert "cap" in tr.message and math.isfinite(tr.final_error)
