"""How much torque each controller needs: the basin of attraction of ``q_d`` under actuator
limits ``tau_max`` (issue 19), one grid of starts at rest per controller and limit.

Every run is the closed loop of eq. (1) with the applied torque ``clip(tau_law, -tau_max,
tau_max)``, as the generated code clips it (:mod:`sipctl.simulation.pool`, one plant row per
limit); a run *reached* ``q_d`` when it settled within ``tol`` by ``t_final``
(:mod:`sipctl.metrics`). The *success rate* of a controller at a limit is the fraction of
starts that reached ``q_d``; its *basin area* is that fraction of the start box's area [rad^2].
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sipctl import checks, limits
from sipctl.angles import parse_integer, parse_number
from sipctl.errors import ParameterError
from sipctl.metrics import SETTLE_TOL
from sipctl.params import PhysicalParams
from sipctl.simulation.divergence import DIVERGENCE_BOUND
from sipctl.sweeps import STUDY_CONTROLLERS, TORQUE_BUDGETS, store
from sipctl.sweeps.cluster import run_pool
from sipctl.sweeps.common import (
    SWEEP_T_FINAL,
    Progress,
    batch_size,
    check_run_settings,
    recorder,
    study_controllers,
)


@dataclass
class BudgetResult:
    """Per controller, limit and start (arrays of shape ``(controllers, tau_max, N0, N1)``)."""

    controllers: np.ndarray  # (C,) how each is named (ida-pbc, pd, fl, lqr, a law's name)
    tau_max: np.ndarray  # (B,) the limits [N m]; inf: no limit
    th0: np.ndarray  # (N0,) start theta0 values
    th1: np.ndarray  # (N1,) start theta1 values
    reached: np.ndarray  # bool: the run settled within tol by t_final (sipctl.metrics)
    time_to_reach: np.ndarray  # its settling time [s] (NaN if not reached)
    peak_torque: np.ndarray  # max |tau| applied over the run (<= tau_max)
    final_error: np.ndarray  # |q(t_final) - q_d|_inf
    status: np.ndarray  # codes into STATUS ("pending" for runs not done)
    meta: dict

    @property
    def done(self) -> np.ndarray:
        return self.status > 0

    def plot(self):
        """The figure of ``sipctl sweep budget --plot`` (:func:`sipctl.plots.budget_figure`)."""
        from sipctl import plots

        return plots.budget_figure(self)

    def success_rate(self) -> np.ndarray:
        """(C, B): the fraction of the finished starts that reached ``q_d`` (NaN: none finished)."""
        d = self.done.reshape(*self.done.shape[:2], -1)
        r = (self.reached.reshape(d.shape) & d).sum(axis=2)
        n = d.sum(axis=2)
        return np.where(n > 0, r / np.maximum(n, 1), np.nan)

    def box_area(self) -> float:
        """The area of the start box [rad^2]."""
        (a0, b0), (a1, b1) = self.meta["th0_range"], self.meta["th1_range"]
        return abs(b0 - a0) * abs(b1 - a1)

    def basin_area(self) -> np.ndarray:
        """(C, B): the success rate times the start box's area [rad^2]."""
        return self.success_rate() * self.box_area()

    def median_time_to_reach(self) -> np.ndarray:
        """(C, B): the median settling time of the starts that reached ``q_d`` (NaN: none)."""
        t = np.where(self.done & self.reached, self.time_to_reach, np.nan)
        t = t.reshape(*t.shape[:2], -1)
        out = np.full(t.shape[:2], np.nan)
        for idx in np.ndindex(out.shape):
            row = t[idx][np.isfinite(t[idx])]
            if row.size:
                out[idx] = np.median(row)
        return out

    def needed(self, rate: float = 1.0) -> dict[str, float | None]:
        """Per controller, the smallest limit of the sweep at which at least ``rate`` of the
        starts reached ``q_d``, and every larger limit of the sweep too (``None``: no such limit)."""
        out: dict[str, float | None] = {}
        for c, row in zip(self.controllers, self.success_rate(), strict=True):
            ok = np.nan_to_num(row, nan=0.0) >= rate - 1e-12
            tail = np.flatnonzero(~ok)
            first = 0 if not tail.size else tail[-1] + 1
            out[str(c)] = float(self.tau_max[first]) if first < len(ok) else None
        return out

    def to_dict(self) -> dict:
        """A JSON-ready summary: per controller and limit, success rate, basin area, median
        time to reach; per controller, the limit from which every start reached ``q_d``."""
        rate, area, med = self.success_rate(), self.basin_area(), self.median_time_to_reach()

        def num(v: float) -> float | None:
            return None if not np.isfinite(v) else round(float(v), 6)

        per = {str(c): {_budget_text(b): {"success_rate": num(rate[i, j]), "basin_area_rad2": num(area[i, j]),
                                          "median_time_to_reach_s": num(med[i, j])}
                        for j, b in enumerate(self.tau_max)}
               for i, c in enumerate(self.controllers)}
        needed = {c: (None if v is None else _budget_text(v)) for c, v in self.needed().items()}
        return {**self.meta, "runs": int(self.done.sum()), "diverged": int((self.status == 2).sum()),
                "failed": int((self.status == 3).sum()), "box_area_rad2": self.box_area(),
                "by_controller": per, "all_starts_reached_from_tau_max": needed}


def _budget_text(v: float) -> str:
    return "none" if not np.isfinite(v) else f"{v:g}"


def parse_budgets(values: Sequence[float | str] | str) -> np.ndarray:
    """The limits of a budget sweep [N m]: positive numbers, ``inf`` (or ``none``) for no limit,
    increasing, without repeats."""
    if isinstance(values, str):
        parts = values.replace(",", " ").split()
    elif values is None or isinstance(values, (int, float, np.number)):
        parts = [values]  # one limit
    else:
        parts = list(values)
    if not parts:
        raise ParameterError("tau_max values: give at least one limit [N m]", "tau_max")
    out = []
    for v in parts:
        if v is None or (isinstance(v, float) and v == math.inf) or (
                isinstance(v, str) and v.strip().lower() in ("inf", "none")):
            out.append(math.inf)
            continue
        x = parse_number(v, "tau_max")
        if not x > 0:
            raise ParameterError(f"tau_max values must be positive [N m] (inf: no limit), got {v!r}",
                                 "tau_max")
        out.append(x)
    b = np.array(out, dtype=float)
    if np.any(np.diff(b) <= 0):
        raise ParameterError(f"tau_max values must increase, without repeats, got {parts}", "tau_max")
    return b


def budget(controllers: Sequence = STUDY_CONTROLLERS, params: PhysicalParams | None = None,
           tau_max: Sequence[float | str] | str = TORQUE_BUDGETS, grid: tuple[int, int] = (11, 11),
           th0_range: tuple[float, float] = (-2 * math.pi, 2 * math.pi),
           th1_range: tuple[float, float] = (-6 * math.pi, 6 * math.pi),
           q_d: Sequence[float] = (0.0, 0.0), t_final: float = SWEEP_T_FINAL, tol: float = SETTLE_TOL,
           out: str | Path | None = None, resume: bool = False, force: bool = False,
           progress: Progress | None = None,
           rtol: float = 1e-6, atol: float = 1e-6, dt_out: float = 0.01,
           dask: str | None = None) -> BudgetResult:
    """The basin of attraction of ``q_d`` per controller and actuator limit ``tau_max``.

    ``controllers``: names (``ida-pbc``, ``pd``, ``fl`` with the paper's gains for
    ``params.k``; ``lqr``: the state feedback of :func:`sipctl.model.linear.lqr`), a
    :class:`sipctl.laws.Law`, or a :class:`~sipctl.model.catalogue.Controller` with gains of
    one's own. Each start ``(theta0, theta1, 0, 0)`` of the ``grid`` runs the closed loop (eq. (1),
    the law's torque clipped to ``tau_max``) to ``t_final`` with the controller's model
    ``params`` (without a limit: the controller does not know it is limited). With ``out``,
    results are saved as they finish (``resume=True`` continues that file); with ``dask`` the
    runs go to that cluster (whose workers load a law of one's own from its file or module).
    """
    params = PhysicalParams() if params is None else params
    if len(grid) != 2:
        raise ParameterError(f"grid must be two positive integers, got {grid}", "grid")
    n0, n1 = (parse_integer(v, "grid", minimum=1) for v in grid)
    check_run_settings(t_final, tol, dt_out)
    for name, r in (("th0_range", th0_range), ("th1_range", th1_range)):
        checks.vector(name, r, 2, DIVERGENCE_BOUND)
    b = parse_budgets(tau_max)
    ctrls = study_controllers(controllers, params, dask)
    names = [label for label, _ in ctrls]
    n_s, n_c, n_b = n0 * n1, len(ctrls), len(b)
    limits.check_sweep(float(n_s) * n_c * n_b, t_final, dt_out, batch_size())
    th0, th1 = np.linspace(*th0_range, n0), np.linspace(*th1_range, n1)
    Q0, Q1 = np.meshgrid(th0, th1, indexing="ij")
    n = n_c * n_b * n_s
    model = params.without_limit()
    meta = {"sweep": "budget", "controllers": names,
            "gains": {label: list(c.gains.values) for label, c in ctrls},
            "params": model.to_dict(), "tau_max": [None if not np.isfinite(v) else float(v) for v in b],
            "grid": [n0, n1], "th0_range": [float(v) for v in th0_range],
            "th1_range": [float(v) for v in th1_range], "q_d": [float(v) for v in q_d],
            "t_final": t_final, "tol": tol, "rtol": rtol, "atol": atol, "dt_out": dt_out}
    arrays = {"controllers": np.array(names), "tau_max": b, "th0": th0, "th1": th1,
              "reached": np.zeros(n, dtype=bool), "time_to_reach": np.full(n, np.nan),
              "peak_torque": np.full(n, np.nan), "final_error": np.full(n, np.nan),
              "status": np.zeros(n, dtype=np.int8)}
    inputs = ("controllers", "tau_max", "th0", "th1")
    tau_col = list(model.to_dict()).index("tau_max")
    path = Path(out) if out is not None else None
    with store.holding(path):
        store.resume_into(path, resume, meta, arrays, inputs=inputs, force=force)
        todo = np.flatnonzero(arrays["status"] == 0)
        checkpoint = store.Checkpoint(path, meta, arrays)
        on_done = recorder(todo, arrays, q_d, checkpoint, progress, {
            "reached": lambda r: np.isfinite(r.settle_time),
            "time_to_reach": lambda r: r.settle_time, "peak_torque": lambda r: r.peak_torque})
        starts = np.column_stack([Q0.ravel(), Q1.ravel(), np.zeros((n_s, 2))])
        with store.saving(checkpoint):
            for i, (_, ctrl) in enumerate(ctrls):
                mine = np.flatnonzero(todo // (n_b * n_s) == i)  # positions in todo of this controller
                if not len(mine):
                    continue
                run = todo[mine]
                plants = np.tile(model.vector(), (len(run), 1))
                plants[:, tau_col] = b[(run // n_s) % n_b]
                run_pool(ctrl, starts[run % n_s], q_d, plants,
                         lambda local, r, mine=mine: on_done(mine[local], r), model=model.vector(),
                         dask=dask, stop=checkpoint.stop, t_final=t_final, tol=tol, rtol=rtol, atol=atol,
                         dt_out=dt_out)
    shape = (n_c, n_b, n0, n1)
    return BudgetResult(controllers=arrays["controllers"], tau_max=b, th0=th0, th1=th1, meta=meta,
                        **{k: arrays[k].reshape(shape) for k in
                           ("reached", "time_to_reach", "peak_torque", "final_error", "status")})
