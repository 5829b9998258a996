"""The generated whole-trajectory drivers: every output time is hit, at any tolerance."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sipctl.controllers import controller
from sipctl.params import PhysicalParams
from sipctl.simulation import simulate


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


@pytest.mark.parametrize("tol", [1e-6, 1e-9])
def test_dense_output_agrees_with_scipy_reference(tol):
    """Table I test 1 (IDA-PBC, k = 1, start [pi/4, -pi/4]), 3 s: every sample, not just the
    end, since the samples come from the steps' collocation polynomials."""
    args = (controller("ida-pbc"), PhysicalParams(), (np.pi / 4, -np.pi / 4))
    ref = simulate(*args, t_final=3.0, integrator="scipy-radau", rtol=1e-12, atol=1e-12)
    tr = simulate(*args, t_final=3.0, rtol=tol, atol=tol)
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
