"""Figures of merit of one closed-loop run, defined once for single runs and sweeps alike.

Sec. IV-C of the paper compares controllers by the RMSE of ``theta0`` and ``theta1`` against
``q_d`` and by the cost ``|int tau dt|``. A control engineer first asks whether the run got
there at all, and when; this module defines that exactly.

**Settling.** With a tolerance ``tol`` (rad, default :data:`SETTLE_TOL`), the error of a
sample is ``e(t) = max(|theta0(t) - q_d0|, |theta1(t) - q_d1|)``. The *settling time* is the
first output sample time ``t_s`` such that ``e(t) <= tol`` for every output sample
``t >= t_s``; it is ``None`` when the last sample is outside ``tol``. A run has *reached*
``q_d`` when its settling time is not ``None``. A run whose integration did not complete
(diverged, failed) has no settling time: its last sample is not the end of the horizon.
"""

from __future__ import annotations

import math

import numpy as np

SETTLE_TOL = 0.05  # rad
HOLD_S = 2.0  # --t-final auto: stay within tol this long after settling
AUTO_CAP_S = 120.0  # --t-final auto: give up here
# A horizon in which every run of the paper settles within SETTLE_TOL (the slowest, Table I
# test 2 and Fig. 5's IDA-PBC, at 32.8 s): the default of `reproduce` and of the sweeps.
PAPER_HORIZON_S = 60.0


def sample_error(q: np.ndarray, q_d: np.ndarray) -> np.ndarray:
    """``e(t) = max_j |q_j(t) - q_d,j|`` for each row of ``q`` ``(n, n_q)``, ``n_q = len(q_d)``."""
    q = np.asarray(q, dtype=float).reshape(-1, np.size(q_d))
    return np.max(np.abs(q - np.asarray(q_d, dtype=float)), axis=1) if len(q) else np.zeros(0)


def settling_index(error: np.ndarray, tol: float = SETTLE_TOL) -> int | None:
    """Index of the first sample from which ``error <= tol`` holds to the end, or ``None``
    when the last sample is outside ``tol`` (or there is no sample). NaN counts as outside."""
    error = np.asarray(error, dtype=float)
    if error.size == 0:
        return None
    inside = error <= tol  # False for NaN
    if not inside[-1]:
        return None
    outside = np.flatnonzero(~inside)
    return int(outside[-1] + 1) if outside.size else 0


def settling_time(t: np.ndarray, q: np.ndarray, q_d: np.ndarray, tol: float = SETTLE_TOL) -> float | None:
    """The settling time of the samples ``(t, q)`` (module docstring), or ``None``."""
    i = settling_index(sample_error(q, q_d), tol)
    return None if i is None else float(np.asarray(t)[i])


def rmse(q: np.ndarray, q_d: np.ndarray) -> np.ndarray:
    """RMSE of ``theta0, theta1`` (each angle) against ``q_d`` over the samples (Sec. IV-C): shape
    ``(n_q,)``, ``n_q = len(q_d)``."""
    q = np.asarray(q, dtype=float).reshape(-1, np.size(q_d))
    if not len(q):
        return np.full(np.size(q_d), np.nan)
    return np.sqrt(np.mean((q - np.asarray(q_d, dtype=float)) ** 2, axis=0))


def _integral(t: np.ndarray, f: np.ndarray, held: bool) -> float:
    """``int f dt`` on the samples: the trapezoidal rule, or, ``held``, the left-point rule,
    exact for a torque held between control instants when every instant is a sample (``dt``
    divides the control period; a period finer than ``dt`` is not resolved by either rule)."""
    if len(t) < 2:
        return 0.0
    return float(np.sum(f[:-1] * np.diff(t))) if held else float(np.trapezoid(f, t))


def finite_or_none(v: float) -> float | None:
    """``v`` as a float, or ``None`` (JSON ``null``) when it is not finite: what every result's
    ``to_dict`` writes for a figure a run did not reach."""
    v = float(v)
    return v if math.isfinite(v) else None


def control_cost(t: np.ndarray, tau: np.ndarray, held: bool = False) -> float:
    """``|int tau dt|`` on the samples, the paper's cost (Sec. IV-C): the trapezoidal rule, or
    for a ``held`` (sampled) torque the left-point rule, exact then."""
    return abs(_integral(t, np.asarray(tau, dtype=float), held))


def effort(t: np.ndarray, tau: np.ndarray, held: bool = False) -> float:
    """``int tau^2 dt`` on the samples: what the optimal swing-up minimises
    (:mod:`sipctl.ocp.collocation`) [N^2 m^2 s]; the trapezoidal rule, or for a ``held``
    (sampled) torque the left-point rule, exact then (the trapezoid was 2.4 % low on NMPC's
    run from Table I test 1: its first torque is -2.48 N m)."""
    tau = np.asarray(tau, dtype=float)
    return _integral(t, tau**2, held)


def peak_torque(tau: np.ndarray) -> float:
    """``max |tau|`` over the samples (0 for none)."""
    return float(np.max(np.abs(tau))) if len(tau) else 0.0


def time_saturated(t: np.ndarray, saturated: np.ndarray) -> float:
    """Time the actuator spent saturated [s], on the output grid: the intervals
    ``[t_i, t_i+1)`` whose first sample ``i`` is saturated (a left-point rule: its error is
    at most one sample interval per switch between saturated and not)."""
    t, saturated = np.asarray(t, dtype=float), np.asarray(saturated, dtype=bool)
    return float(np.sum(np.diff(t)[saturated[:-1]])) if len(t) > 1 else 0.0


def hold_index(t: np.ndarray, error: np.ndarray, tol: float = SETTLE_TOL, hold: float = HOLD_S) -> int | None:
    """The first sample ``j`` at which the run has been within ``tol`` for at least ``hold``
    seconds without a break (``t[j] - t[i] >= hold`` with every sample ``i..j`` inside), or
    ``None``: where ``--t-final auto`` ends a run. The settling time of the samples ``0..j``
    is then ``t[i]``."""
    error = np.asarray(error, dtype=float)
    t = np.asarray(t, dtype=float)
    if error.size == 0:
        return None
    inside = error <= tol
    idx = np.arange(error.size)
    start = np.maximum.accumulate(np.where(inside, -1, idx)) + 1  # first index of the streak at j
    held = inside & (t - t[np.minimum(start, error.size - 1)] >= hold)
    hits = np.flatnonzero(held)
    return int(hits[0]) if hits.size else None
