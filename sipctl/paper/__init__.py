"""The paper's experiments: its presets (:mod:`sipctl.paper.scenarios`), the reproduction of
Table I and Figs. 2-5 (:mod:`sipctl.paper.reproduce`) and the Sec. IV-C study
(:mod:`sipctl.paper.comparison`)."""

from sipctl._lazy import attach

__getattr__, __dir__ = attach(__name__, {
    "scenarios": "sipctl.paper.scenarios", "reproduce": "sipctl.paper.reproduce",
    "comparison": "sipctl.paper.comparison",
})
