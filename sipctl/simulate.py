"""Closed-loop simulation with the generated functions only.

One path serves every controller: the closed loop ``xdot = f(x, q_d, params, gains)`` of
eq. (1) with ``tau`` from the controller's generated law, integrated by

- ``radau`` (default): the generated 3-stage Radau IIA step (order 5, L-stable) with the
  embedded error estimate of RADAU5; one C call per step attempt, steps land on the output
  grid;
- ``radau-fixed``: the generated fixed-step rollout (``--h``), many steps per C call;
- ``rk4``: generated explicit RK4 at fixed ``--h`` (the naive method MODEL.md warns about);
- ``scipy-radau``, ``scipy-bdf``, ``scipy-lsoda``: ``scipy.integrate.solve_ivp`` on the
  generated right-hand side and its generated Jacobian (references).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from sipctl import generated
from sipctl.controllers import Controller
from sipctl.params import ParameterError, PhysicalParams

INTEGRATORS = ("radau", "radau-fixed", "rk4", "scipy-radau", "scipy-bdf", "scipy-lsoda")
DIVERGENCE_BOUND = 1e6  # |state| beyond this is called divergence


@dataclass
class Trajectory:
    """A simulated run on a uniform time grid; ``status`` says whether it completed."""

    t: np.ndarray
    x: np.ndarray  # (n, 4): theta0, theta1, dtheta0, dtheta1
    tau: np.ndarray
    controller: Controller
    params: PhysicalParams
    q_d: np.ndarray
    integrator: str
    status: str = "ok"  # "ok", "diverged", "failed"
    message: str = ""
    wall_time_s: float = 0.0
    stats: dict = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return self.status == "ok"

    def rmse(self) -> np.ndarray:
        """RMSE of ``theta0, theta1`` against ``q_d`` on the uniform grid (Sec. IV-C)."""
        return np.sqrt(np.mean((self.x[:, :2] - self.q_d) ** 2, axis=0))

    def control_cost(self) -> float:
        """``|int tau dt|`` by the trapezoidal rule, the paper's cost (Sec. IV-C)."""
        return float(abs(np.trapezoid(self.tau, self.t))) if len(self.t) > 1 else 0.0

    def peak_torque(self) -> float:
        return float(np.max(np.abs(self.tau))) if len(self.tau) else 0.0


class _Call:
    """Zero-copy evaluation of a CasADi function on preallocated NumPy arrays."""

    def __init__(self, fn, n_out: int | None = None):
        self.fn = fn
        self.args = [np.zeros(fn.nnz_in(i)) for i in range(fn.n_in())]
        n_out = fn.n_out() if n_out is None else n_out
        self.res = [np.zeros(fn.nnz_out(i)) for i in range(n_out)]
        self.buf, self.trigger = fn.buffer()
        for i, a in enumerate(self.args):
            self.buf.set_arg(i, memoryview(a))
        for i, r in enumerate(self.res):
            self.buf.set_res(i, memoryview(r))

    def __call__(self, *values) -> list[np.ndarray]:
        for a, v in zip(self.args, values, strict=True):
            a[...] = v
        self.trigger()
        return self.res


def simulate(ctrl: Controller, params: PhysicalParams, q0, dq0=(0.0, 0.0), q_d=(0.0, 0.0),
             t_final: float = 10.0, dt_out: float = 0.01, integrator: str = "radau",
             rtol: float = 1e-7, atol: float = 1e-7, h: float = 1e-4,
             progress: Callable[[float], None] | None = None) -> Trajectory:
    """Simulate the closed loop from ``(q0, dq0)`` to ``t_final``, sampled every ``dt_out``.

    A run that diverges or whose integrator fails stops there with ``status`` and
    ``message`` saying when and why; what was computed until then is kept.
    """
    if integrator not in INTEGRATORS:
        raise ParameterError(f"unknown integrator {integrator!r}; choose from {', '.join(INTEGRATORS)}")
    for name, v in (("t-final", t_final), ("dt-out", dt_out), ("rtol", rtol), ("atol", atol), ("h", h)):
        if not (math.isfinite(v) and v > 0):
            raise ParameterError(f"{name} must be a positive number, got {v}")
    x0 = np.array([*q0, *dq0], dtype=float)
    if x0.shape != (4,) or not np.all(np.isfinite(x0)):
        raise ParameterError(f"initial state must be 4 finite numbers, got {x0}")
    q_d = np.asarray(q_d, dtype=float)
    n_out = int(round(t_final / dt_out))
    grid = np.linspace(0.0, n_out * dt_out, n_out + 1)
    args = (q_d, params.vector(), ctrl.gains.vector())
    start = time.perf_counter()
    runner = {"radau": _adaptive_radau, "radau-fixed": _fixed, "rk4": _fixed}.get(integrator, _scipy)
    states, status, message, stats = runner(ctrl, integrator, x0, grid, args, rtol, atol, h, progress)
    states = np.asarray(states).reshape(-1, 4)
    tau_fn = generated.function(f"ctrl_{ctrl.name}").map(len(states))
    tau = np.array(tau_fn(states.T, *[np.tile(a[:, None], (1, len(states))) for a in args])).ravel() \
        if len(states) else np.zeros(0)
    return Trajectory(t=grid[:len(states)], x=states, tau=tau, controller=ctrl, params=params,
                      q_d=q_d, integrator=integrator, status=status, message=message,
                      wall_time_s=time.perf_counter() - start, stats=stats)


def _diverged(x: np.ndarray) -> bool:
    return not np.all(np.isfinite(x)) or np.max(np.abs(x)) > DIVERGENCE_BOUND


def _adaptive_radau(ctrl, integrator, x0, grid, args, rtol, atol, h0, progress):
    step = _Call(generated.function(f"radau_adaptive_{ctrl.name}"))
    x, t, h = x0.copy(), 0.0, min(h0, grid[1] - grid[0]) if len(grid) > 1 else h0
    out = [x.copy()]
    accepted = rejected = 0
    for t_next in grid[1:]:
        while t < t_next - 1e-12 * max(1.0, t_next):
            h_try = min(h, t_next - t)
            x_new, err, newton = step(x, h_try, *args)
            if not np.all(np.isfinite(x_new)) or newton[0] > 1e-8 * (1 + np.max(np.abs(x_new))):
                h = h_try / 4  # Newton did not converge: shrink hard
                rejected += 1
            else:
                scale = atol + rtol * np.maximum(np.abs(x), np.abs(x_new))
                e = np.max(np.abs(err) / scale)  # embedded estimate (RADAU5)
                if e <= 1.0:
                    x, t = x_new.copy(), t + h_try
                    accepted += 1
                    if h_try < h:  # step was clipped to the grid: keep the old proposal
                        continue
                else:
                    rejected += 1
                h = h_try * min(4.0, max(0.2, 0.9 * (max(e, 1e-10)) ** (-1 / 4)))
            if h < 1e-14 * max(1.0, t):
                return out, "failed", f"integrator failed at t = {t:.6g} s: step size underflow " \
                    f"(h < 1e-14)", {"accepted": accepted, "rejected": rejected}
        if _diverged(x):
            return out, "diverged", f"diverged at t = {t:.6g} s: |state| > {DIVERGENCE_BOUND:g}", \
                {"accepted": accepted, "rejected": rejected}
        out.append(x.copy())
        if progress:
            progress(t)
    return out, "ok", "", {"accepted": accepted, "rejected": rejected}


def _fixed(ctrl, integrator, x0, grid, args, rtol, atol, h, progress):
    name = f"radau_{ctrl.name}" if integrator == "radau-fixed" else f"rk4_{ctrl.name}"
    step = _Call(generated.function(name))
    dt = grid[1] - grid[0] if len(grid) > 1 else h
    sub = max(1, int(math.ceil(dt / h - 1e-9)))
    h = dt / sub
    x = x0.copy()
    out = [x.copy()]
    for i, _t in enumerate(grid[1:], start=1):
        for _ in range(sub):
            x_new, _newton = step(x, h, *args)
            x = x_new.copy()
        if _diverged(x):
            return out, "diverged", f"diverged at t = {grid[i]:.6g} s: |state| > {DIVERGENCE_BOUND:g}" \
                f" (fixed step h = {h:g})", {"steps": i * sub}
        out.append(x)
        if progress:
            progress(grid[i])
    return out, "ok", "", {"steps": (len(grid) - 1) * sub, "h": h}


def _scipy(ctrl, integrator, x0, grid, args, rtol, atol, h, progress):
    from scipy.integrate import solve_ivp

    f = _Call(generated.function(f"closed_loop_{ctrl.name}"))
    method = {"scipy-radau": "Radau", "scipy-bdf": "BDF", "scipy-lsoda": "LSODA"}[integrator]

    def rhs(_t, x):
        return f(x, *args)[0].copy()

    def jac(_t, x):
        return f(x, *args)[2].reshape(4, 4, order="F").copy()

    sol = solve_ivp(rhs, (grid[0], grid[-1]), x0, method=method, t_eval=grid, rtol=rtol,
                    atol=atol, jac=jac)
    states = sol.y.T
    stats = {"nfev": int(sol.nfev), "njev": int(sol.njev)}
    if not sol.success:
        return list(states), "failed", f"integrator failed at t = {sol.t[-1]:.6g} s: {sol.message}", stats
    return list(states), "ok", "", stats
