"""Every integrator path checks divergence the same way and keeps the same attempt limit
(issue 9): the generated adaptive driver, sampled control and the sweeps' batch pool stop at
the first step whose end (not only the first output sample) is beyond the bound, where SciPy's
terminal event does; the fixed-step integrators check every step, refuse a run that needs
more steps than the limit, and ``radau-fixed`` fails a step whose Newton iteration has not
converged instead of returning a wrong trajectory; ``--h`` sets their step."""

import json
import math

import numpy as np
import pytest

import sipctl
from sipctl import limits
from sipctl import settings as run
from sipctl.errors import ParameterError
from sipctl.model.catalogue import controller
from sipctl.params import PhysicalParams
from sipctl.simulation import divergence
from sipctl.simulation import runner as simulation
from sipctl.simulation.contract import output_grid
from sipctl.simulation.divergence import DIVERGENCE_BOUND
from sipctl.simulation.pool import STATUS, rollout_pool
from tests.helpers import main  # the CLI in-process, RuntimeWarnings as errors

P = PhysicalParams()
Q0 = (math.pi / 4, -math.pi / 4)
UNSTABLE = controller("ida-pbc", (10.0, -1.0, 1.0))  # K_P < 0: |state| passes 1e6 at t = 0.866 s
COARSE = 0.5  # output sampling far coarser than the steps: the blow-up happens between samples


def hit(message: str) -> float:
    assert message.startswith("diverged at t = ") and f"|state| > {DIVERGENCE_BOUND:g}" in message, message
    return float(message.split("t = ")[1].split(" s")[0])


def kept_before(tr, t: float, dt: float) -> None:
    """The samples before the divergence at ``t``, and only those, are kept."""
    assert np.all(np.abs(tr.x) <= DIVERGENCE_BOUND) and tr.t[-1] < t
    assert len(tr.t) == len(tr.x) == np.count_nonzero(output_grid(1.0, dt) < t)


@pytest.fixture(scope="module")
def scipy_hit() -> float:
    tr = simulation.simulate(UNSTABLE, P, Q0, t_final=1.0, integrator="scipy-lsoda")  # the fastest of the 3
    assert tr.status == "diverged"
    return hit(tr.message)


# --- the generated adaptive paths ---------------------------------------------------------------


def test_the_generated_driver_stops_at_the_step_beyond_the_bound_where_scipy_does(scipy_hit):
    for dt in (0.01, COARSE):
        tr = simulation.simulate(UNSTABLE, P, Q0, t_final=1.0, dt_out=dt)
        assert tr.status == "diverged", (dt, tr.status, tr.message)  # was "ok" at dt = 0.5
        assert abs(hit(tr.message) - scipy_hit) < 1e-5, (dt, tr.message)
        kept_before(tr, hit(tr.message), dt)


def test_sampled_control_stops_at_the_step_beyond_the_bound_whatever_the_sampling():
    hits = []
    for dt in (0.01, COARSE):
        tr = simulation.simulate(UNSTABLE, P, Q0, t_final=1.0, dt_out=dt, control_rate=100.0)
        assert tr.status == "diverged", (dt, tr.status, tr.message)
        hits.append(hit(tr.message))
        kept_before(tr, hits[-1], dt)
    assert hits[0] == hits[1] < COARSE * 2  # the steps do not depend on the output grid


def test_a_sweep_run_diverges_where_simulate_does():
    for dt in (0.01, COARSE):
        alone = simulation.simulate(UNSTABLE, P, Q0, t_final=1.0, dt_out=dt)
        res = rollout_pool(UNSTABLE, np.array([[*Q0, 0.0, 0.0]]), (0.0, 0.0), P.vector(), t_final=1.0,
                           dt_out=dt)
        assert STATUS[res.status[0]] == "diverged", dt  # was "ok" at dt = 0.5
        assert res.t_end[0] == alone.t[-1] and res.samples[0] == len(alone.t)
        np.testing.assert_array_equal(res.x_final[0], alone.x[-1])
        assert res.attempts[0] == alone.stats["attempts"]  # no attempts spent beyond the event


# --- the fixed-step integrators -------------------------------------------------------------------


@pytest.mark.parametrize(("name", "K_P", "h", "dt"), [
    ("rk4", -1.0, 2e-4, COARSE),
    # near the blow-up the stiffness grows without bound: the fixed Radau IIA step's Newton
    # iteration converges there only for steps this small
    ("radau-fixed", -100.0, 1e-6, 0.025),
])
def test_fixed_steps_are_checked_at_every_step_not_only_at_the_samples(name, K_P, h, dt):
    ctrl = controller("ida-pbc", (10.0, K_P, 1.0))
    coarse = simulation.simulate(ctrl, P, Q0, t_final=2 * dt, dt_out=dt, integrator=name, h=h)
    assert coarse.status == "diverged", coarse.message
    t = hit(coarse.message)
    assert t < 2 * dt and f"(fixed steps of h = {h:g} s)" in coarse.message  # was "at t = 2 dt"
    kept_before(coarse, t, dt)
    # with a sample at every step end, a check at the samples is a check at every step
    fine = simulation.simulate(ctrl, P, Q0, t_final=t + h, dt_out=h, integrator=name, h=h)
    assert fine.status == "diverged" and hit(fine.message) == pytest.approx(t, abs=1e-12)
    assert coarse.stats["steps"] == fine.stats["steps"] == round(t / h)


@pytest.fixture(scope="module")
def table1_2() -> run.RunSpec:
    return run.resolve({"scenario": "table1-2"})


def test_radau_fixed_fails_where_its_newton_iteration_does_not_converge(table1_2):
    spec = table1_2
    args = (spec.make_controller(), spec.params, spec.q0)
    tr = simulation.simulate(*args, t_final=0.05, integrator="radau-fixed", h=1e-3)
    assert tr.status == "failed", tr.message  # was "ok", tens of rad off after 10 s
    assert "did not converge at h = 0.001 s" in tr.message and "smaller h" in tr.message
    assert "integrator radau" in tr.message  # the Python setting, not the CLI flag
    t = float(tr.message.split("t = ")[1].split(" s")[0])
    assert 0 < t < 0.05 and tr.t[-1] <= t and len(tr.t) == len(tr.x)
    # where it converges, the check lets the run through, and the run is right
    good = simulation.simulate(*args, t_final=0.05, integrator="radau-fixed", h=1e-4)
    ref = simulation.simulate(*args, t_final=0.05, rtol=1e-9, atol=1e-9)
    assert good.ok and np.max(np.abs(good.x[:, :2] - ref.x[:, :2])) < 2e-5


def test_radau_fixed_failure_is_exit_3_with_one_line():
    code, out, err = main("simulate", "--scenario", "table1-2", "--integrator", "radau-fixed",
                          "--h", "1e-3", "--t-final", "0.05", "--json")
    assert code == 3, err
    assert json.loads(out)["status"] == "failed"
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "simulation failed" in lines[0] and "h = 0.001 s" in lines[0], err


def test_fixed_step_runs_beyond_the_attempt_limit_are_refused_before_they_start(monkeypatch):
    monkeypatch.setattr(divergence, "MAX_ATTEMPTS", 1000)
    with pytest.raises(ParameterError, match=r"takes about 2e\+03 steps, more than the limit of 1,000 step"):
        simulation.simulate(controller("pd"), P, Q0, t_final=2.0, integrator="rk4", h=1e-3)
    tr = simulation.simulate(controller("pd"), P, Q0, t_final=1.0, integrator="rk4", h=1e-3)  # at the limit
    assert tr.ok and tr.stats["steps"] == 1000


def test_the_step_estimate_is_the_steps_taken():
    tr = simulation.simulate(controller("pd"), P, Q0, t_final=0.105, dt_out=0.01, integrator="rk4", h=3e-3)
    assert tr.stats["steps"] == limits.fixed_steps(0.105, 0.01, 3e-3) == 10 * 4 + 2


def test_a_fixed_step_run_too_long_for_the_limit_is_exit_2_with_the_estimate():
    code, _, err = main("simulate", "--integrator", "rk4", "--h", "1e-7", "--t-final", "1")
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "1e+07 steps" in lines[0] and "2,000,000" in lines[0], err


# --- --h ----------------------------------------------------------------------------------------------


def test_h_sets_the_fixed_step_from_the_cli_and_the_api():
    code, out, _ = main("simulate", "--controller", "pd", "--integrator", "rk4", "--h", "2e-3",
                        "--t-final", "0.1", "--json")
    res = json.loads(out)
    assert code == 0 and res["stats"]["h"] == 2e-3 and res["stats"]["steps"] == 50
    assert res["params"]["h"] == 2e-3
    tr = sipctl.simulate(controller="pd", integrator="radau-fixed", h=2e-3, t_final=0.1)
    assert tr.stats["h"] == 2e-3 and tr.stats["steps"] == 50 and tr.settings["h"] == 2e-3
    assert "h" not in sipctl.simulate(controller="pd", t_final=0.1).settings  # adaptive: no h


@pytest.mark.parametrize(("flags", "fragment"), [
    (["--h", "1e-3"], "h is the step of the fixed-step integrators"),  # the adaptive default
    (["--integrator", "scipy-lsoda", "--h", "1e-3"], "scipy-lsoda chooses its own steps"),
    (["--integrator", "rk4", "--h", "0.1"], "must not exceed --dt"),
    (["--integrator", "rk4", "--h", "-1"], "h must be > 0"),
])
def test_h_is_refused_where_it_cannot_mean_a_step(flags, fragment):
    code, _, err = main("simulate", "--t-final", "0.1", *flags)
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and fragment in lines[0], err
