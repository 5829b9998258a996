"""Figures in the style of the paper, as matplotlib ``Figure`` objects.

No backend is chosen: every figure draws on its own Agg canvas (:mod:`sipctl.plots.common`),
so importing or using this package leaves a notebook's backend as it was. One module per
kind of figure: :mod:`~sipctl.plots.runs` (Figs. 4, 5: time plots and shapes),
:mod:`~sipctl.plots.analysis` (Figs. 2, 3 and the gain map), :mod:`~sipctl.plots.sweeps`
(basin, robustness), :mod:`~sipctl.plots.comparison` (several runs overlaid, as Fig. 5:
``sipctl compare``), :mod:`~sipctl.plots.animation`. Every file is written atomically
(:func:`save`, :mod:`sipctl.io`).
"""

from sipctl._lazy import attach

_NAMES = {
    "common": ("new_figure", "save", "math_label", "gain_label", "gains_text"),
    "runs": ("TRANSIENT_S", "backbones", "motion_samples", "time_plot", "transient_samples", "shape_plot",
             "trajectory_figure", "grid_figure"),
    "analysis": ("equilibria_figure", "stability_figure", "gain_map_figure"),
    "sweeps": ("basin_figure", "robustness_figure", "budget_figure", "delay_figure", "noise_figure"),
    "optimal": ("optimal_figure",),
    "comparison": ("compare", "compare_figure", "table_rows", "HEADER"),
    "animation": ("animate", "check_animation_path", "ffmpeg_available"),
}
__getattr__, __dir__ = attach(__name__, {
    **{name: f"sipctl.plots.{module}:{name}" for module, names in _NAMES.items() for name in names},
    **{module: f"sipctl.plots.{module}" for module in _NAMES},
})
