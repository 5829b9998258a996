"""Numeric checks of the derived model with docs/model.md's parameters (no generated code)."""

from __future__ import annotations

import mpmath
import numpy as np
import pytest
import sympy as sp
from scipy.integrate import solve_ivp
from scipy.optimize import fsolve

from derive import kinematics, lagrangian, numeric, stability
from derive.symbols import D as D_sym
from derive.symbols import H, beta, g, k, l, m, q, qd, tau

# the derivation's tests on one xdist worker (test_codegen, test_derive_model, test_derive_proofs,
# test_quadrature): SymPy's cache and derive's own (gain_boundary, the Gauss-Legendre rules)
# are filled once, by the regeneration of test_codegen, which comes first (the four files' user CPU:
# 61 s in four processes, 44 s in one, process start-up included; measured on a loaded machine)
pytestmark = pytest.mark.xdist_group("derive")

MODEL = {m: 1, l: 1, D_sym: sp.Rational(1, 10), g: sp.Rational(981, 100), beta: sp.Rational(1, 10)}


def static_residual(k_value: float):
    """Left side of eq. (2) at tau = 0: ``G(q) + k H q``."""
    expr = (lagrangian.gravity_vector() + k * H * q).subs(MODEL).subs(k, k_value)
    f = numeric.lambdify_numpy(expr, [q[0], q[1]])
    return lambda th: f(*th).ravel()


def test_vertical_is_an_equilibrium_for_every_k():
    for k_value in (0.5, 1.0, 2.0):
        assert np.max(np.abs(static_residual(k_value)([0.0, 0.0]))) == 0.0


@pytest.mark.parametrize("sign", [1, -1])
def test_side_equilibria_for_k_equal_1(sign):
    f = static_residual(1.0)
    guess = sign * np.array([6.2, -6.9])
    sol, info, ier, _ = fsolve(f, guess, full_output=True, xtol=1e-13)
    assert ier == 1
    assert np.max(np.abs(f(sol))) < 1e-10
    assert np.allclose(sol, sign * np.array([6.1875, -6.8720]), atol=1e-3)


def test_threshold_decides_stability_of_vertical():
    S = stability.open_loop_stiffness().subs(MODEL)
    thr = float(stability.open_loop_threshold()) * 9.81
    for k_value, stable in ((1.0, False), (2.0, False), (thr * 1.001, True), (thr * 0.999, False)):
        eig = np.linalg.eigvalsh(np.array(S.subs(k, k_value), dtype=float))
        assert (eig.min() > 0) == stable, k_value


def test_energy_is_conserved_without_damping_or_input():
    B = lagrangian.inertia_matrix()
    num, det = lagrangian.forward_dynamics(tau)
    sub = MODEL | {beta: 0, k: 1, tau: 0}
    qdd = numeric.lambdify_numpy((num / det).subs(sub), [q[0], q[1], qd[0], qd[1]])
    energy_expr = ((qd.T * B * qd)[0] / 2 + lagrangian.elastic_potential()
                   + lagrangian.gravity_potential()).subs(sub)
    energy = numeric.lambdify_numpy(energy_expr, [q[0], q[1], qd[0], qd[1]])

    def rhs(_t, x):
        return np.r_[x[2:], qdd(*x).ravel()]

    sol = solve_ivp(rhs, (0, 2.0), [0.8, -1.1, 0.0, 0.5], method="DOP853", rtol=1e-12, atol=1e-12)
    assert sol.success
    e = np.array([float(energy(*x)) for x in sol.y.T])
    assert np.max(np.abs(e - e[0])) < 1e-8 * max(1.0, abs(e[0]))
    assert np.ptp(sol.y[0]) > 0.1  # it really moved


def test_inertia_matrix_conditioning_at_vertical():
    B0 = np.array(stability.at_origin(lagrangian.inertia_matrix()).subs(MODEL), dtype=float)
    cond = np.linalg.cond(B0)
    assert 5e3 < cond < 5e4  # docs/model.md: about 1e4 with D = 0.1


def test_moments_match_mpmath_at_large_angles():
    atoms = [kinematics.moment("cos", 2), kinematics.moment("sin", 3)]
    f = numeric.lambdify_numpy(sp.Matrix(atoms), [q[0], q[1]], nodes=60)
    hp = kinematics.evaluate_moments(atoms, 4 * np.pi, -8 * np.pi)
    assert np.allclose(f(4 * np.pi, -8 * np.pi).ravel(), [float(hp[a]) for a in atoms], atol=1e-14)


@pytest.mark.parametrize("th", [(1.1, 0.0), (-2.5, 7.0), (0.0, 1e-12), (24 * np.pi, 48 * np.pi)])
def test_moments_agree_with_mpmath_adaptive_quadrature_to_28_digits(th):
    """The composite Gauss-Legendre moments against mpmath's own adaptive tanh-sinh ``quad`` at
    40 digits on pieces of at most 2 rad of phase (half the code's), up to the verified
    domain's corner."""
    atoms = [kinematics.moment("cos", 0), kinematics.moment("sin", 3), kinematics.moment("cos", 6)]
    got = kinematics.evaluate_moments(atoms, *th, dps=30)
    with mpmath.workdps(40):
        t0, t1 = mpmath.mpf(th[0]), mpmath.mpf(th[1])
        nodes = mpmath.linspace(0, 1, max(8, int(mpmath.ceil((abs(t0) + abs(t1)) / 2))) + 1)
        for atom in atoms:
            trig, n = kinematics.moment_index(atom)
            f = mpmath.cos if trig == "cos" else mpmath.sin
            ref = mpmath.quad(lambda x, n=n, f=f: x**n * f(t0 * x + t1 * x**2 / 2), nodes)
            assert abs(got[atom] - ref) < mpmath.mpf(10) ** -28, (atom, got[atom], ref)


def test_the_hold_is_checked_symbolically():
    """derive/ writes ``holds`` only where, with the other gains 0, the law is that gain for
    every state (state feedback: tau = tau_ff); a wrong claim stops the derivation."""
    import dataclasses

    from derive import controllers

    specs = {s.name: s for s in controllers.controller_specs()}
    assert controllers.catalogue_entry(specs["state_feedback"])["holds"] == "tau_ff"
    with pytest.raises(ValueError, match="not tau = K0"):
        controllers.catalogue_entry(dataclasses.replace(specs["state_feedback"], holds="K0"))
    with pytest.raises(ValueError, match="not tau = K_P"):
        controllers.catalogue_entry(dataclasses.replace(specs["ida_pbc"], holds="K_P"))
