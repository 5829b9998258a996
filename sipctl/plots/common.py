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
    return atomic_write(path, lambda tmp: _savefig(fig, tmp, fmt))


def _savefig(fig: Figure, tmp, fmt: str) -> None:
    """``fig.savefig``, drawn once: with a layout engine, ``savefig`` draws the whole figure a
    first time (not rendered) only to run the layout, then again. A PNG is drawn on the Agg
    canvas the layout measures with, so the layout is run here, on that canvas, and the figure
    saved without the engine (the same pixels), which is then given back."""
    engine = fig.get_layout_engine()
    if engine is None or fmt != "png":
        fig.savefig(tmp, format=fmt)
        return
    try:
        engine.execute(fig)
    except ValueError:  # as Figure.draw: a layout that cannot be made leaves the figure as it is
        pass
    fig.set_layout_engine(None)
    try:
        fig.savefig(tmp, format=fmt)
    finally:
        fig.set_layout_engine(engine)


def math_label(text: str) -> str:
    """A start or target as the axes write it: ``[pi/4, -pi/4]`` -> ``$[\\pi/4, -\\pi/4]$``,
    ``[2*pi, -6*pi]`` -> ``$[2\\pi, -6\\pi]$``, ``q_sv`` -> ``$q_{sv}$``."""
    if text == "q_sv":
        return r"$q_{sv}$"
    body = re.sub(r"\*?\bpi\b", r"\\pi", text).replace("-", "{-}")
    return f"${body}$"


def wrapped(text: str, width: float, fontsize: float) -> str:
    """``text`` broken into lines that fit ``width`` inches at ``fontsize`` points (a title over
    a figure that long titles ran off), never inside a ``$...$`` formula, a ``[...]`` or a ``(...)``."""
    words = re.findall(r"(?:\$[^$]*\$|\[[^\]]*\]|\([^)]*\)|[^\s$\[(])+", text)  # [..], (..) kept whole
    per_line = max(10, int(width * 72 / (0.55 * fontsize)))  # characters of an average width
    lines: list[str] = []
    for word in words:
        if lines and len(lines[-1]) + 1 + len(word) <= per_line:
            lines[-1] += " " + word
        else:
            lines.append(word)
    return "\n".join(lines)


GREEK = ("alpha", "beta", "gamma", "delta", "epsilon", "zeta", "eta", "theta", "kappa", "lambda", "mu", "nu",
         "xi", "pi", "rho", "sigma", "tau", "phi", "chi", "psi", "omega")


def gain_label(name: str) -> str:
    """A gain's name as a figure writes it: a symbol of the paper (one letter or a Greek name,
    one character below: ``K_B``, ``phi_P``) as mathtext, ``$K_B$``, ``$\\phi_P$``; any other
    name as it is spelt, outside mathtext (``u_max``, which ``$u_max$`` would draw as ``u``
    with a subscript ``m`` and ``ax`` after it)."""
    m = re.fullmatch(r"([A-Za-z]|[a-z]+)_([A-Za-z0-9])", name)
    if m and (len(m[1]) == 1 or m[1] in GREEK):
        base = f"\\{m[1]}" if m[1] in GREEK else m[1]
        return f"${base}_{m[2]}$"
    return name.replace("$", r"\$")


def gains_text(ctrl) -> str:
    """``IDA-PBC ($K_B$ = 10, $K_P$ = 25, $K_V$ = 1)``: a controller's title and its gains by
    :func:`gain_label`, for figure titles."""
    named = ", ".join(f"{gain_label(n)} = {v:g}" for n, v in ctrl.gains.to_dict().items())
    return ctrl.title + (f" ({named})" if named else "")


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


def pixel_cells(fig: Figure, ax: Axes, shape: tuple[int, int]) -> None:
    """Lay ``fig`` out, then shrink ``ax`` to a whole number of pixels per cell of a ``shape``
    ``(n_x, n_y)`` grid drawn over its whole box, its corner on a pixel, and freeze the layout:
    each cell is then the same number of pixels wide and high (at the figure's dpi); axes to its
    right (a colourbar) move along and take its height. Cells of 5
    and 6 pixels in turn (100 cells on 560 pixels) make a band of single cells a checkerboard."""
    fig.draw_without_rendering()  # the layout, and every artist placed, without the pixels
    box = ax.get_window_extent().frozen()  # a copy: the live box follows set_position
    cx, cy = int(box.width // shape[0]), int(box.height // shape[1])
    if cx < 1 or cy < 1:  # more cells than pixels: nothing to align
        return
    W, H = fig.bbox.width, fig.bbox.height
    x0, y1 = round(box.x0), round(box.y1)
    width, height = cx * shape[0], cy * shape[1]
    fig.set_layout_engine("none")
    ax.set_position((x0 / W, (y1 - height) / H, width / W, height / H))
    for other in fig.axes:  # a colourbar to the right follows: no gap, the same height
        o = other.get_window_extent().frozen()
        if other is not ax and o.x0 >= box.x1 - 1:
            other.set_axes_locator(None)  # a colourbar's places it where the layout had it
            other.set_position(((o.x0 - (box.x0 + box.width - x0 - width)) / W, (y1 - height) / H,
                                o.width / W, height / H))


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
