"""Proof tests: every claim of the paper that ``derive/`` proves, one test per claim.

Each test asserts that a residual is *exactly* zero (or, for the two numeric claims, below
1e-20 in 30-digit arithmetic). The negative tests at the bottom show that the same checks
fail when the claim is made false.
"""

from __future__ import annotations

import pytest
import sympy as sp

from derive import idapbc, proofs, stability
from derive.hamiltonian import generic_height, generic_inertia_matrix
from derive.symbols import I2, K_B, K_P, g, gamma, k, l, m

# the derivation's tests on one xdist worker (test_codegen, test_derive_model, test_derive_proofs,
# test_quadrature): SymPy's cache and derive's own (gain_boundary, the Gauss-Legendre rules)
# are filled once, by the regeneration of test_codegen, which comes first (the four files' user CPU:
# 61 s in four processes, 44 s in one, process start-up included; measured on a loaded machine)
pytestmark = pytest.mark.xdist_group("derive")


def _claim_id(f) -> str:
    return f.__name__.removeprefix("claim_")


@pytest.mark.parametrize("make_claim", proofs.ALL_CLAIMS, ids=_claim_id)
def test_claim(make_claim):
    claim = make_claim()
    assert claim.proved, f"{claim.name} ({claim.equation}): residual {claim.residual}"
    if claim.numeric_max is None:
        assert all(e == 0 for e in claim.residual)


def test_open_loop_threshold_is_exactly_eq3():
    assert sp.simplify(stability.open_loop_threshold() - (13 + 2 * sp.sqrt(31)) / 60) == 0


def test_gamma_one_half_is_the_only_solution():
    half = sp.Rational(1, 2)
    assert proofs.gamma_solutions() in ([half], [(half,)], {gamma: half})


def test_gain_boundary_matches_table1_gains():
    kp_min = stability.gain_boundary().kp_min.subs({m: 1, l: 1, g: sp.Rational(981, 100), K_B: 10})
    assert 10.8 < float(kp_min.subs(k, 1)) < 10.9 < 25  # Table I, k = 1: K_P = 25 is stable
    assert 0.42 < float(kp_min.subs(k, 2)) < 0.43 < 1  # Table I, k = 2: K_P = 1 is stable


# --- the checks can fail -------------------------------------------------------------


def test_wrong_gamma_leaves_a_residual():
    B, h = generic_inertia_matrix(), generic_height()
    B_d = idapbc.desired_inertia_matrix(B)
    V_d = idapbc.desired_potential(h, sp.Rational(2, 5))  # gamma = 0.4
    residual = proofs.reduce(idapbc.potential_matching_residual(B, B_d, h, V_d))
    assert residual[0] != 0
    assert not proofs.Claim("x", "", "", "", residual).proved


def test_wrong_desired_inertia_leaves_a_residual():
    """A constant B_d (the usual choice for a fully actuated system) in place of (16)'s
    K_B B: the kinetic and the whole matching PDE keep a residual. (K_B B + I, a near miss,
    is caught too, but its residual takes ``cancel`` 40 s to reduce; ``reduce`` decides zero
    exactly, so a cheaper wrong B_d tests the same check.)"""
    B, h = generic_inertia_matrix(), generic_height()
    B_d = K_B * I2  # not (16)
    V_d = idapbc.desired_potential(h)
    assert proofs.reduce(idapbc.kinetic_matching_residual(B, B_d))[0] != 0
    assert proofs.reduce(idapbc.matching_residual(B, h, B_d, V_d))[0] != 0


def test_wrong_closed_form_control_is_caught():
    B, h = generic_inertia_matrix(), generic_height()
    B_d, V_d = idapbc.desired_inertia_matrix(B), idapbc.desired_potential(h)
    u = idapbc.energy_shaping(B, h, B_d, V_d) + idapbc.damping_injection(B_d, V_d)
    from derive.symbols import p, qd

    u = u.xreplace(dict(zip(p, B * qd, strict=True)))
    wrong = idapbc.energy_shaping_control() + K_P / 100
    assert proofs.reduce(u - wrong)[0] != 0


def test_wrong_threshold_is_caught():
    thr = stability.open_loop_threshold()
    assert sp.simplify(thr - (13 - 2 * sp.sqrt(31)) / 60) != 0


def test_a_wrong_numeric_claim_is_caught():
    """The numeric path (30-digit evaluation at the sample points) fails a false claim: the
    SIP's matching PDE (15) with gamma = 2/5 in V_d keeps a residual of order one."""
    from derive import kinematics, lagrangian
    from derive.symbols import p, q_d

    B, h = lagrangian.inertia_matrix(), kinematics.tip_height()
    B_d, V_d = idapbc.desired_inertia_matrix(B), idapbc.desired_potential(h, sp.Rational(2, 5))
    residual = idapbc.matching_residual(B, h, B_d, V_d).xreplace(
        {K_B: 5, K_P: 4, q_d[0]: 0, q_d[1]: 0, p[0]: 1, p[1]: -1})
    claim = proofs._numeric("x", "", "", residual)
    assert claim.numeric_max > 1e-3 and not claim.proved


def test_the_30_digit_evaluator_agrees_with_a_closed_form():
    """C_0 at theta1 = 0 is sin(theta0)/theta0; S_1 is (sin t - t cos t)/t^2."""
    from derive import kinematics, numeric
    from derive.symbols import theta0, theta1

    C0, S1 = kinematics.moment("cos", 0), kinematics.moment("sin", 1)
    t = theta0
    evaluate = numeric.high_precision(sp.Matrix([C0 - sp.sin(t) / t, S1 - (sp.sin(t) - t * sp.cos(t)) / t**2,
                                                 C0]))
    for th in (1.1, -7.3, 40.0):
        d0, d1, c0 = evaluate({theta0: th, theta1: 0.0})
        assert abs(d0) < 1e-28 and abs(d1) < 1e-28 and abs(c0) > 1e-3
