"""The ``sipctl`` command line (:func:`main`)."""

from sipctl._lazy import attach

__getattr__, __dir__ = attach(__name__, {"main": "sipctl.cli.commands:main",
                                         "entry": "sipctl.cli.commands:entry"})
