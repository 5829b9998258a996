"""The plant of eq. (1) linearised, and an LQR design on it, with NumPy and SciPy only.

:func:`jacobians` takes ``A = d xdot / d x`` and ``B = d xdot / d tau`` from the generated
model (exact: the Jacobian is generated, and ``xdot`` is affine in ``tau``); :func:`lqr` solves
the continuous algebraic Riccati equation with :func:`scipy.linalg.solve_continuous_are`, which
is what python-control's ``lqr`` calls when Slycot is absent. :mod:`sipctl.control` wraps both
as python-control systems; the studies under limits (:mod:`sipctl.sweeps`) use :func:`lqr`
without needing python-control.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from sipctl.errors import ParameterError
from sipctl.model.catalogue import catalogue, model
from sipctl.params import PhysicalParams

LQR = "lqr"  # how the studies name the state-feedback controller with these gains


def jacobians(params: PhysicalParams | None = None, q: Sequence[float] = (0.0, 0.0), tau: float = 0.0,
              dq: Sequence[float] = (0.0, 0.0)) -> tuple[np.ndarray, np.ndarray]:
    """``(A, B)`` of eq. (1) at ``x = (q, dq)`` and torque ``tau``, inside the actuator's limit.

    ``B`` is exact: ``xdot`` is affine in ``tau`` (the input enters eq. (1) as ``A tau``), so
    ``xdot(x, tau + 1) - xdot(x, tau)`` is the derivative itself; it is taken without the
    actuator's limit (``tau_max``), whose clip has slope 1 inside it: a ``tau`` beyond the limit
    is refused, since no torque there can be linearised about."""
    params = PhysicalParams() if params is None else params
    if params.tau_max is not None and not abs(tau) < params.tau_max:
        raise ParameterError(f"linearize: tau = {tau:g} N m is not inside the actuator's limit "
                             f"tau_max = {params.tau_max:g} N m", "tau", "tau_max")
    pv = params.without_limit().vector()  # the clip's inside
    nq, nx = model().n_q, model().n_x
    x = np.array([*q, *dq], dtype=float)
    if x.shape != (nx,) or not np.all(np.isfinite(x)) or not np.isfinite(tau):
        raise ParameterError(f"linearize needs finite q, dq ({nq} numbers each) and tau, got {q}, {dq}, "
                             f"{tau}", "q", "dq", "tau")
    dyn = model().function("forward_dynamics")
    _, f0, jac = dyn(x, tau, pv)
    _, f1, _ = dyn(x, tau + 1.0, pv)
    return np.array(jac), np.array(f1 - f0)


def riccati(params: PhysicalParams | None = None, Q=None, R=1.0, q: Sequence[float] = (0.0, 0.0),
            tau: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """``(K, P)`` of an LQR design on :func:`jacobians` at rest at ``q`` under ``tau``: ``P``
    the stabilising solution of ``A^T P + P A - P B R^-1 B^T P + Q = 0``
    (:func:`scipy.linalg.solve_continuous_are`), ``K = R^-1 B^T P``; state weight ``Q``
    (symmetric positive semidefinite; default ``diag(1, 1, 0.1, 0.1)``), input weight ``R > 0``.
    ``x^T P x`` is the design's cost to go, the terminal cost of :mod:`sipctl.ocp.nmpc`."""
    from scipy.linalg import solve_continuous_are

    nq, nx = model().n_q, model().n_x
    Q = np.diag([1.0] * nq + [0.1] * nq) if Q is None else np.asarray(Q, dtype=float)
    R = np.atleast_2d(np.asarray(R, dtype=float))
    if Q.shape != (nx, nx) or not np.all(np.isfinite(Q)) or not np.allclose(Q, Q.T):
        raise ParameterError(f"lqr: Q must be a finite symmetric {nx} x {nx} matrix, got {Q.shape}", "Q")
    lowest = float(np.min(np.linalg.eigvalsh(0.5 * (Q + Q.T))))
    if lowest < -1e-12 * max(1.0, float(np.max(np.abs(Q)))):  # a cost that rewards a state
        raise ParameterError(f"lqr: Q must be positive semidefinite (weights >= 0), got an eigenvalue "
                             f"{lowest:g}", "Q")
    if R.shape != (1, 1) or not R[0, 0] > 0 or not np.isfinite(R[0, 0]):
        raise ParameterError(f"lqr: R must be one positive number, got {R.ravel().tolist()}", "R")
    A, B = jacobians(params, q, tau)
    try:
        P = solve_continuous_are(A, B, Q, R)
    except (np.linalg.LinAlgError, ValueError) as err:
        raise ParameterError(f"lqr: no stabilising Riccati solution for these weights ({err})", "Q") from None
    return np.linalg.solve(R, B.T @ P), P


def lqr(params: PhysicalParams | None = None, Q=None, R=1.0) -> dict[str, list[float] | float]:
    """An LQR design for the upright configuration (:func:`riccati` at ``q = 0, tau = 0``):
    the gains of the generated ``state-feedback`` controller, ``{"K": [K0, K1, K2, K3],
    "tau_ff": 0.0}`` (``tau = -K x`` about the upright)."""
    K, _ = riccati(params, Q, R)
    info = catalogue().controller("state-feedback")
    (group, members), = info.groups.items()  # K: K0..K3, the row of state gains
    return {group: [float(v) for v in np.ravel(K)], **{g: 0.0 for g in info.gain_names if g not in members}}


def lqr_controller(params: PhysicalParams | None = None, Q=None, R=1.0):
    """The generated ``state-feedback`` controller with the gains of :func:`lqr`."""
    from sipctl.model.catalogue import controller

    return controller("state-feedback", lqr(params, Q, R), params)
