"""sipctl's diagnostics: one logger, ``sipctl``, instead of ``print``.

What the library has to say while it works (a first compile that takes half a minute, another
process's compile it waits for, a cached library it rebuilds, compiled code it cannot have and
replaces by the slower serialised functions, the steps of ``reproduce``) goes to
``logging.getLogger("sipctl")``: ``INFO`` for news, ``WARNING`` for what the user may want to
act on. Out of the box, as in SciPy's and Hugging Face's libraries, that logger writes each
record as one line on the process's stderr (``sipctl: compiling ...``, ``sipctl: warning:
...``) and does not propagate; an application takes it over with the logging module as usual::

    logging.getLogger("sipctl").setLevel(logging.WARNING)  # only warnings
    logging.getLogger("sipctl").handlers.clear()           # nothing, or a handler of one's own
    logging.getLogger("sipctl").propagate = True           # to the application's root handlers

The command line sets the level from ``-q`` (warnings only) and ``-v``. Warnings about the
caller's own input (a search box beyond the verified domain) are :mod:`warnings`
(:class:`sipctl.errors.SipctlWarning`), so they can be filtered or turned into errors.
"""

from __future__ import annotations

import logging
import sys

logger = logging.getLogger("sipctl")


class _Stderr(logging.StreamHandler):
    """A stream handler on the stderr of the moment (``contextlib.redirect_stderr`` included)."""

    @property
    def stream(self):
        return sys.stderr

    @stream.setter
    def stream(self, _value) -> None:  # StreamHandler.__init__ sets it; the property decides
        pass


class _Lines(logging.Formatter):
    def format(self, record: logging.LogRecord) -> str:
        kind = "warning: " if record.levelno >= logging.WARNING else ""
        return f"sipctl: {kind}{record.getMessage()}"


DEFAULT_HANDLER = _Stderr()
DEFAULT_HANDLER.setFormatter(_Lines())
if not logger.handlers:  # an application that configured "sipctl" before importing it keeps that
    logger.addHandler(DEFAULT_HANDLER)
    logger.propagate = False
if logger.level == logging.NOTSET:
    logger.setLevel(logging.INFO)
