"""Several runs side by side, as Fig. 5 compares PD, FL and IDA-PBC from ``q_sv``: their
trajectories overlaid and their figures of merit (Sec. IV-C) in one table.

A run is given as a :class:`~sipctl.simulation.trajectory.Trajectory`, as a file written by
``sipctl simulate --out`` or :meth:`Trajectory.save` (``.csv`` or ``.npz``, with its
``.params.json``), or as a spec ``SCENARIO[:CONTROLLER]``: a preset of ``sipctl scenarios``
(``fig5-pd``), or its start, plant and horizon under another controller (``table1-2:pd``,
``table1-2:laws.py:sat_pd``), the controller's paper gains for the preset's ``k``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from sipctl import io
from sipctl.errors import ParameterError
from sipctl.metrics import finite_or_none

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from sipctl.simulation.trajectory import Trajectory


@dataclass
class Comparison:
    """Runs side by side: ``labels[i]`` names ``runs[i]`` (the spec, the file's name, or the
    controller), ``sources[i]`` says where it came from. ``rows()`` are the figures of merit,
    ``plot()`` the figure (:func:`sipctl.plots.compare_figure`)."""

    labels: list[str]
    runs: list[Trajectory]
    sources: list[str]

    def rows(self) -> list[dict]:
        """Per run: its label, source, controller and ``k``, whether and when it settled, the
        RMSE of ``theta0, theta1`` and ``|int tau dt|`` of Sec. IV-C, ``int tau^2 dt``, the peak
        ``|tau|``, the final error, its status and last time (non-finite numbers as ``None``)."""
        out = []
        for label, traj, source in zip(self.labels, self.runs, self.sources, strict=True):
            d = traj.to_dict()
            out.append({"label": label, "source": source, "controller": traj.controller.label,
                        "gains": traj.controller.gains.to_dict(), "k": traj.params.k,
                        "reached": d["reached"], "settle_time_s": d["settle_time_s"], "rmse": d["rmse"],
                        "control_cost": d["control_cost"], "effort": finite_or_none(traj.effort),
                        "peak_torque": d["peak_torque"], "final_error": d["final_error"],
                        "status": d["status"], "t_end": d["t_end"], "samples": d["samples"]})
        return out

    def to_dict(self) -> dict:
        """JSON-ready: what ``sipctl compare --json`` prints."""
        return {"runs": self.rows()}

    def plot(self) -> Figure:
        """The runs overlaid, with the table of their figures of merit (Fig. 5 style)."""
        from sipctl import plots

        return plots.compare_figure(self)

    def __repr__(self) -> str:
        lines = [f"Comparison of {len(self.runs)} runs"]
        for row in self.rows():
            t_s = row["settle_time_s"]
            settle = "not settled" if t_s is None else f"settled at {t_s:.4g} s"
            lines.append(f"{row['label']}: {row['controller']}, {settle}, rmse {row['rmse']}, "
                         f"cost {row['control_cost']}, effort {row['effort']}, peak {row['peak_torque']}")
        return "\n  ".join(lines)


def _spec(spec: str, t_final):
    """The resolved settings (:class:`~sipctl.settings.RunSpec`) of ``SCENARIO[:CONTROLLER]``."""
    from sipctl import settings as run
    from sipctl.presets import scenarios

    scenario, _, controller = spec.partition(":")
    if scenario not in scenarios():
        raise ParameterError(f"run {spec!r} is neither a run file (.csv or .npz, from sipctl simulate --out) "
                             f"nor SCENARIO[:CONTROLLER] with a scenario of {', '.join(scenarios())}", "runs")
    settings = {"scenario": scenario, "t_final": t_final, "controller": controller or None}
    return run.resolve({k: v for k, v in settings.items() if v is not None})


def _load(path: Path) -> Trajectory:
    from sipctl.simulation.trajectory import Trajectory

    try:
        return Trajectory.load(path)
    except ParameterError:
        raise
    except (OSError, ValueError, KeyError, TypeError) as err:
        raise ParameterError(f"cannot read run {path}: {err}", "runs") from None


def _source(run, t_final) -> tuple[str, str, object]:
    """``(label, kind, what)``: a trajectory as it is, a run file's path (checked to exist), or a
    spec's resolved settings (checked like ``sipctl simulate``'s); nothing is run yet."""
    from sipctl.simulation.trajectory import Trajectory

    if isinstance(run, Trajectory):
        return run.controller.label, "trajectory", run
    if not isinstance(run, str | Path):
        raise ParameterError(f"a run is a Trajectory, a run file or SCENARIO[:CONTROLLER], got {run!r}",
                             "runs")
    path = Path(run)
    if isinstance(run, Path) or path.suffix.lower() in io.TRAJECTORY_SUFFIXES or path.is_file():
        if not path.is_file():
            raise ParameterError(f"cannot read run {path}: no such file", "runs")
        return path.stem, str(path), path
    return str(run), "simulated", _spec(str(run), t_final)


def compare(runs: Sequence, t_final: float | str | None = None) -> Comparison:
    """The :class:`Comparison` of ``runs`` (each a :class:`Trajectory`, a run file or a spec
    ``SCENARIO[:CONTROLLER]``; see the module docstring): ``sipctl compare RUN ...``.
    ``t_final`` is the horizon of the specs (default: their presets', 60 s). Every run is
    checked (a file exists, a spec resolves) before any is read or simulated, so that a typo
    in the last one costs nothing."""
    from sipctl import settings as run

    if isinstance(runs, str | Path) or not len(runs):
        raise ParameterError("compare needs a list of runs", "runs")
    sources = [_source(r, t_final) for r in runs]
    labels, trajs, wheres = [], [], []
    for label, where, what in sources:
        if isinstance(what, Path):
            traj = _load(what)
        elif where == "simulated":
            traj = run.execute(what)
        else:
            traj = what
        n = sum(1 for other in labels if other == label or other.startswith(f"{label} #"))
        labels.append(label if not n else f"{label} #{n + 1}")
        trajs.append(traj)
        wheres.append(where)
    return Comparison(labels, trajs, wheres)
