"""Exact early stops (issue 23): the certificate's level is verified, it applies only where
Proposition 2 does, and stopped runs have the full runs' reached, settling time and status."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from sipctl.model.catalogue import controller
from sipctl.params import PhysicalParams
from sipctl.simulation import certificate
from sipctl.simulation.pool import rollout_pool
from sipctl.simulation.runner import simulate
from sipctl.simulation.sensors import Sensor
from sipctl.sweeps.basin_of_attraction import basin

TOL = 0.05


def ida(k: float, **params) -> tuple:
    p = PhysicalParams(k=k, **params)
    return controller("ida-pbc", None, p), p


@pytest.mark.parametrize("k", [1.0, 2.0])
def test_level_is_below_v_d_on_a_much_finer_boundary_grid(k):
    """The verified lower bound (grid of 2,049 points per edge less M delta^2 / 8) is below the
    minimum of V_d on a grid 10x finer, and c is below that with the stated margin."""
    ctrl, p = ida(k)
    lv = certificate.ida_pbc_level(ctrl, p.vector(), (0.0, 0.0), TOL)
    assert lv is not None and lv.v_target < lv.c < lv.boundary_lower_bound <= lv.grid_min
    u = np.linspace(-TOL, TOL, 20 * certificate.BOUNDARY_POINTS + 1)
    edges = np.vstack([np.column_stack([np.full_like(u, s), u]) for s in (-TOL, TOL)]
                      + [np.column_stack([u, np.full_like(u, s)]) for s in (-TOL, TOL)])
    X = np.column_stack([edges, np.zeros_like(edges)])
    v_d = certificate.desired_energy(X, (0.0, 0.0), p.vector(), ctrl.gains.vector())  # at rest H_d = V_d
    assert lv.boundary_lower_bound <= v_d.min()
    depth = lv.boundary_lower_bound - lv.v_target
    assert lv.margin == pytest.approx(certificate.MARGIN_REL * depth, rel=1e-6)


def test_no_certificate_where_proposition_2_does_not_hold():
    """A torque limit, sampled control, a sensor, a model unlike the plant, another controller,
    K_V < 0: no certificate (and the reason)."""
    ctrl, p = ida(1.0)
    v = p.vector()
    assert certificate.why_not(ctrl, v) is None
    assert certificate.why_not(ctrl, PhysicalParams(tau_max=2.0).vector()) == "a torque limit"
    assert certificate.why_not(ctrl, v, control_rate=100.0) == "sampled control"
    assert certificate.why_not(ctrl, v, sensor=Sensor(noise_std=(0.01, 0.01))) == "a sensor"
    assert "model" in certificate.why_not(ctrl, v, model=PhysicalParams(m=1.1).vector())
    assert certificate.why_not(controller("pd", None, p), v) == "no certificate for pd"
    bad = dataclasses.replace(ctrl, gains=dataclasses.replace(ctrl.gains, values=(10.0, 25.0, -1.0)))
    assert certificate.ida_pbc_level(bad, v, (0.0, 0.0), TOL) is None


def test_pool_early_stops_are_exact_on_300_starts():
    """300 starts at rest (k = 2, Table I's gains), 30 s at 0.05 s samples: with early stops,
    status and settling time equal the full runs' start by start; some did stop."""
    ctrl, p = ida(2.0)
    rng = np.random.default_rng(23)
    x0 = np.column_stack([rng.uniform(-2.5, 2.5, 300), rng.uniform(-7, 7, 300), np.zeros((300, 2))])
    full = rollout_pool(ctrl, x0, (0.0, 0.0), p.vector(), t_final=30.0, dt_out=0.05)
    early = rollout_pool(ctrl, x0, (0.0, 0.0), p.vector(), t_final=30.0, dt_out=0.05, early_stop=True)
    np.testing.assert_array_equal(early.status, full.status)
    np.testing.assert_array_equal(early.settle_time, full.settle_time)
    stopped = early.stopped_early
    assert stopped.sum() >= 30 and not full.stopped_early.any()
    assert early.stats["early_stop"]["stopped"] == stopped.sum() > 0
    assert np.all(early.t_stop[stopped] < 30.0) and np.all(np.isnan(early.rmse[stopped]))
    assert np.all(early.peak_torque[stopped] <= full.peak_torque[stopped])  # a lower bound
    np.testing.assert_array_equal(early.peak_torque[~stopped], full.peak_torque[~stopped])


def test_pool_with_a_torque_limit_never_stops_early():
    ctrl, p = ida(2.0, tau_max=50.0)
    x0 = np.array([[0.3, -0.5, 0.0, 0.0]])
    r = rollout_pool(ctrl, x0, (0.0, 0.0), p.vector(), t_final=25.0, dt_out=0.05, early_stop=True)
    assert not r.stopped_early.any() and r.stats["early_stop"]["no_certificate"] == ["a torque limit"]


def test_auto_runs_end_certified_with_the_held_runs_outcome():
    """``t_final="auto"``: with early stops the run ends at the certified sample, before the
    hold, with the same reached, settling time and status as without."""
    ctrl, p = ida(2.0)
    ends = []
    for q0 in [(0.5, -1.0), (-1.2, 3.0), (2.0, 0.4), (0.05, 0.02)]:
        a = simulate(ctrl, p, q0, t_final="auto")
        b = simulate(ctrl, p, q0, t_final="auto", early_stop=False)
        assert (a.reached, a.settle_time, a.status) == (b.reached, b.settle_time, b.status)
        assert a.t_end <= b.t_end
        ends.append(a.stats["stopped"])
        if a.stats["stopped"] == "certified":
            assert a.stats["early_stop"]["t_stop"] == a.t_end < b.t_end
    assert "certified" in ends


def test_basin_file_marks_stopped_runs_and_resumes(tmp_path):
    """The NPZ holds t_stop; a stopped run's final_error is NaN (not computed); the file
    resumes (its invariants hold) and the summary counts the stops."""
    ctrl, p = ida(2.0)
    out = tmp_path / "basin.npz"
    res = basin(ctrl, p, grid=(4, 4), th0_range=(-1.0, 1.0), th1_range=(-2.0, 2.0), t_final=30.0,
                dt_out=0.05, out=out)
    stopped = np.isfinite(res.t_stop)
    assert stopped.any() and np.all(np.isnan(res.final_error[stopped]))
    assert np.all(np.isfinite(res.final_error[~stopped]))
    summary = res.to_dict()
    assert summary["stopped_early"] == stopped.sum() and summary["simulated_s_saved"] > 0
    level = summary["certificate"]
    assert summary["early_stop"] is True and level["c"] > level["V_d_at_q_d"]
    with np.load(out) as f:
        assert "t_stop" in f.files
    again = basin(ctrl, p, grid=(4, 4), th0_range=(-1.0, 1.0), th1_range=(-2.0, 2.0), t_final=30.0,
                  dt_out=0.05, out=out, resume=True)
    np.testing.assert_array_equal(again.t_stop, res.t_stop)
