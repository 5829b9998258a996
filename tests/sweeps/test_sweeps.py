"""Sweeps on small grids: the batched integrator agrees with single runs, the Fig. 3 map from
the generated linearisation agrees with the exact boundary, the mismatched loop reduces to
the nominal one at zero spread, and interrupted sweeps resume."""

import numpy as np
import pytest

import sipctl.sweeps.cluster
from sipctl import sweeps
from sipctl.errors import ParameterError
from sipctl.model.catalogue import controller
from sipctl.params import PhysicalParams
from sipctl.simulation.pool import rollout_pool
from sipctl.simulation.runner import simulate
from sipctl.sweeps import store
from sipctl.sweeps.torque_budget import budget

P = PhysicalParams()
Q_LEFT = (-6.18754099, 6.87201864)


@pytest.mark.parametrize("name", ["ida-pbc", "pd", "fl"])
def test_rollout_pool_matches_adaptive_simulate(name):
    rng = np.random.default_rng(1)
    q0 = np.vstack([Q_LEFT, rng.uniform([-6, -18], [6, 18], (3, 2))])
    x0 = np.column_stack([q0, np.zeros((4, 2))])
    ctrl = controller(name)
    res = rollout_pool(ctrl, x0, (0, 0), P.vector(), t_final=3.0)
    assert np.all(res.status == 1)
    for i, q in enumerate(q0):
        tr = simulate(ctrl, P, q, t_final=3.0)
        assert np.max(np.abs(res.x_final[i] - tr.x[-1])) < 1e-4
        assert res.peak_torque[i] == pytest.approx(tr.peak_torque, rel=1e-3)  # sampled differently


def test_basin_reports_reach_time_and_peak_torque():
    res = sweeps.basin(controller("pd"), P, grid=(3, 2), th0_range=(-1, 1), th1_range=(-2, 2),
                       t_final=4.0, tol=0.5)
    assert res.reached.shape == (3, 2)
    assert np.all(res.status == 1)
    r = res.reached
    assert np.all(np.isfinite(res.time_to_reach[r])) and np.all(np.isnan(res.time_to_reach[~r]))
    assert np.all((res.time_to_reach[r] >= 0) & (res.time_to_reach[r] <= 4.0))
    assert np.all(res.final_error[r] <= 0.5) and np.all(res.final_error[~r] > 0.5)
    assert np.all(res.peak_torque > 0)


def test_basin_resume_continues_an_interrupted_file(tmp_path):
    out = tmp_path / "basin.npz"
    kwargs = dict(grid=(4, 2), th0_range=(-1, 1), th1_range=(-2, 2), t_final=2.0)
    full = sweeps.basin(controller("fl"), P, out=out, **kwargs)
    meta, arrays = store.load(out)
    assert meta["sweep"] == "basin" and np.all(arrays["status"] == 1)
    assert arrays["status"].shape == (4, 2)  # the grid's shape
    arrays["status"].reshape(-1)[::2] = 0  # pretend half of the runs were interrupted
    arrays["reached"].reshape(-1)[::2] = False
    store.save(out, meta, arrays)
    seen = []
    resumed = sweeps.basin(controller("fl"), P, out=out, resume=True,
                           progress=lambda d, t: seen.append((d, t)), **kwargs)
    assert seen[0] == (4, 8) and seen[-1] == (8, 8)
    np.testing.assert_array_equal(resumed.reached, full.reached)
    np.testing.assert_allclose(resumed.final_error, full.final_error)
    with pytest.raises(ParameterError, match="different settings"):
        sweeps.basin(controller("fl"), P, out=out, resume=True, **{**kwargs, "t_final": 3.0})


def test_gain_map_linearisation_agrees_with_exact_boundary_off_the_boundary():
    k = np.linspace(0.3, 4.0, 38)
    kp = np.linspace(-5.0, 60.0, 40)
    gm = sweeps.gains(k, kp, K_B=10.0, K_V=1.0, params=P)
    assert gm.stable_boundary.any() and (~gm.stable_boundary).any()
    assert len(gm.disagreements()) == 0
    # the boundary is where the slowest eigenvalue crosses zero: just above it the loop is stable
    i = int(np.argmin(np.abs(k - 1.0)))
    above = sweeps.gains([k[i]], [gm.kp_min[i] * (1 + 1e-3)], params=P)
    below = sweeps.gains([k[i]], [gm.kp_min[i] * (1 - 1e-3)], params=P)
    assert above.stable_linearisation[0, 0] and not below.stable_linearisation[0, 0]


def test_gain_map_has_no_stable_point_below_k_min():
    gm = sweeps.gains([0.5, 0.9], [1.0, 100.0, 1e4], params=P)
    assert not gm.stable_linearisation.any() and not gm.stable_boundary.any()


def test_robustness_at_zero_spread_reproduces_the_nominal_run():
    ctrl = controller("ida-pbc")
    res = sweeps.robustness(ctrl, P, spread=0.0, n=2, t_final=3.0)
    tr = simulate(ctrl, P, Q_LEFT, t_final=3.0)
    np.testing.assert_allclose(res.rmse[0], tr.rmse, rtol=1e-4)
    assert res.cost[0] == pytest.approx(tr.control_cost, rel=1e-4)


def test_robustness_perturbs_only_m_D_k_beta_and_resumes(tmp_path):
    plants = sweeps.perturbed_plants(P, 0.2, 50, seed=3)
    nominal = P.vector()
    assert np.allclose(plants[:, [1, 3]], nominal[[1, 3]])  # l, g untouched
    ratio = plants[:, [0, 2, 4, 5]] / nominal[[0, 2, 4, 5]]
    assert np.all((ratio >= 0.8) & (ratio <= 1.2)) and np.ptp(ratio) > 0.2
    out = tmp_path / "rob.npz"
    kwargs = dict(spread=0.2, n=4, seed=3, t_final=2.0, out=out)
    full = sweeps.robustness(controller("pd"), P, **kwargs)
    meta, arrays = store.load(out)
    arrays["status"][2:] = 0
    store.save(out, meta, arrays)
    resumed = sweeps.robustness(controller("pd"), P, resume=True, **kwargs)
    np.testing.assert_allclose(resumed.rmse, full.rmse)
    assert 0.0 <= full.to_dict()["success_rate"] <= 1.0


def test_mismatched_plant_changes_the_run_and_matching_model_does_not():
    ctrl = controller("pd")
    heavy = PhysicalParams(m=1.3)
    x0 = np.array([[0.4, -0.3, 0.0, 0.0]])
    same = rollout_pool(ctrl, x0, (0, 0), P.vector(), t_final=2.0, model=P.vector())
    nominal = simulate(ctrl, P, x0[0, :2], t_final=2.0)
    np.testing.assert_allclose(same.x_final[0], nominal.x[-1], atol=1e-6)
    mismatched = rollout_pool(ctrl, x0, (0, 0), heavy.vector(), t_final=2.0, model=P.vector())
    reference = simulate(ctrl, heavy, x0[0, :2], t_final=2.0, model=P)
    np.testing.assert_allclose(mismatched.x_final[0], reference.x[-1], atol=1e-6)
    assert np.max(np.abs(mismatched.x_final[0] - nominal.x[-1])) > 1e-3


@pytest.mark.xdist_group("dask")  # the Dask tests on one xdist worker, one at a time
def test_basin_on_a_local_dask_cluster_equals_the_local_run(monkeypatch, dask_cluster):
    monkeypatch.setattr(sipctl.sweeps.cluster, "DASK_CHUNK", 5)  # 12 runs: three tasks
    kwargs = dict(grid=(4, 3), th0_range=(-1, 1), th1_range=(-2, 2), t_final=2.0)
    local = sweeps.basin(controller("pd"), P, **kwargs)
    limited = PhysicalParams(tau_max=0.5)  # the workers run the plant's actuator limit too
    local_limited = sweeps.basin(controller("pd"), limited, **kwargs)
    remote = sweeps.basin(controller("pd"), P, dask=dask_cluster, **kwargs)
    remote_limited = sweeps.basin(controller("pd"), limited, dask=dask_cluster, **kwargs)
    remote_budget = budget(["pd", "lqr"], P, tau_max=[0.5, 5.0], dask=dask_cluster, **kwargs)
    local_budget = budget(["pd", "lqr"], P, tau_max=[0.5, 5.0], **kwargs)
    np.testing.assert_allclose(remote_budget.final_error, local_budget.final_error, rtol=0, atol=1e-12)
    np.testing.assert_allclose(remote_budget.final_error[0, 0], local_limited.final_error, rtol=0, atol=1e-12)
    assert np.max(remote_limited.peak_torque) == 0.5 < np.max(remote.peak_torque)
    np.testing.assert_allclose(remote_limited.final_error, local_limited.final_error, rtol=0, atol=1e-12)
    assert np.all(remote.status == 1)
    np.testing.assert_array_equal(remote.reached, local.reached)
    np.testing.assert_allclose(remote.final_error, local.final_error, rtol=0, atol=1e-12)
    np.testing.assert_allclose(remote.peak_torque, local.peak_torque, rtol=0, atol=1e-9)


@pytest.mark.parametrize("dt", [0.4, 0.6, 3.0])
def test_pool_and_simulate_share_the_output_grid_when_t_final_is_not_a_multiple(dt):
    ctrl = controller("pd")
    tr = simulate(ctrl, P, (-1.0, 2.0), t_final=1.0, dt_out=dt)
    assert tr.ok and tr.t[-1] == 1.0 and np.all(np.diff(tr.t) <= dt + 1e-12)
    res = rollout_pool(ctrl, np.array([[-1.0, 2.0, 0.0, 0.0]]), (0, 0), P.vector(),
                              t_final=1.0, dt_out=dt)
    assert res.status[0] == 1 and res.samples[0] == len(tr.t)
    np.testing.assert_allclose(res.rmse[0], tr.rmse, rtol=1e-10)
    assert res.control_cost[0] == pytest.approx(tr.control_cost, rel=1e-10)


def test_starts_inside_the_ball_reach_it_at_time_zero():
    res = sweeps.basin(controller("ida-pbc"), P, grid=(3, 3), th0_range=(-0.2, 0.2),
                       th1_range=(-0.2, 0.2), t_final=1.0, tol=0.5)
    assert res.reached.all()
    assert np.all(res.time_to_reach >= 0)


def test_a_diverging_run_keeps_only_the_samples_before_it():
    ctrl = controller("ida-pbc", (10.0, -1000.0, 1.0))
    tr = simulate(ctrl, P, (0.1, 0.0), t_final=10.0)
    res = rollout_pool(ctrl, np.array([[0.1, 0.0, 0.0, 0.0]]), (0, 0), P.vector(), t_final=10.0)
    assert tr.status == "diverged" and res.status[0] == 2
    assert res.samples[0] == len(tr.t)
    np.testing.assert_allclose(res.x_final[0], tr.x[-1], rtol=1e-9)


def test_a_lone_run_in_the_pool_is_padded_with_finished_lanes():
    """Issue 9: a batch call with fewer live runs than columns pads with a finished run, whose
    attempts cost nothing (it used to pad with copies of the live run: 64 times the work)."""
    res = rollout_pool(controller("pd"), np.array([[Q_LEFT[0], Q_LEFT[1], 0.0, 0.0]]), (0, 0), P.vector(),
                       t_final=1.0)
    assert res.status[0] == 1 and res.attempts[0] > 0
    assert res.stats["attempts_computed"] == res.attempts[0]


def test_a_sweep_does_not_overwrite_unfinished_work(tmp_path):
    """After a Ctrl-C, `sweep basin --grid 5 5 --out b3.npz` replaced a partial 40 x 40 file
    without a word (issue 22, point 4): now refused in one line unless --force."""
    from tests.helpers import assert_one_line_error
    from tests.helpers import sipctl as cli

    out = tmp_path / "b3.npz"
    small = ["--th0-range", "-1 1", "--th1-range", "-2 2", "--t-final", "1", "--out", out]
    assert cli("sweep", "basin", "--grid", "3 2", *small).returncode == 0
    assert cli("sweep", "basin", "--grid", "3 2", *small).returncode == 0  # finished, same settings: again
    assert_one_line_error(cli("sweep", "basin", "--grid", "2 2", *small), "--force")  # other settings
    meta, arrays = store.load(out)
    arrays["status"][0, 0] = 0  # an interrupted sweep
    store.save(out, meta, arrays)
    assert_one_line_error(cli("sweep", "basin", "--grid", "3 2", *small), "1 runs not done; --resume")
    assert_one_line_error(cli("sweep", "budget", "--grid", "1 1", "--controllers", "pd", "--tau-max", "1",
                              *small), "--force")
    assert cli("sweep", "basin", "--grid", "3 2", *small, "--resume").returncode == 0
    assert cli("sweep", "basin", "--grid", "2 2", *small, "--force").returncode == 0
    assert store.load(out)[0]["grid"] == [2, 2]
    other = tmp_path / "mine.npz"
    np.savez(other, x=np.ones(3))
    assert_one_line_error(cli("sweep", "basin", "--grid", "2 2", *small[:-1], other), "not a sweep file")
    assert np.load(other)["x"].tolist() == [1, 1, 1]  # untouched
