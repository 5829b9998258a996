"""Stability analysis (sipctl.analysis): eq. (3) and the exact closed-loop bound on K_P
(Sec. III-A, Fig. 3) agree with the eigenvalues of the generated linearisation (23)."""

import math

import numpy as np
import pytest

from sipctl.errors import ParameterError
from sipctl.model.stability import linear_stability, stability_map, stability_report
from sipctl.params import PhysicalParams


def test_open_loop_threshold_is_eq_3():
    rep = stability_report(PhysicalParams(), 10.0)
    assert rep["open_loop_threshold"] == pytest.approx((13 + 2 * math.sqrt(31)) / 60, rel=1e-12)
    assert rep["k_over_lgm"] == pytest.approx(1 / 9.81)
    assert rep["open_loop_stable"] is False  # docs/model.md: neither k = 1 nor k = 2 is
    assert stability_report(PhysicalParams(k=2.0), 10.0)["open_loop_stable"] is False
    assert stability_report(PhysicalParams(k=4.0), 10.0)["open_loop_stable"] is True


@pytest.mark.parametrize("k, K_B", [(1.0, 10.0), (1.5, 10.0), (2.0, 10.0), (3.0, 5.0), (1.2, 20.0)])
def test_kp_min_separates_stable_from_unstable_linearisations(k, K_B):
    p = PhysicalParams(k=k)
    kp_min = stability_report(p, K_B)["kp_min"]
    assert linear_stability(p, (K_B, kp_min + 0.01 * abs(kp_min) + 1e-3, 1.0))[0]
    assert not linear_stability(p, (K_B, kp_min - 0.01 * abs(kp_min) - 1e-3, 1.0))[0]


def test_table_1_gains_are_stabilising_and_below_k_min_nothing_is():
    assert stability_report(PhysicalParams(k=1.0), 10.0, 25.0)["closed_loop_stable"]
    assert stability_report(PhysicalParams(k=2.0), 10.0, 1.0, 0.1)["closed_loop_stable_eigenvalues"]
    soft = stability_report(PhysicalParams(k=0.9), 10.0, 1000.0)
    assert soft["kp_min"] is None and not soft["closed_loop_stable_eigenvalues"]


def test_stability_map_agrees_with_the_exact_boundary_away_from_it():
    smap = stability_map(PhysicalParams(), 10.0, np.linspace(0.5, 4.0, 8), np.linspace(0.0, 40.0, 9))
    kp_min = np.interp(smap.k, smap.k_curve, np.nan_to_num(smap.kp_curve, nan=np.inf))
    far = np.abs(smap.K_P - kp_min) > 1.0
    predicted = (smap.k > smap.k_min) & (smap.K_P > kp_min)
    assert np.array_equal(predicted[far], smap.stable[far])


def test_k_b_must_be_positive():
    with pytest.raises(ParameterError, match="K_B"):
        stability_report(PhysicalParams(), 0.0)
