"""Equilibria of eq. (2) (sipctl.equilibrium) and the Table I presets (sipctl.presets)."""

import math

import numpy as np
import pytest

from sipctl.errors import ParameterError
from sipctl.model import generated
from sipctl.model.equilibrium import find_equilibria, side_equilibrium, sweep_by_value
from sipctl.params import PhysicalParams
from sipctl.presets import get_scenario, list_scenarios, scenarios

K1 = PhysicalParams()  # docs/model.md's parameters, k = 1
THRESHOLD = (13 + 2 * math.sqrt(31)) / 60  # eq. (3)


def test_k1_has_the_vertical_and_two_symmetric_side_equilibria():
    eqs = find_equilibria(K1, 0.0)
    thetas = np.array([e.theta for e in eqs])
    assert len(eqs) == 3
    np.testing.assert_allclose(thetas[1], [0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(thetas[0], -thetas[2], atol=1e-9)  # the +- pair of docs/model.md
    np.testing.assert_allclose(thetas[2], [6.1875, -6.8720], atol=1e-3)
    assert [e.stable for e in eqs] == [True, False, True]


def test_every_equilibrium_found_satisfies_eq_2():
    for k, tau in ((1.0, 0.0), (2.0, 0.0), (1.0, 2.5), (0.5, -1.0)):
        p = PhysicalParams(k=k)
        for e in find_equilibria(p, tau):
            res, _ = generated.function("sip_static")(np.array(e.theta), tau, p.vector())
            assert np.max(np.abs(np.array(res))) < 1e-9


def test_vertical_is_the_only_and_stable_equilibrium_above_the_threshold_of_eq_3():
    stiff = PhysicalParams(k=1.05 * THRESHOLD * 9.81)
    eqs = find_equilibria(stiff, 0.0)
    assert len(eqs) == 1 and eqs[0].stable
    soft = PhysicalParams(k=0.95 * THRESHOLD * 9.81)
    assert not next(e for e in find_equilibria(soft, 0.0) if max(map(abs, e.theta)) < 1e-9).stable


def test_equilibria_at_opposite_torques_are_mirror_images():
    plus = np.array([e.theta for e in find_equilibria(K1, 1.5)])
    minus = np.array([e.theta for e in find_equilibria(K1, -1.5)])
    np.testing.assert_allclose(np.sort(plus, axis=0), np.sort(-minus, axis=0), atol=1e-8)


def test_sweep_agrees_with_single_solves():
    for v, eqs in sweep_by_value(K1, "k", [1.0, 2.0]):
        ref = find_equilibria(PhysicalParams(k=v), 0.0)
        np.testing.assert_allclose([e.theta for e in eqs], [e.theta for e in ref], atol=1e-8)


def test_bad_box_and_sweep_variable_are_refused():
    with pytest.raises(ParameterError):
        find_equilibria(K1, 0.0, box=(0.0, 1.0))
    with pytest.raises(ParameterError):
        sweep_by_value(K1, "m", [1.0])


def test_q_sv_for_k1_is_the_left_equilibrium_of_model_md():
    np.testing.assert_allclose(side_equilibrium(K1), [-6.1875, 6.8720], atol=1e-3)
    th = side_equilibrium(PhysicalParams(k=2.0))
    assert th[0] < 0 and max(map(abs, th)) < 6.1875  # stiffer: closer to the vertical


def test_scenarios_follow_table_1_and_fig_5():
    assert list(scenarios()) == [f"table1-{i}" for i in range(1, 7)] + ["fig5-ida", "fig5-pd", "fig5-fl"]
    for i in (1, 2, 3):
        s = get_scenario(f"table1-{i}").settings()
        assert s["k"] == 1.0 and s["gains"] == {"K_B": 10.0, "K_P": 25.0, "K_V": 1.0}
        s = get_scenario(f"table1-{i + 3}").settings()
        assert s["k"] == 2.0 and s["gains"] == {"K_B": 10.0, "K_P": 1.0, "K_V": 0.1}
    listed = {s["name"]: s for s in list_scenarios()}
    assert listed["table1-3"]["q0"] == pytest.approx([2 * math.pi, -6 * math.pi])
    assert listed["table1-4"]["q0"] == pytest.approx([math.pi / 4, -math.pi / 4])
    np.testing.assert_allclose(listed["fig5-pd"]["q0"], [-6.1875, 6.8720], atol=1e-3)
    assert listed["fig5-pd"]["gains"] == {"K_P": 3.0, "K_D": 0.01}
    assert listed["fig5-fl"]["gains"] == {"phi_P": 1.0, "phi_D": 1.0}
    with pytest.raises(ParameterError, match="unknown scenario"):
        get_scenario("table1-7")
