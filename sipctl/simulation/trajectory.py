"""The result of one closed-loop run: samples, what they mean, and the figures of merit.

Modelled on SciPy's ``OdeResult`` (``status``, ``message``, ``success``) and python-control's
``TimeResponseData`` (named signals, ``plot()``): a notebook user reads ``traj.reached``,
``traj.settle_time``, ``traj.rmse`` and ``traj.q`` without knowing how the run was made.
The metrics are defined in :mod:`sipctl.metrics`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from sipctl import metrics
from sipctl.metrics import finite_or_none
from sipctl.model.catalogue import Controller, ModelInfo, model
from sipctl.params import PhysicalParams

if TYPE_CHECKING:  # plotting pulls in matplotlib; only when asked
    from matplotlib.figure import Figure


@dataclass(repr=False)
class Trajectory:
    """A simulated run on a uniform output grid.

    ``status`` says whether the *integration* completed (``"ok"``, ``"diverged"``,
    ``"failed"``); whether the *controller* did its job is ``reached`` and
    ``settle_time`` (:mod:`sipctl.metrics`, tolerance ``settle_tol``). A run made by
    :func:`sipctl.simulation.runner.simulate` with a grid coarser than
    :data:`~sipctl.simulation.contract.TRANSIENT_DT` also has ``transient``: its first
    :data:`~sipctl.simulation.contract.TRANSIENT_S` from the same integration, sampled that
    finely, which the transient panels of Figs. 4 and 5 draw; every figure of merit is of the
    output grid. A loaded run has none (:meth:`load`).
    """

    t: np.ndarray  # (n,) output times [s]
    x: np.ndarray  # (n, n_x): the state (state_names), e.g. theta0, theta1 [rad], dtheta0, dtheta1 [rad/s]
    tau: np.ndarray  # (n,) tip torque the actuator applied [N m]
    controller: Controller
    params: PhysicalParams  # the plant
    q_d: np.ndarray  # (n_q,) target configuration [rad]
    integrator: str
    status: str = "ok"  # "ok", "diverged", "failed"
    message: str = ""
    wall_time_s: float = 0.0
    stats: dict = field(default_factory=dict)
    settle_tol: float = metrics.SETTLE_TOL
    warnings: list[str] = field(default_factory=list)
    settings: dict | None = None  # the resolved settings of the run (RunSpec.to_dict()), if any
    model: PhysicalParams | None = None  # what the controller believed, if not the plant
    tau_law: np.ndarray | None = None  # (n,) the torque the law commanded, if the actuator limits it
    transient: Trajectory | None = None  # the first TRANSIENT_S s sampled every TRANSIENT_DT, for figures
    model_info: ModelInfo | None = None  # the model run, a member of the family (issue 21); None: the default

    @property
    def system(self) -> ModelInfo:
        """The model run: :attr:`model_info`, or the catalogue's default model."""
        return model() if self.model_info is None else self.model_info

    @property
    def state_names(self) -> tuple[str, ...]:
        """The names of the columns of :attr:`x` (the model's state, from the catalogue)."""
        return self.system.state

    @property
    def columns(self) -> tuple[str, ...]:
        """The columns of the run's table and files: ``t``, the state, the inputs (``tau``, as
        applied), and for a limited actuator (``params.tau_max``) the commanded ``tau_law``."""
        limited = ("tau_law",) if self.params.tau_max is not None else ()
        return ("t", *self.system.state, *self.system.input_names, *limited)

    def table(self) -> np.ndarray:
        """The samples as one array, a column each of :attr:`columns`."""
        parts = [self.t, self.x, self.tau] + ([self.commanded] if self.params.tau_max is not None else [])
        return np.column_stack(parts) if len(self.t) else np.zeros((0, len(self.columns)))

    # --- the samples, by name ---------------------------------------------------------------

    @property
    def q(self) -> np.ndarray:
        """Configurations ``[theta0, theta1, ...]`` (n, n_q) [rad]."""
        return self.x[:, :self.system.n_q]

    @property
    def dq(self) -> np.ndarray:
        """Velocities ``[dtheta0, dtheta1, ...]`` (n, n_q) [rad/s]."""
        return self.x[:, self.system.n_q:]

    @property
    def ok(self) -> bool:
        """The integration completed to ``t_final`` (says nothing about reaching ``q_d``)."""
        return self.status == "ok"

    success = ok  # SciPy's OdeResult spelling

    # --- figures of merit ---------------------------------------------------------------------

    @property
    def error(self) -> np.ndarray:
        """``max_j |q_j(t) - q_d,j|`` per sample (n,)."""
        return metrics.sample_error(self.q, self.q_d)

    @property
    def settle_time(self) -> float | None:
        """First output time from which the error stays within ``settle_tol`` to the end, or
        ``None`` (never settles, or the integration did not complete)."""
        return metrics.settling_time(self.t, self.q, self.q_d, self.settle_tol) if self.ok else None

    @property
    def reached(self) -> bool:
        """Did the run settle at ``q_d`` (``settle_time`` is not ``None``)?"""
        return self.settle_time is not None

    @property
    def final_error(self) -> float:
        """``max |q(T) - q_d|`` at the last sample [rad]."""
        return float(self.error[-1]) if len(self.t) else math.nan

    @property
    def final_speed(self) -> float:
        """``max |dq(T)|`` at the last sample [rad/s]."""
        return float(np.max(np.abs(self.dq[-1]))) if len(self.t) else math.nan

    @property
    def rmse(self) -> np.ndarray:
        """RMSE of ``theta0, theta1`` against ``q_d`` over the output samples (Sec. IV-C)."""
        return metrics.rmse(self.q, self.q_d)

    @property
    def control_cost(self) -> float:
        """``|int tau dt|``, the paper's cost (Sec. IV-C) [N m s]: the trapezoidal rule, or for a
        sampled run the left-point rule, exact for the held torque (:func:`sipctl.metrics.effort`)."""
        return metrics.control_cost(self.t, self.tau, self.held)

    @property
    def held(self) -> bool:
        """Was the torque held between control instants (a run at ``control_rate``)?"""
        return bool(self.stats.get("control_rate_hz") or (self.settings or {}).get("control_rate"))

    @property
    def effort(self) -> float:
        """``int tau^2 dt`` [N^2 m^2 s]: the trapezoidal rule, or for a sampled run the left-point
        rule, exact for the held torque (:func:`sipctl.metrics.effort`)."""
        return metrics.effort(self.t, self.tau, self.held)

    @property
    def peak_torque(self) -> float:
        """``max |tau|`` over the output samples [N m]."""
        return metrics.peak_torque(self.tau)

    @property
    def commanded(self) -> np.ndarray:
        """The torque the law commanded at each sample (:attr:`tau` where the actuator has no
        limit) [N m]."""
        return self.tau if self.tau_law is None else self.tau_law

    @property
    def saturated(self) -> np.ndarray:
        """Per sample: was the command beyond the actuator's limit (``|tau_law| > tau_max``)?"""
        limit = self.params.tau_max
        return np.zeros(len(self.t), bool) if limit is None else np.abs(self.commanded) > limit

    @property
    def time_saturated(self) -> float:
        """Time spent saturated [s], on the output grid: each interval ``[t_i, t_i+1)`` whose
        first sample is saturated counts whole (:func:`sipctl.metrics.time_saturated`)."""
        return metrics.time_saturated(self.t, self.saturated)

    @property
    def t_end(self) -> float:
        """Time of the last sample [s] (``t_final`` for a completed run)."""
        return float(self.t[-1]) if len(self.t) else 0.0

    # --- export -------------------------------------------------------------------------------

    def parameters(self) -> dict:
        """The run's settings: the resolved ``settings`` if the run came from them, else what
        this object knows (controller, gains, plant, target)."""
        if self.settings is not None:
            return dict(self.settings)
        out = {"controller": self.controller.label, "physical": self.params.to_dict(),
               "gains": self.controller.gains.to_dict(), "q_d": [float(v) for v in self.q_d],
               "integrator": self.integrator}
        if self.model is not None and self.model != self.params:
            out["model"] = self.model.to_dict()
        if self.model_info is not None:  # a member (its runs have no controller model of their own)
            out["model"] = self.model_info.name
        return out

    def to_dict(self) -> dict:
        """The figures of merit, JSON-ready (non-finite numbers as ``None``): what
        ``sipctl simulate --json`` prints."""
        has = bool(len(self.t))
        return {"reached": self.reached, "settle_time_s": self.settle_time, "settle_tol": self.settle_tol,
                "final_error": finite_or_none(self.final_error),
                "final_speed": finite_or_none(self.final_speed),
                "status": self.status, "message": self.message,
                "final_state": [finite_or_none(v) for v in self.x[-1]] if has else None,
                "t_end": self.t_end, "rmse": [finite_or_none(v) for v in self.rmse],
                "control_cost": finite_or_none(self.control_cost),
                "peak_torque": finite_or_none(self.peak_torque),
                "tau_max": self.params.tau_max,
                "peak_commanded_torque": finite_or_none(metrics.peak_torque(self.commanded)),
                "time_saturated_s": self.time_saturated,
                "wall_time_s": self.wall_time_s, "integrator": self.integrator, "samples": len(self.t),
                "stats": self.stats, "warnings": list(self.warnings), "params": self.parameters(),
                **({"nmpc_solve_time_s": self.stats["nmpc"]["solve_time_s"]} if "nmpc" in self.stats else {})}

    def save(self, path: str | Path) -> list[Path]:
        """Write the samples to ``path`` (``.csv`` or ``.npz`` by suffix; the NPZ holds the
        parameters too) and the parameters to ``<stem>.params.json`` (:mod:`sipctl.io`)."""
        from sipctl import io

        return list(io.write_trajectory(path, self, self.parameters()))

    @classmethod
    def load(cls, path: str | Path) -> Trajectory:
        """A run written by :meth:`save` or ``sipctl simulate --out`` (``.csv`` or ``.npz`` and its
        ``.params.json``), back as a :class:`Trajectory`: its samples, controller with gains,
        plant, target and status, so that ``.plot()``, ``.rmse``, ``.settle_time`` work as on the
        run itself. A law of one's own must be compiled (``sipctl.laws.compile_law``) first."""
        import json

        from sipctl import io
        from sipctl.errors import ParameterError
        from sipctl.model.catalogue import catalogue, controller
        from sipctl.ocp.nmpc import NAME as NMPC_NAME
        from sipctl.ocp.nmpc import NMPC

        path = Path(path)
        side = io.params_path(path)
        if not path.is_file() or not side.is_file():
            raise ParameterError(f"cannot load {path}: it needs the file and {side.name} beside it")
        meta = json.loads(side.read_text())
        if not io.pair_matches(path):
            raise ParameterError(f"cannot load {path}: {side.name} belongs to another data file")
        table = io.read_trajectory(path)
        # "model": a member's name (issue 21), or the controller's own parameters (a dict)
        info = model(meta["model"] if isinstance(meta.get("model"), str) else None)
        names = (*("t",), *info.state, *info.input_names)
        cols = list(names) + (["tau_law"] if table.shape[1] == len(names) + 1 else [])
        data = dict(zip(cols, table.T, strict=True))
        name = meta.get("controller")
        params = PhysicalParams(**meta["physical"])
        if name == NMPC_NAME:
            ctrl = NMPC.from_gains(dict(meta.get("gains") or {}))
        elif name not in catalogue().controllers and name not in catalogue().labels:
            raise ParameterError(f"cannot load {path}: its controller {name!r} is not known here (compile "
                                 "that law first, sipctl.laws.compile_law)")
        else:
            ctrl = controller(name, dict(meta.get("gains") or {}), params,
                              model=info if info.member else None)
        x = np.column_stack([data[c] for c in info.state])
        return cls(t=data["t"], x=x, tau=data["tau"], controller=ctrl, params=params,
                   q_d=np.asarray(meta.get("q_d", [0.0] * info.n_q), dtype=float),
                   integrator=str(meta.get("integrator", "")), status=str(meta.get("status", "ok")),
                   message=str(meta.get("message", "")), settle_tol=float(meta.get("settle_tol",
                                                                                   metrics.SETTLE_TOL)),
                   settings={k: v for k, v in meta.items() if k not in ("status", "message", "data_file",
                                                                        "data_sha256")},
                   tau_law=data.get("tau_law"), model_info=info if info.member else None)

    def plot(self, kind: str = "time", title: str = "") -> Figure:
        """A matplotlib figure: ``kind="time"`` (Fig. 4a style) or ``"shape"`` (Fig. 4d)."""
        from sipctl import plots

        return plots.trajectory_figure(self, kind, title)

    def __repr__(self) -> str:
        name = self.controller.label if self.model_info is None else (
            f"{self.model_info.name}, {self.controller.label}")
        head = (f"Trajectory({name}, k = {self.params.k:g}, {len(self.t)} samples to t = {self.t_end:g} s, "
                f"{self.integrator}: {self.status})")
        if self.reached:
            reach = (f"reached q_d = {_pair(self.q_d)} within {self.settle_tol:g} rad "
                     f"at t = {self.settle_time:.3g} s")
        elif self.ok:
            reach = (f"did not settle within {self.settle_tol:g} rad of q_d = {_pair(self.q_d)} "
                     f"by t = {self.t_end:g} s")
        else:
            reach = self.message
        r = self.rmse
        figures = (f"final error {self.final_error:.3g} rad, rmse [{', '.join(f'{v:.4g}' for v in r)}] rad, "
                   f"cost {self.control_cost:.4g} N m s, peak |tau| {self.peak_torque:.4g} N m")
        lines = [head, reach, figures]
        if self.params.tau_max is not None:
            lines.append(f"actuator limited to |tau| <= {self.params.tau_max:.4g} N m: saturated "
                         f"{self.time_saturated:.3g} s of {self.t_end:g} s, commanded up to "
                         f"{metrics.peak_torque(self.commanded):.4g} N m")
        solves = self.stats.get("nmpc", {}).get("solve_time_s")
        if solves:
            lines.append(f"NMPC: {solves['solves']} solves, median {1e3 * solves['median']:.3g} ms, p99 "
                         f"{1e3 * solves['p99']:.3g} ms, max {1e3 * solves['max']:.3g} ms (first "
                         f"{1e3 * solves['first']:.3g} ms) against a period of {1e3 * solves['period']:.3g} "
                         f"ms: {'real-time' if solves['real_time'] else 'not real-time'} here")
        return "\n  ".join(lines)


def _pair(v) -> str:
    return f"[{', '.join(f'{float(x):.4g}' for x in v)}]"
