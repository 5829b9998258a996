"""The generated whole-trajectory drivers: every output time is hit, at any tolerance."""

import functools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sipctl.errors import ParameterError
from sipctl.model.catalogue import controller
from sipctl.params import PhysicalParams
from sipctl.simulation.runner import simulate


@settings(max_examples=15, deadline=None)
@given(tol=st.floats(1e-9, 1e-3), dt=st.sampled_from([0.01, 0.02, 0.037, 0.5]))
def test_every_output_time_is_sampled(tol, dt):
    tr = simulate(controller("pd"), PhysicalParams(), (-1.0, 2.0), t_final=2.0, dt_out=dt,
                  rtol=tol, atol=tol)
    assert tr.ok, tr.message
    n = int(np.floor(2.0 / dt + 1e-9))
    expected = np.arange(n + 1) * dt
    if expected[-1] < 2.0 - 1e-12:  # t_final itself closes the grid
        expected = np.r_[expected, 2.0]
    np.testing.assert_allclose(tr.t, expected, rtol=0, atol=1e-12)
    assert tr.t[-1] == 2.0


def _table1_test1():
    return controller("ida-pbc"), PhysicalParams(), (np.pi / 4, -np.pi / 4)


@functools.cache  # both tolerances are checked against one reference
def _table1_test1_reference():
    # LSODA (ODEPACK, compiled) at 1e-12: within 2e-9 of SciPy's Radau at 1e-12 on every sample
    # (6e-11 at the end), in a fortieth of its time, and a method of another family
    return simulate(*_table1_test1(), t_final=3.0, integrator="scipy-lsoda", rtol=1e-12, atol=1e-12)


@pytest.mark.xdist_group("table1-test1-reference")
@pytest.mark.parametrize("tol", [1e-6, 1e-9])
def test_dense_output_agrees_with_scipy_reference(tol):
    """Table I test 1 (IDA-PBC, k = 1, start [pi/4, -pi/4]), 3 s: every sample, not just the
    end, since the samples come from the steps' collocation polynomials."""
    ref = _table1_test1_reference()
    tr = simulate(*_table1_test1(), t_final=3.0, rtol=tol, atol=tol)
    assert tr.ok and ref.ok
    assert np.max(np.abs(tr.x - ref.x)) < 100 * tol
    assert np.max(np.abs(tr.x[-1] - ref.x[-1])) < tol
    if tol >= 1e-6:  # at the default tolerance the steps are longer than the sampling
        assert tr.stats["accepted"] < len(tr.t) - 1


def test_unstable_gains_stop_quickly_with_a_reason():
    tr = simulate(controller("ida-pbc", (10.0, -1000.0, 1.0)), PhysicalParams(), (0.1, 0.0),
                  t_final=10.0)
    assert tr.status in ("diverged", "failed")
    assert "at t = " in tr.message
    assert tr.stats["attempts"] < 100_000  # stopped early, did not grind on
    assert len(tr.t) >= 1 and len(tr.t) == len(tr.x)


def test_sampled_control_is_a_zero_order_hold_checked_against_scipy():
    """--control-rate: the law at t_k = k / rate, its torque held on [t_k, t_k+1). An
    independent implementation (SciPy's DOP853 period by period on the generated forward
    dynamics, at 1e-13: within 1e-10 of the run, SciPy's Radau at 1e-11 within 4e-10, in a
    twentieth of Radau's time) gives the same run."""
    from scipy.integrate import solve_ivp

    from sipctl.model import generated
    from sipctl.model.calls import BufferedCall

    p, ctrl, rate, T = PhysicalParams(), controller("ida-pbc"), 1000.0, 0.1  # the transient: 0.05 s
    q0 = (-6.18754099, 6.87201864)  # Table I test 2: the stiffest start transient
    tr = simulate(ctrl, p, q0, t_final=T, control_rate=rate, rtol=1e-10, atol=1e-10)
    law = BufferedCall(generated.function("ctrl_ida_pbc"))
    fd = BufferedCall(generated.function("sip_forward_dynamics"))
    x, xs, taus = np.r_[q0, 0.0, 0.0], [], []
    for k in range(int(T * rate)):
        tau = float(law(x, [0, 0], p.vector(), ctrl.gains.vector())[0][0])
        if k % 10 == 0:
            xs.append(x.copy())
            taus.append(tau)
        sol = solve_ivp(lambda _t, y, u=tau: fd(y, u, p.vector())[1].copy(), (k / rate, (k + 1) / rate), x,
                        method="DOP853", rtol=1e-13, atol=1e-13)
        x = sol.y[:, -1]
    np.testing.assert_allclose(tr.x[:-1], xs, rtol=0, atol=1e-8)
    np.testing.assert_allclose(tr.tau[:-1], taus, rtol=1e-9)  # the torque held at each sample
    assert tr.stats["control_updates"] == 100 and tr.stats["control_rate_hz"] == rate


def test_sampled_control_tends_to_the_continuous_law_as_the_rate_grows():
    args = (controller("pd"), PhysicalParams(), (-1.0, 2.0))
    continuous = simulate(*args, t_final=0.5, rtol=1e-9, atol=1e-9)  # the largest gaps: in the first 0.5 s
    gaps = [np.abs(simulate(*args, t_final=0.5, control_rate=r, rtol=1e-9, atol=1e-9).x - continuous.x).max()
            for r in (250, 1000, 4000)]
    assert gaps[0] > gaps[1] > gaps[2] and gaps[2] < 0.3 * gaps[1]  # first order in the period


def test_sampled_control_needs_the_generated_driver_and_a_positive_rate():
    args = (controller("pd"), PhysicalParams(), (0.1, 0.0))
    with pytest.raises(ParameterError, match="integrator radau"):
        simulate(*args, t_final=0.1, control_rate=100, integrator="scipy-radau")
    with pytest.raises(ParameterError, match="control_rate"):
        simulate(*args, t_final=0.1, control_rate=0.0)
