"""What every figure shares: the paper's colours, a figure on its own Agg canvas, atomic saving,
and small helpers of layout and labels.

A figure here is a :class:`matplotlib.figure.Figure` with its own ``FigureCanvasAgg``: no
pyplot, no backend chosen, so drawing one changes nothing in the caller's matplotlib (a
notebook keeps its backend).
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from sipctl.io import atomic_write, check_writable

THETA0, THETA1, TAU = "tab:green", "tab:red", "goldenrod"  # the paper's colours
TAU_TEXT = "darkgoldenrod"
START, END, BETWEEN = "tab:green", "tab:blue", "0.7"
STABLE, UNSTABLE = "tab:green", "tab:red"
STABLE_FILL, UNSTABLE_FILL = "#cdebd0", "#f6cccc"  # the gain map's regions


def new_figure(width: float, height: float, layout: str | None = "constrained") -> Figure:
    fig = Figure(figsize=(width, height), dpi=110, layout=layout)
    FigureCanvasAgg(fig)
    return fig


def save(fig: Figure, path: str | Path) -> Path:
    """Write ``fig`` to ``path`` (format from the suffix), atomically."""
    path = check_writable(path)
    fmt = path.suffix.lstrip(".").lower() or "png"
    return atomic_write(path, lambda tmp: fig.savefig(tmp, format=fmt))


def math_label(text: str) -> str:
    """A start or target as the axes write it: ``[pi/4, -pi/4]`` -> ``$[\\pi/4, -\\pi/4]$``,
    ``[2*pi, -6*pi]`` -> ``$[2\\pi, -6\\pi]$``, ``q_sv`` -> ``$q_{sv}$``."""
    if text == "q_sv":
        return r"$q_{sv}$"
    body = re.sub(r"\*?\bpi\b", r"\\pi", text).replace("-", "{-}")
    return f"${body}$"


def limits(values: Sequence[np.ndarray], pad: float = 0.06) -> tuple[float, float]:
    """Axis limits around the finite ``values`` and zero."""
    v = np.concatenate([np.ravel(a) for a in values] + [[0.0]])
    v = v[np.isfinite(v)]
    lo, hi = float(v.min()), float(v.max())
    if hi - lo < 1e-12:
        lo, hi = lo - 1.0, hi + 1.0
    d = (hi - lo) * pad
    return lo - d, hi + d


def cell_edges(v: np.ndarray) -> np.ndarray:
    """Edges of the cells centred on the grid values ``v`` (for images of grid data)."""
    v = np.asarray(v, dtype=float)
    if v.size == 1:
        return np.array([v[0] - 0.5, v[0] + 0.5])
    mid = (v[1:] + v[:-1]) / 2
    return np.concatenate([[2 * v[0] - mid[0]], mid, [2 * v[-1] - mid[-1]]])


def boundary_legend(ax: Axes, extra: Sequence[tuple[object, str]] = ()) -> None:
    """The legend of a gain plot, below the axes (never over the data)."""
    handles, labels = ax.get_legend_handles_labels()
    for h, label in extra:
        handles.append(h)
        labels.append(label)
    ax.legend(handles, labels, fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.13), ncols=2,
              frameon=False)


def pair(v: Sequence[float]) -> str:
    return f"[{float(v[0]):.3g}, {float(v[1]):.3g}]"
