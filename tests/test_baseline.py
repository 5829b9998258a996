"""The benchmark's plain NumPy baseline is the same model as the generated code (eq. (1),
with eq. (21) and the Sec. IV-B laws): otherwise the speed ratios compare different things."""

import numpy as np
import pytest

from benchmarks import baseline  # importable through pytest's pythonpath = ["."]
from sipctl.model import generated

PARAMS = np.array([*baseline.PARAMS.values(), np.inf])  # the paper's plant, no actuator limit


@pytest.mark.parametrize(("name", "law", "gains"), [
    ("ida_pbc", baseline.ida_pbc, (10.0, 25.0, 1.0)),
    ("pd", baseline.pd, (3.0, 0.01)),
    ("fl", baseline.fl, (1.0, 1.0)),
])
def test_baseline_closed_loop_matches_generated_rhs(name, law, gains):
    f = generated.function(f"closed_loop_{name}")
    rng = np.random.default_rng(7)
    points = [np.zeros(4), np.array([0.3, 0.0, 0.2, -0.1]), np.r_[baseline.Q_LEFT, 0.0, 0.0]]
    points += list(rng.uniform(-8, 8, (20, 4)))
    for x in points:
        q_d = rng.uniform(-1, 1, 2)
        ref = np.asarray(f(x, q_d, PARAMS, gains)[0]).ravel()
        mine = baseline.closed_loop(x, law, q_d, baseline.PARAMS, gains)
        assert np.max(np.abs(mine - ref)) <= 1e-8 * max(1.0, np.max(np.abs(ref)))


def test_baseline_inertia_gravity_coriolis_match_generated():
    rng = np.random.default_rng(3)
    for x in rng.uniform(-6, 6, (10, 4)):
        B, Cqd, G, _ = baseline.model(x[:2], x[2:], **baseline.PARAMS)
        B_gen = np.asarray(generated.function("sip_inertia")(x[:2], PARAMS))
        G_gen = np.asarray(generated.function("sip_gravity")(x[:2], PARAMS)).ravel()
        assert np.allclose(B, B_gen, rtol=1e-10, atol=1e-12)
        assert np.allclose(G, G_gen, rtol=1e-10, atol=1e-12)
        assert np.allclose(Cqd, np.asarray(generated.function("sip_coriolis")(x, PARAMS)[1]).ravel(),
                           rtol=1e-9, atol=1e-12)
