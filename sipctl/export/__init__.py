"""``sipctl export``: a controller of ``generated/`` as a standalone, tested C99 package."""

from sipctl._lazy import attach

__getattr__, __dir__ = attach(__name__, {
    "export": "sipctl.export.cexport:export", "closed_loop": "sipctl.export.cexport:closed_loop",
    "bench": "sipctl.export.cexport:bench", "cexport": "sipctl.export.cexport",
})
