"""Exact early stops: a region a run provably never leaves, inside the settling band (issue 23).

For IDA-PBC, Proposition 2's proof gives ``dH_d/dt = -grad_p H_d^T (A K_V A^T + beta H K_B)
grad_p H_d <= 0`` along the closed loop (11) with ``H_d = 1/2 p^T B_d^-1 p + V_d`` (eq. (7)),
and ``H_d >= V_d``. So if at some sample ``e < tol`` (the angles strictly inside the settling
box ``|q - q_d|_inf <= tol`` of :mod:`sipctl.metrics`) and ``H_d(x) < c`` with ``c`` at most
the minimum of ``V_d`` (eq. (17)) on the box's boundary, then ``V_d(q(t)) <= H_d(x(t)) < c``
for all later ``t``, and ``q(t)``, which is continuous, can never reach the boundary: every
later sample is inside the band, the run has settled and its settling time is the one
already known. Such a run can stop there: ``reached``, settling time and ``status`` are
those of the full run.

**The level ``c`` (:func:`ida_pbc_level`).** ``V_d`` is evaluated (the generated
``ida_pbc_energy``) on ``BOUNDARY_POINTS`` equally spaced points of each of the box's four
edges (spacing ``delta``); along an edge ``V_d`` is a function of one coordinate whose second
derivative is bounded by ``M_i`` (the generated ``ida_pbc_certificate``: ``|P_ii| + m g l /
K_B int (dphi/dq_i)^2 ds``, valid for every ``q``, derived in
:func:`derive.idapbc.potential_curvature_terms`).
Between two grid points ``a, b`` a function with ``|f''| <= M`` is at least its chord minus
``M (t - a)(b - t) / 2 >= min(f(a), f(b)) - M delta^2 / 8``; so the minimum of ``V_d`` on the
boundary is at least ``min_grid V_d - M delta^2 / 8 - EVAL_ERROR`` (the last for round-off
in the evaluation, ``EVAL_ERROR_REL`` of ``max(1, |V_d|)``). That verified lower bound, less
the integrator's margin, is ``c``.

**The numerics.** The integrator's solution is not the exact flow: ``H_d`` along it may rise
by a tiny amount (the error control's, about ``rtol`` relative per step) and the runtime's
plant switches quadrature rules (both at round-off, :mod:`derive.lowering`). ``c`` is lowered
by ``MARGIN_REL`` of the depth ``min_boundary V_d - V_d(q_d)`` (measured rises are far below:
the README's section "Exact early stops"), and a run is stopped only where ``H_d < c``.

**Where it applies.** Only where Proposition 2's argument holds for the run that is integrated:
the generated IDA-PBC law (no law of one's own), continuous control (no ``control_rate``, no
sensor), the controller's model equal to the plant (no mismatch), no torque limit
(``tau_max`` infinite: a clipped torque is not eq. (21)), and gains and parameters with
``K_B > 0``, ``K_V >= 0``, ``beta >= 0`` (the generated ``applies``). Elsewhere
:func:`ida_pbc_level` returns ``None`` and the run goes to its horizon. Other controllers have
no certificate yet (they run to the horizon).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sipctl.model.calls import mapped
from sipctl.model.catalogue import model as model_info

BOUNDARY_POINTS = 2049  # grid points per edge of the settling box
EVAL_ERROR_REL = 1e-12  # round-off allowance of one evaluation of V_d, relative to max(1, |V_d|)
MARGIN_REL = 0.02  # c = lower bound - MARGIN_REL * (lower bound - V_d(q_d)): the integrator's margin


@dataclass(frozen=True)
class Level:
    """A verified invariant level of IDA-PBC's ``H_d`` for one target, plant and gains: a run
    whose angles are strictly inside ``tol`` of ``q_d`` with ``H_d < c`` never leaves the band."""

    c: float  # the level a run must be below to stop
    boundary_lower_bound: float  # verified lower bound of min V_d on the box's boundary
    grid_min: float  # min of V_d on the boundary grid
    grid_error: float  # M delta^2 / 8 + the round-off allowance
    v_target: float  # V_d(q_d)
    margin: float  # the integrator's margin, MARGIN_REL of the depth
    tol: float
    q_d: tuple[float, ...]
    params: tuple[float, ...]
    gains: tuple[float, ...]

    def to_dict(self) -> dict:
        """JSON-ready: what a result's ``early_stop`` says of its certificate."""
        return {"certificate": "H_d < c (Proposition 2: dH_d/dt <= 0), q-part inside the settling box",
                "c": float(self.c), "boundary_min_lower_bound": float(self.boundary_lower_bound),
                "boundary_grid_min": float(self.grid_min), "grid_error": float(self.grid_error),
                "V_d_at_q_d": float(self.v_target), "margin": float(self.margin), "margin_rel": MARGIN_REL,
                "boundary_points_per_edge": BOUNDARY_POINTS}

    def certified(self, X: np.ndarray) -> np.ndarray:
        """Per state (rows of ``X``, ``(n, n_x)``): inside the band and below ``c``?"""
        X = np.atleast_2d(np.asarray(X, dtype=float))
        nq = len(self.q_d)
        inside = np.max(np.abs(X[:, :nq] - np.asarray(self.q_d)), axis=1) < self.tol  # NaN: False
        out = np.zeros(len(X), dtype=bool)
        rows = np.flatnonzero(inside)
        if rows.size:
            out[rows] = desired_energy(X[rows], self.q_d, self.params, self.gains) < self.c
        return out


def desired_energy(X: np.ndarray, q_d, params, gains) -> np.ndarray:
    """``H_d`` of eq. (7) at the states ``X`` (n, n_x), from the generated ``ida_pbc_energy``
    (one mapped call, padded to a power of two)."""
    n = len(X)
    size = 1 << max(4, (n - 1).bit_length())
    Xp = np.vstack([X, np.repeat(X[:1], size - n, axis=0)])
    fn = mapped("ida_pbc_energy", size)
    return np.array(fn(Xp.ravel(), np.tile(q_d, size), np.tile(params, size), np.tile(gains, size))[0][:n])


def why_not(controller, plant: np.ndarray, model: np.ndarray | None = None,
            control_rate: float | None = None, sensor=None) -> str | None:
    """Why a run has no certificate (``None``: it may have one, :func:`ida_pbc_level`)."""
    info = getattr(controller, "info", None)
    if getattr(controller, "fn", None) is not None or info is None or not getattr(info, "builtin", False):
        return "a law of one's own"
    if "certificate" not in info.functions or "energy" not in info.functions:
        return f"no certificate for {info.label}"
    if control_rate is not None or getattr(controller, "start", None) is not None:
        return "sampled control"
    if sensor is not None:
        return "a sensor"
    if model is not None and not np.array_equal(np.asarray(model, float), np.asarray(plant, float)):
        return "the controller's model differs from the plant"
    tau_max = plant[model_info().parameter_names.index("tau_max")]
    if math.isfinite(tau_max):
        return "a torque limit"
    return None


def ida_pbc_level(controller, plant: np.ndarray, q_d, tol: float) -> Level | None:
    """The verified level ``c`` (module docstring) for ``controller`` (IDA-PBC) on ``plant``
    (a params vector, no torque limit, the model the same) at ``q_d`` with band ``tol``, or
    ``None`` when Proposition 2's conditions fail or the box holds no level (``c <= V_d(q_d)``)."""
    plant = np.asarray(plant, dtype=float)
    q_d = np.asarray(q_d, dtype=float)
    gains = controller.gains.vector()
    bound, applies = (np.asarray(v).ravel() for v in controller.function("certificate")(q_d, plant, gains))
    if not applies[0] > 0.5:
        return None
    u = np.linspace(-tol, tol, BOUNDARY_POINTS)
    delta = u[1] - u[0]
    edges, curvature = [], []
    for side in (-tol, tol):  # theta0 = q_d0 +- tol, theta1 varies; then theta1 fixed, theta0 varies
        edges.append(np.column_stack([np.full_like(u, q_d[0] + side), q_d[1] + u]))
        curvature.append(bound[1])
        edges.append(np.column_stack([q_d[0] + u, np.full_like(u, q_d[1] + side)]))
        curvature.append(bound[0])
    Q = np.vstack(edges)
    X = np.column_stack([np.vstack([Q, q_d]), np.zeros((len(Q) + 1, 2))])
    v_d = np.asarray(mapped("ida_pbc_energy", len(X))(X.ravel(), np.tile(q_d, len(X)),
                                                      np.tile(plant, len(X)), np.tile(gains, len(X)))[1])
    v_target, v_edges = float(v_d[-1]), v_d[:-1].reshape(4, BOUNDARY_POINTS)
    if not np.all(np.isfinite(v_d)):
        return None
    rounding = EVAL_ERROR_REL * max(1.0, float(np.max(np.abs(v_d))))
    lower = min(float(np.min(np.minimum(e[:-1], e[1:]))) - M * delta**2 / 8
                for e, M in zip(v_edges, curvature, strict=True)) - rounding
    depth = lower - (v_target + rounding)
    if not depth > 0:
        return None
    margin = MARGIN_REL * depth
    return Level(c=lower - margin, boundary_lower_bound=lower, grid_min=float(v_edges.min()),
                 grid_error=float(max(curvature)) * delta**2 / 8 + rounding, v_target=v_target,
                 margin=margin, tol=float(tol), q_d=tuple(float(v) for v in q_d),
                 params=tuple(float(v) for v in plant), gains=tuple(float(v) for v in gains))


def level_for(controller, plant: np.ndarray, q_d, tol: float, model: np.ndarray | None = None,
              control_rate: float | None = None, sensor=None) -> tuple[Level | None, str | None]:
    """``(level, reason)``: the run's certificate, or ``None`` and why not (:func:`why_not`;
    ``"no level inside the band"`` when the box holds none)."""
    reason = why_not(controller, plant, model, control_rate, sensor)
    if reason is not None:
        return None, reason
    lv = ida_pbc_level(controller, plant, q_d, tol)
    return lv, (None if lv is not None else "Proposition 2's conditions fail or no level inside the band")
