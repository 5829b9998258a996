"""The files of one run: its trajectory and parameters, its figures, its animation.

:func:`check_outputs` refuses, before anything runs, an output that could not be written;
:func:`write_outputs` writes them, each atomically (:mod:`sipctl.io`).
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING

from sipctl import io
from sipctl.errors import ParameterError
from sipctl.settings import OUTPUT_KEYS, RunSpec

if TYPE_CHECKING:
    from sipctl.simulation.trajectory import Trajectory

__all__ = ["OUTPUT_KEYS", "check_outputs", "write_outputs"]


def check_outputs(outputs: Mapping[str, object]) -> None:
    """Refuse, before anything runs, outputs that cannot be written: a value that is not a
    file name, a format the output cannot have (``out``: ``.csv`` or ``.npz``; ``plot`` and
    ``shape``: an image, ``.png``, ``.pdf``, ``.svg``, ...; ``animate``: ``.gif``), a path
    that is not a regular file or whose folder does not exist, and two outputs that name
    one file (the trajectory's ``.params.json`` included)."""
    suffixes = {"out": io.TRAJECTORY_SUFFIXES, "plot": io.IMAGE_SUFFIXES, "shape": io.IMAGE_SUFFIXES,
                "animate": io.ANIMATION_SUFFIXES}
    seen: dict[str, str] = {}
    for key, path in outputs.items():
        if path is None:
            continue
        if not isinstance(path, str | os.PathLike) or not str(path):
            raise ParameterError(f"{key} must be a file name, got {path!r}", key)
        files = [(key, io.check_writable(path, suffixes.get(key)))]
        if key == "out":
            files.append((f"{key}'s parameters", io.check_writable(io.params_path(path))))
        for name, file in files:
            real = os.path.realpath(file)
            if real in seen:
                raise ParameterError(f"{seen[real]} and {name} name the same file {file}", *outputs)
            seen[real] = name


def write_outputs(traj: Trajectory, spec: RunSpec, out: str | None = None, plot: str | None = None,
                  shape: str | None = None, animate: str | None = None,
                  size: int | str | None = None) -> list[Path]:
    """Write the requested files for one run (atomically): trajectory and parameters, the
    Fig. 4a-style time plot, the Fig. 4d-style shape plot, the animation (``size`` pixels wide,
    :func:`sipctl.io.animation_width`)."""
    check_outputs({"out": out, "plot": plot, "shape": shape, "animate": animate})
    written: list[Path] = []
    gains = ", ".join(f"{n} = {v:g}" for n, v in spec.gains.to_dict().items())
    name = spec.scenario or spec.controller
    settings = getattr(spec.law, "settings", None)  # an NMPC: its problem, not its "gains"
    if settings is not None:
        gains = f"{settings.horizon:g} s horizon, {settings.intervals} intervals, {spec.control_rate:g} Hz"
        name = f"{spec.controller}" + (f" from {spec.scenario}'s start" if spec.scenario else "")
    if spec.model is not None:  # a member of the family (issue 21)
        name = f"{spec.model.name}, {name}"
    title = name + (f" ({gains})" if gains else "") + \
        f": k = {spec.params.k:g}, q0 = [{', '.join(f'{v:.4g}' for v in spec.q0)}]" + \
        (f", |tau| <= {spec.params.tau_max:g} N m" if spec.params.tau_max is not None else "")
    if out:
        written += io.write_trajectory(out, traj, spec.to_dict())
    if plot or shape or animate:
        from sipctl import plots  # matplotlib: only when a figure is asked for (start-up time)
    if plot:
        written.append(plots.save(plots.trajectory_figure(traj, "time", title), plot))
    if shape:
        written.append(plots.save(plots.trajectory_figure(traj, "shape", title), shape))
    if animate:
        written.append(plots.animate(traj, animate, size=size))
    return written
