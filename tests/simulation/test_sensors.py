"""What a sampled law sees (issue 19, second slice): noise, quantisation, delay and estimated
rates (sipctl.simulation.sensors), checked against a sensor written here from its description."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import sipctl
from sipctl.model import generated
from sipctl.model.calls import BufferedCall
from sipctl.model.catalogue import controller
from sipctl.params import PhysicalParams
from sipctl.simulation.runner import simulate
from sipctl.simulation.sensors import Sensor
from tests.helpers import assert_one_line_error, json_of
from tests.helpers import sipctl as cli

Q0 = (-6.18754099, 6.87201864)  # q_sv, k = 1: Fig. 5's start (IDA-PBC's Table I gains do not
# survive a delay of a few ms at 500 Hz: its closed loop has modes near -300 +- 460i 1/s)


def reference(sensor: Sensor, rate: float, T: float, q0=Q0, tau_max: float = math.inf):
    """The sampled closed loop with ``sensor``, from the module docstring of
    sipctl.simulation.sensors: SciPy's DOP853 period by period on the generated forward dynamics
    (at 1e-13: as close to the run as its Radau at 1e-11, in a tenth of the time), the delayed
    states from its dense output, the noise, quantisation and rate filter by hand."""
    p, ctrl = PhysicalParams(tau_max=None if tau_max == math.inf else tau_max), controller("pd")
    law = BufferedCall(generated.function("ctrl_pd"))
    fd = BufferedCall(generated.function("sip_forward_dynamics"))
    rng = np.random.default_rng(sensor.seed)
    std = np.r_[sensor.noise_std, np.zeros(4 - len(sensor.noise_std))]
    x0 = np.r_[q0, 0.0, 0.0]
    x, pieces, xs, taus = x0.copy(), [], [], []
    q_before, v = None, x0[2:].copy()
    alpha = None if sensor.cutoff is None else 1 - math.exp(-2 * math.pi * sensor.cutoff / rate)

    def state_at(t):
        if t <= 0:
            return x0
        for a, b, sol in pieces:
            if a < t <= b + 1e-12:
                return sol(t)
        raise AssertionError(t)

    for k in range(int(round(T * rate))):
        t_k = k / rate
        xm = (x if sensor.delay == 0 else state_at(t_k - sensor.delay)) + std * rng.standard_normal(4)
        q, dq = xm[:2], xm[2:]
        if sensor.quantize:
            q = sensor.quantize * np.round(q / sensor.quantize)
        if sensor.velocity == "difference":
            if q_before is None:
                dq = v
            else:
                dq = (q - q_before) * rate
                if alpha is not None:
                    dq = v + alpha * (dq - v)
            v = dq
        q_before = q
        tau = float(law(np.r_[q, dq], [0, 0], p.vector(), ctrl.gains.vector())[0][0])
        xs.append(x.copy())
        taus.append(tau)
        sol = solve_ivp(lambda _t, y, u=tau: fd(y, u, p.vector())[1].copy(), (t_k, (k + 1) / rate), x,
                        method="DOP853", rtol=1e-13, atol=1e-13, dense_output=True)
        pieces.append((t_k, (k + 1) / rate, sol.sol))
        x = sol.y[:, -1]
    return np.array(xs), np.array(taus)


SENSORS = {
    "noise on angles and rates, a delay of 1.7 periods": Sensor(noise_std=(1e-3, 2e-3, 1e-2, 2e-2), seed=7,
                                                              delay=1.7 / 500),
    "quantised, differenced and low-passed, 2 periods late": Sensor(quantize=1e-3, velocity="difference",
                                                                   cutoff=100.0, delay=2 / 500),
    "differenced only": Sensor(velocity="difference"),
}


@pytest.mark.parametrize("name", list(SENSORS))
def test_the_sensor_is_the_documented_one(name):
    """Fig. 5's PD at 500 Hz for 0.2 s (100 periods, the start's transient, where the sensors'
    torques differ most): the toolkit's sampled run with the sensor equals the reference
    written from the documentation, state (every period) and torque."""
    sensor, rate, T = SENSORS[name], 500.0, 0.2
    run = simulate(controller("pd"), PhysicalParams(), Q0, t_final=T, dt_out=1 / rate,
                   control_rate=rate, rtol=1e-10, atol=1e-10, sensor=sensor)
    xs, taus = reference(sensor, rate, T)
    assert run.ok and len(run.t) == len(xs) + 1
    np.testing.assert_allclose(run.x[:-1], xs, rtol=0, atol=1e-8)
    np.testing.assert_allclose(run.tau[:-1], taus, rtol=1e-7, atol=1e-7)
    ideal = simulate(controller("pd"), PhysicalParams(), Q0, t_final=T, dt_out=1 / rate,
                     control_rate=rate, rtol=1e-10, atol=1e-10)
    assert np.max(np.abs(ideal.tau - run.tau)) > 1e-3  # the sensor matters


def test_an_ideal_sensor_is_todays_sampled_run_exactly():
    """Delay 0, noise 0 (given explicitly), measured rates: the run of --control-rate alone,
    bit for bit; a seed gives the same noisy run twice, another seed another."""
    base = sipctl.simulate("table1-2", t_final=0.5, control_rate=1000)
    zero = sipctl.simulate("table1-2", t_final=0.5, control_rate=1000, delay=0, noise_std=(0, 0), seed=5)
    np.testing.assert_array_equal(zero.x, base.x)
    np.testing.assert_array_equal(zero.tau, base.tau)
    assert zero.settings["sensor"]["noise_std"] == [0.0, 0.0] and "sensor" not in base.settings
    tiny = sipctl.simulate("table1-2", t_final=0.5, control_rate=1000, delay=1e-300)  # below t's resolution
    np.testing.assert_array_equal(tiny.x, base.x)
    a, b, c = (sipctl.simulate("table1-1", t_final=0.5, control_rate=500, noise_std=(0.01, 0.01), seed=s)
               for s in (1, 1, 2))
    np.testing.assert_array_equal(a.x, b.x)
    assert np.max(np.abs(a.x - c.x)) > 1e-4


def test_a_limited_actuator_and_a_late_sensor_together():
    """The two non-idealities compose: the held, clipped torque and the delayed state."""
    sensor, rate, T = Sensor(delay=0.7 / 500), 500.0, 0.3
    run = simulate(controller("pd"), PhysicalParams(tau_max=2.0), Q0, t_final=T, dt_out=1 / rate,
                   control_rate=rate, rtol=1e-10, atol=1e-10, sensor=sensor)
    xs, taus = reference(sensor, rate, T, tau_max=2.0)
    np.testing.assert_allclose(run.x[:-1], xs, rtol=0, atol=1e-8)
    np.testing.assert_allclose(run.tau_law[:-1], taus, rtol=1e-7, atol=1e-7)
    assert np.max(np.abs(run.tau)) == 2.0


@pytest.mark.parametrize("args, says", [
    (("--noise-std", "0.01", "0.01"), "a sensor is sampled: --noise-std needs --control-rate"),
    (("--delay", "0.01", "--quantize", "0.1"), "--quantize, --delay need --control-rate"),
    (("--control-rate", "500", "--noise-std", "-1", "0"), "--noise-std must be finite and >= 0"),
    (("--control-rate", "500", "--noise-std", "0.1"), "--noise-std takes 2 values"),
    (("--control-rate", "500", "--delay", "-0.1"), "--delay must be >= 0 s"),
    (("--control-rate", "500", "--quantize", "0"), "--quantize must be > 0 rad"),
    (("--control-rate", "500", "--velocity-filter", "kalman"), "invalid choice: 'kalman'"),
    (("--control-rate", "500", "--velocity-cutoff", "10"), "it needs --velocity-filter difference"),
    (("--control-rate", "500", "--seed", "-1"), "--seed must be an integer >= 0"),
    (("--control-rate", "500", "--noise-std", "0", "0", "0.1", "0.1", "--velocity-filter", "difference"),
     "noise on the rates needs measured rates"),
])
def test_bad_sensor_settings_are_one_line_and_exit_2(args, says):
    assert_one_line_error(cli("simulate", *args), says)


def test_the_sensor_is_in_help_json_and_params(tmp_path):
    help_text = cli("simulate", "--help").stdout
    for flag in ("--noise-std", "--seed", "--quantize", "--delay", "--velocity-filter", "--velocity-cutoff"):
        assert flag in help_text
    out = json_of(cli("simulate", "--scenario", "fig5-pd", "--t-final", "1", "--control-rate", "500",
                      "--noise-std", "0.001", "0.001", "--delay", "0.003", "--json",
                      "--out", tmp_path / "r.csv"))
    assert out["params"]["sensor"] == {"noise_std": [0.001, 0.001], "seed": 0, "quantize": None,
                                       "delay": 0.003, "velocity_filter": "measured", "velocity_cutoff": None}
    assert '"delay": 0.003' in sipctl.io.params_path(tmp_path / "r.csv").read_text()


def test_the_torque_at_the_instant_a_law_fails_is_the_failed_one(monkeypatch):
    """A law that gives NaN ends the run there; the sample at that instant reports that NaN
    (the sensor is not read a second time for the instant: it once fell back to the undelayed
    state and a new noise draw)."""
    import casadi as ca

    from sipctl.laws import Law

    monkeypatch.setenv("SIPCTL_BACKEND", "serialized")
    def nan_window(q, dq, q_d, g, m):  # NaN while 1 < theta0 < 1.05: the delayed state is inside,
        return ca.if_else(ca.logic_and(q[0] > 1, q[0] < 1.05), np.nan, 0 * q[0])  # the present beyond

    run = sipctl.simulate(controller=Law("nan_window", (), nan_window), q0=(0.5, 0), t_final=3, dt=0.001,
                          control_rate=1000, delay=0.02)
    assert run.status == "diverged" and "the law gave tau = nan" in run.message
    assert run.x[-1, 0] > 1.05  # the undelayed state is outside the window
    assert run.t[-1] == pytest.approx(0.374) and math.isnan(run.tau[-1]) and np.all(np.isfinite(run.tau[:-1]))


def test_the_last_sample_of_a_run_that_is_not_whole_periods_differences_over_the_time_that_passed():
    """T = 0.2013 s at 500 Hz: the last instant is 1.3 ms after the one before, and the
    differenced rates the law is given there are (q(T) - q(0.2)) / 1.3 ms."""
    T = 0.2013
    run = simulate(controller("pd"), PhysicalParams(), Q0, t_final=T, dt_out=1e-4, control_rate=500,
                   sensor=Sensor(velocity="difference"))
    i = int(np.argmin(np.abs(run.t - 0.2)))
    assert run.t[-1] == T and run.t[i] == pytest.approx(0.2)
    q, q_before = run.x[-1, :2], run.x[i, :2]
    law = BufferedCall(generated.function("ctrl_pd"))
    given = np.r_[q, (q - q_before) / (T - 0.2)]
    expected = float(law(given, [0, 0], PhysicalParams().vector(), [3.0, 0.01])[0][0])
    assert run.tau[-1] == pytest.approx(expected, rel=1e-9, abs=1e-12)


def test_output_samples_between_the_delayed_measurements_are_the_reference():
    """Output samples every 0.7 ms, measurements 1.7 periods late at 500 Hz: the two kinds of
    request interleave within each period; at the common times the run is the reference."""
    sensor, rate, T = SENSORS["noise on angles and rates, a delay of 1.7 periods"], 500.0, 0.2
    run = simulate(controller("pd"), PhysicalParams(), Q0, t_final=T, dt_out=7e-4, control_rate=rate,
                   rtol=1e-10, atol=1e-10, sensor=sensor)
    xs, _ = reference(sensor, rate, T)
    common = np.arange(0, T, 0.014)  # multiples of both 0.7 ms and 2 ms
    at = [int(np.argmin(np.abs(run.t - t))) for t in common]
    np.testing.assert_allclose(run.x[at], xs[[int(round(t * rate)) for t in common]], rtol=0, atol=1e-8)


def test_sensor_values_are_checked_in_python_too():
    for kwargs, says in (({"seed": -1}, "seed"), ({"seed": 1.5}, "seed"),
                         ({"noise_std": "0.1 x"}, "noise_std"), ({"noise_std": (1e308, 0)}, "noise_std"),
                         ({"quantize": 1e-320}, "quantize"),
                         ({"delay": math.inf}, "delay")):
        with pytest.raises(sipctl.ParameterError, match=says):
            Sensor(**kwargs)


def test_a_short_option_after_the_noise_is_an_option():
    done = cli("simulate", "--scenario", "fig5-pd", "--t-final", "0.1", "--control-rate", "500",
               "--noise-std", "0.01", "0.01", "-q", "--json")
    assert json_of(done)["params"]["sensor"]["noise_std"] == [0.01, 0.01]
