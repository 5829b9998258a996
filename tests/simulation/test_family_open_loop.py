"""The open loop of a member of the family of models (issue 21 point 4): ``sipctl.simulate(model=...)``
integrates the member's generated forward dynamics (eq. (1) with ``n`` angles, ``tau = 0``) on SciPy's
Radau (the default) with the member's generated Jacobian; the damped runs on LSODA, with the same
plant and Jacobian (quadratic-tip's second of it takes Radau 7 s on its fast mode, LSODA 0.1 s).

Physics checks on the runs: with ``beta = 0`` the energy (the member's generated ``sip_energy``) is
conserved to the integrator's tolerance; with damping it never increases (``dH/dt = -qd^T beta H qd``);
``pcc-tip``'s vertical is stable exactly above its threshold ``k/(m g l) = 1/3`` and the run falls to
a side equilibrium of eq. (2) below it. Tip members only: the uniform ones' functions are large.
"""

from __future__ import annotations

import numpy as np
import pytest

import sipctl
from sipctl.errors import ParameterError
from sipctl.model.catalogue import model

G = 9.81  # the paper's g, with m = l = 1: k/(m g l) = k / G


def _energy(traj) -> np.ndarray:
    energy = traj.system.function("energy")
    return np.array([float(energy(x, traj.params.vector())) for x in traj.x])


@pytest.mark.parametrize(("name", "q0", "t_final", "tol"), [
    ("pcc-tip", (0.5,), 1.0, 1e-10),
    ("quadratic-tip", (0.3, -0.2, 0.1), 0.1, 1e-9),  # stiff without damping: a short horizon
])
def test_open_loop_energy_is_conserved_without_damping(name, q0, t_final, tol):
    """beta = 0, tau = 0: eq. (1) is conservative, so H(q, qd) stays at H(0) along the run, to the
    integrator's tolerance (and the run does move: the energy is not trivially constant)."""
    n = model(name).n_q
    traj = sipctl.simulate(model=name, q0=q0, dq0=(0.4,) * n, beta=0, t_final=t_final, rtol=tol, atol=tol)
    assert traj.ok and traj.integrator == "scipy-radau" and traj.x.shape == (len(traj.t), 2 * n)
    E = _energy(traj)
    assert np.ptp(traj.q[:, 0]) > 0.01  # it moves
    assert np.max(np.abs(E - E[0])) < 100 * tol * abs(E[0]), np.max(np.abs(E - E[0]))


@pytest.mark.parametrize(("name", "q0"), [("pcc-tip", (0.5,)), ("quadratic-tip", (0.3, -0.2, 0.1))])
def test_open_loop_energy_decreases_with_damping(name, q0):
    """dH/dt = -qd^T beta H qd <= 0 with tau = 0 (H positive definite): never an increase beyond the
    integrator's error, and a real loss over the run (on LSODA: see the module's docstring)."""
    traj = sipctl.simulate(model=name, q0=q0, beta=0.5, t_final=1.0, rtol=1e-9, atol=1e-9,
                           integrator="scipy-lsoda")
    assert traj.integrator == "scipy-lsoda"
    E = _energy(traj)
    assert np.max(np.diff(E)) < 1e-7
    assert E[0] - E[-1] > 0.1


def test_pcc_tip_vertical_is_stable_above_its_threshold_and_falls_to_a_side_equilibrium_below():
    """pcc-tip's threshold is k/(m g l) = 1/3 (its manifest): from theta0 = 0.3 at k/(m g l) = 0.4 the
    damped open loop oscillates about 0 (it crosses 0) and settles there; at 0.8/3 it falls to the
    side equilibrium of eq. (2) on its side, the one sipctl.equilibria finds."""
    assert sipctl.stability(model="pcc-tip")["open_loop_threshold"] == pytest.approx(1 / 3, rel=1e-15)
    above = sipctl.simulate(model="pcc-tip", q0=(0.3,), k=0.4 * G, beta=0.5, t_final=20)
    assert above.reached and abs(above.q[-1, 0]) < 1e-6
    assert np.min(above.q[:, 0]) < 0 < np.max(above.q[:, 0])  # an oscillation about 0
    k = 0.8 / 3 * G
    below = sipctl.simulate(model="pcc-tip", q0=(0.3,), k=k, beta=0.5, t_final=20)
    side = [e.theta[0] for e in sipctl.equilibria(model="pcc-tip", k=k) if e.stable and e.theta[0] > 0]
    assert len(side) == 1 and side[0] > 1.0
    assert not below.reached and below.q[-1, 0] == pytest.approx(side[0], abs=1e-4)


def test_a_member_run_is_a_trajectory_of_its_angles_saved_and_loaded(tmp_path):
    traj = sipctl.simulate(model="quadratic-tip", q0=(0.1, -0.2, 0.05), t_final=0.2)
    assert traj.columns == ("t", "theta0", "theta1", "theta2", "dtheta0", "dtheta1", "dtheta2", "tau")
    assert traj.q.shape == (21, 3) and len(traj.rmse) == 3 and np.all(traj.tau == 0)
    assert traj.to_dict()["params"]["model"] == "quadratic-tip" and "quadratic-tip" in repr(traj)
    traj.save(tmp_path / "run.csv")
    header = (tmp_path / "run.csv").read_text().splitlines()[0]
    assert header == "t,theta0,theta1,theta2,dtheta0,dtheta1,dtheta2,tau"
    again = sipctl.Trajectory.load(tmp_path / "run.csv")
    assert again.system.name == "quadratic-tip" and np.allclose(again.x, traj.x, rtol=0, atol=1e-15)


@pytest.mark.parametrize(("settings", "fragment"), [
    ({"q0": (0.1, 0.2)}, "q0 must be 1 number for model pcc-tip (theta0)"),
    ({}, "model pcc-tip: give q0, its 1 angle"),
    ({"q0": (0.1,), "controller": "state-feedback"}, "'state-feedback' is not derived for model pcc-tip"),
    ({"q0": (0.1,), "integrator": "radau"}, "generated driver of the default model (affine-tip) only"),
    ({"q0": (0.1,), "integrator": "rk4"}, "runs on scipy-radau, scipy-bdf, scipy-lsoda"),
    ({"q0": (0.1,), "scenario": "table1-2"}, "a preset of the paper's model"),
    ({"q0": (0.1,), "K": "1 2 3 4"}, "K is a gain of the paper's model's state-feedback"),
    ({"q0": (0.1,), "control_rate": 100}, "control_rate does not apply to model pcc-tip"),
])
def test_what_a_member_does_not_run_is_one_parameter_error(settings, fragment):
    with pytest.raises(ParameterError) as caught:
        sipctl.simulate(model="pcc-tip", t_final=0.1, **settings)
    assert fragment in str(caught.value) and "\n" not in str(caught.value)


def test_a_python_callable_drives_a_member_on_its_forward_dynamics():
    """tau(t, x) on pcc-tip's generated plant: a constant torque tilts the balance of eq. (2)."""
    traj = sipctl.simulate(model="pcc-tip", controller=lambda t, x: 2.0, q0=(0.0,), beta=2.0, k=2 * G,
                           t_final=10)
    (eq,) = [e for e in sipctl.equilibria(model="pcc-tip", k=2 * G, tau=2.0) if e.stable]
    assert np.all(traj.tau == 2.0) and traj.q[-1, 0] == pytest.approx(eq.theta[0], abs=1e-5)
