"""Accuracy of the default integrator (issue 4): the final state after 10 s of Table I,
test 2 is within 1e-6 of a tight-tolerance reference.

The reference is SciPy's Radau (an independent implementation of Radau IIA, order 5, with
its own step-size control and Newton iteration) on the generated closed-loop right-hand side
and its generated Jacobian, at rtol = atol = 1e-10: its final state is within 4e-12 of its own
run at 1e-12 (measured; 3 s instead of 10 s), so about 1e-11 from the truth for this stiff
run, far inside the 1e-6 checked. It is cross-checked against the generated adaptive Radau
at rtol = atol = 1e-12, so a fault in either would show. Test 2 is the hardest of Table I:
it starts at the far side equilibrium q_sv and passes through torques of several hundred
N m and closed-loop eigenvalues of several hundred 1/s (docs/model.md).
"""

import numpy as np
import pytest

from sipctl.settings import DEFAULTS, run

pytestmark = pytest.mark.xdist_group("run-accuracy")  # one worker computes the reference once


@pytest.fixture(scope="module")
def reference():
    _, traj = run({"scenario": "table1-2", "t_final": 10, "integrator": "scipy-radau", "rtol": 1e-10,
                    "atol": 1e-10})
    assert traj.ok and traj.t[-1] == pytest.approx(10.0)
    return traj.x[-1]


def test_references_agree_with_each_other(reference):
    _, tight = run({"scenario": "table1-2", "t_final": 10, "integrator": "radau", "rtol": 1e-12,
                  "atol": 1e-12})
    np.testing.assert_allclose(tight.x[-1], reference, rtol=0, atol=1e-9)


def test_default_integrator_final_state_within_1e_6_of_reference(reference):
    spec, traj = run({"scenario": "table1-2", "t_final": 10})
    assert spec.integrator == DEFAULTS["integrator"] == "radau" and spec.t_final == 10.0
    assert traj.ok
    np.testing.assert_allclose(traj.x[-1], reference, rtol=0, atol=1e-6)
