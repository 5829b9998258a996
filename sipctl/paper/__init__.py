"""The paper's experiments, reproduced and examined: Figs. 2 and 3 (:mod:`~sipctl.paper.figures`),
Table I and Figs. 4-5 with the report (:mod:`~sipctl.paper.reproduce`, :mod:`~sipctl.paper.report`)
and the Sec. IV-C study (:mod:`~sipctl.paper.comparison`, with the study-only emulations of
:mod:`~sipctl.paper.emulation`). The presets they run are :mod:`sipctl.presets`."""

from sipctl._lazy import attach

__getattr__, __dir__ = attach(__name__, {
    name: f"sipctl.paper.{name}" for name in ("figures", "reproduce", "report", "comparison", "emulation")
})
