"""A limited actuator (issue 19, first slice): ``tau_max`` clips the applied torque in the
generated plant, so every path that runs a closed loop sees the same saturated plant."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import sipctl
from sipctl.model.calls import BufferedCall
from sipctl.model.catalogue import catalogue, model
from sipctl.simulation.integrators import INTEGRATORS
from tests.helpers import assert_one_line_error, json_of
from tests.helpers import sipctl as cli


def lsoda_reference(scenario: str, tau_max: float, t_final: float = 10.0) -> np.ndarray:
    """The end state of the saturated closed loop, written here and apart from the toolkit's:
    the generated law (commanded torque) and the generated plant *without* a limit, the clip
    applied in this function, SciPy's LSODA at rtol 1e-11 (its own error about 1e-10)."""
    spec = sipctl.settings.resolve({"scenario": scenario})
    free = spec.params.vector()
    assert free[-1] == math.inf  # the plant below applies no limit of its own
    law = BufferedCall(catalogue().controller(spec.controller).function("ctrl"))
    plant = BufferedCall(model().function("forward_dynamics"))
    gains, q_d = spec.gains.vector(), np.array(spec.q_d)

    def f(_t, x):
        tau = float(law(x, q_d, free, gains)[0][0])
        return plant(x, min(max(tau, -tau_max), tau_max), free)[1].copy()

    sol = solve_ivp(f, (0.0, t_final), np.r_[spec.q0, spec.dq0], method="LSODA", rtol=1e-11, atol=1e-12)
    assert sol.success
    return sol.y[:, -1]


@pytest.mark.parametrize("scenario, tau_max", [("table1-2", 5.0), ("fig5-pd", 1.0)])
def test_a_saturated_run_matches_an_independent_lsoda_reference(scenario, tau_max):
    """The default run (adaptive Radau IIA at rtol 1e-6, step control across the kinks, no
    event location) ends within 1e-6 of the reference at 10 s (measured: 5e-8 and 1.6e-7),
    saturated for a measurable time, its applied torque never beyond the limit."""
    run = sipctl.simulate(scenario, t_final=10, tau_max=tau_max)
    ref = lsoda_reference(scenario, tau_max)
    assert np.max(np.abs(run.x[-1] - ref)) < 1e-6
    assert run.time_saturated > 0.1 and np.max(np.abs(run.tau)) == tau_max
    assert np.max(np.abs(run.tau_law)) > tau_max  # the law asked for more
    np.testing.assert_array_equal(run.tau, np.clip(run.tau_law, -tau_max, tau_max))


def test_a_limit_above_the_peak_torque_is_the_unlimited_run_exactly():
    free = sipctl.simulate("table1-2", t_final=10)
    roomy = sipctl.simulate("table1-2", t_final=10, tau_max=1.01 * free.peak_torque)
    np.testing.assert_array_equal(roomy.x, free.x)
    np.testing.assert_array_equal(roomy.tau, free.tau)
    np.testing.assert_array_equal(roomy.tau_law, free.tau)
    assert roomy.time_saturated == 0.0 and free.tau_law is None and free.time_saturated == 0.0


@pytest.mark.parametrize("integrator", sorted(INTEGRATORS))
def test_every_integrator_sees_the_clipped_plant(integrator):
    """Each integrator of the registry runs the same saturated plant: its applied torque
    peaks at the limit and its end state agrees with the reference to its own accuracy."""
    extra = {"h": 1e-3} if INTEGRATORS[integrator].fixed_step else {}
    run = sipctl.simulate("table1-2", t_final=3, tau_max=5, integrator=integrator, **extra)
    ref = lsoda_reference("table1-2", 5.0, t_final=3)
    assert run.ok and np.max(np.abs(run.tau)) == 5.0
    assert np.max(np.abs(run.x[-1] - ref)) < 1e-4


def test_sampled_control_a_law_of_ones_own_and_a_python_callable_see_it_too(monkeypatch):
    """--control-rate (the held torque is clipped by the plant), a sipctl.Law (its closed loop
    built on the generated forward dynamics) and a Python callable (on the generated plant)."""
    from sipctl.laws import Law

    sampled = sipctl.simulate("table1-2", t_final=3, control_rate=1000, tau_max=5)
    free = sipctl.simulate("table1-2", t_final=3, control_rate=1000)
    assert np.max(np.abs(sampled.tau)) == 5.0 and np.max(np.abs(free.tau)) > 100
    assert sampled.time_saturated > 0.1
    assert np.max(np.abs(sampled.x - free.x)) > 1.0  # the plant clipped the held torque, not only the output

    monkeypatch.setenv("SIPCTL_BACKEND", "serialized")  # no C compile of the law in the suite

    def ida_pbc(q, dq, q_d, g, m):  # eq. (21)
        e = (q[0] - q_d[0]) + (q[1] - q_d[1]) / 2
        damping = g["K_V"] / g["K_B"] * (dq[0] + dq[1] / 2)
        return -g["K_B"] * g["K_P"] * e + m.k * (q[0] / 2 + q[1] / 4) - damping

    law21 = Law("ida_pbc_clip_test", ("K_B", "K_P", "K_V"), ida_pbc, defaults=(10, 25, 1))
    own = sipctl.simulate("table1-2", t_final=3, tau_max=5, controller=law21)
    built_in = sipctl.simulate("table1-2", t_final=3, tau_max=5)
    assert np.max(np.abs(own.x - built_in.x)) < 1e-9 and np.max(np.abs(own.tau)) == 5.0

    law = BufferedCall(catalogue().controller("ida-pbc").function("ctrl"))
    p, g = sipctl.PhysicalParams().vector(), built_in.controller.gains.vector()
    python = sipctl.simulate("table1-2", t_final=3, tau_max=5, integrator="scipy-radau",
                             controller=lambda t, x: float(law(x, [0, 0], p, g)[0][0]))
    assert np.max(np.abs(python.tau)) == 5.0
    assert np.max(np.abs(python.x[-1] - built_in.x[-1])) < 1e-4


def test_sweeps_run_the_limited_plant_and_record_the_limit():
    """The batch pool clips as simulate does: a basin start's summary equals its own run, the
    peak torque is the limit, and the sweep's meta names it."""
    basin = sipctl.sweep_basin(grid=(2, 2), t_final=3, tau_max=5)
    assert basin.meta["params"]["tau_max"] == 5.0
    assert np.nanmax(basin.peak_torque) == 5.0
    i, j = 0, 1
    one = sipctl.simulate(q0=(basin.th0[i], basin.th1[j]), t_final=3, tau_max=5)
    assert basin.peak_torque[i, j] == pytest.approx(one.peak_torque, abs=1e-9)
    free = sipctl.sweep_basin(grid=(2, 2), t_final=3)
    assert free.meta["params"]["tau_max"] is None and np.nanmax(free.peak_torque) > 5.0


@pytest.mark.parametrize("value, says", [("-1", "must be > 0 N m, got -1"), ("0", "must be > 0 N m, got 0"),
                                         ("nan", "not a number"), ("1e300", "must be at most 1e+06"),
                                         ("abc", "not a number")])
def test_a_bad_limit_is_one_line_and_exit_2(value, says):
    option = "--tau-max:" if "number" in says else "--tau-max"
    assert_one_line_error(cli("simulate", "--tau-max", value), f"{option} {says}")
    with pytest.raises(sipctl.ParameterError, match=r"^tau_max\b"):
        sipctl.simulate(tau_max=float(value) if value != "abc" else value)


def test_the_limit_is_in_help_json_and_the_files(tmp_path):
    help_text = cli("simulate", "--help").stdout
    assert "--tau-max" in help_text and "clip(tau" in help_text
    out = json_of(cli("simulate", "--scenario", "table1-2", "--t-final", "2", "--tau-max", "20", "--json",
                      "--out", tmp_path / "run.csv"))
    assert out["tau_max"] == 20.0 and out["params"]["physical"]["tau_max"] == 20.0
    assert out["time_saturated_s"] > 0 and out["peak_torque"] == 20.0 and out["peak_commanded_torque"] > 600
    header = (tmp_path / "run.csv").read_text().splitlines()[0]
    assert header == "t,theta0,theta1,dtheta0,dtheta1,tau,tau_law"
    assert sipctl.io.params_path(tmp_path / "run.csv").read_text().count('"tau_max": 20.0') == 1
    free = json_of(cli("simulate", "--scenario", "table1-2", "--t-final", "2", "--json", "--out",
                       tmp_path / "free.csv"))
    assert free["tau_max"] is None and free["time_saturated_s"] == 0.0
    assert (tmp_path / "free.csv").read_text().splitlines()[0] == "t,theta0,theta1,dtheta0,dtheta1,tau"


def test_an_equilibrium_under_a_torque_the_actuator_cannot_apply_is_refused():
    assert_one_line_error(cli("equilibria", "--tau", "30", "--tau-max", "20"),
                          "--tau = 30 N m is beyond the actuator's limit --tau-max = 20 N m")
    assert len(sipctl.equilibria(tau=10, tau_max=20)) == len(sipctl.equilibria(tau=10))


@pytest.mark.xdist_group("python-control")
def test_the_linearisation_is_inside_the_actuators_limit():
    """sipctl.control.linearize takes B inside the limit (the clip's slope is 1 there): the same
    B, and the same LQR gains, with a limit; a torque at or beyond the limit is refused."""
    ctl = pytest.importorskip("sipctl.control")
    limited = sipctl.PhysicalParams(tau_max=0.5)
    np.testing.assert_array_equal(ctl.linearize(limited).B, ctl.linearize().B)
    assert ctl.lqr(limited) == ctl.lqr()
    with pytest.raises(sipctl.ParameterError, match="inside the actuator's limit"):
        ctl.linearize(limited, tau=0.5)
