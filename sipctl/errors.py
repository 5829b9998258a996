"""Every exception and warning sipctl raises, in one place (SymForce's and SciPy's way).

A library error names the Python parameter it is about (``t_final``, not ``--t-final``):
:class:`ParameterError` keeps those names in :attr:`~ParameterError.parameters`, and only the
command line (:mod:`sipctl.cli`) turns them into its flags when it prints the message.

Warnings are :class:`SipctlWarning` subclasses, so that a caller can filter them all at once
(``warnings.simplefilter("error", sipctl.errors.SipctlWarning)``); progress and status go to
the ``sipctl`` logger (:mod:`logging`), never to ``print``.
"""

from __future__ import annotations

import re
from collections.abc import Callable

_MARK = "\x1f"  # around a setting's name in a message: setting("h") -> "\x1fh\x1f"
_MARKED = re.compile(f"{_MARK}([^{_MARK}]+){_MARK}")
# in a value's repr (a NumPy array's rows): one space (not \s: it matches the mark, \x1f)
_LINE_BREAK = re.compile(r"[ \t\r]*\n[ \t\r]*")


def setting(name: str) -> str:
    """``name`` marked as a setting in a :class:`ParameterError`'s message: printed as ``name``
    by Python (``str(err)``), as the command's option (``--h``) by the command line. Marking says
    which words are the setting: ``f"use a larger {setting('h')} or the adaptive integrator
    ({setting('integrator')} radau)"``."""
    return f"{_MARK}{name}{_MARK}"


class ParameterError(ValueError):
    """A setting is missing, of the wrong kind or out of range: the one error of bad input.

    ``parameters`` are the Python names of the settings the message names, in the message's
    words (``ParameterError("t_final must be > 0, got -1", "t_final")``); names marked with
    :func:`setting` are among them, and only those words are spelt as options by
    :meth:`render`. The message is one line: the line breaks of a value shown in it (a NumPy
    array's ``repr``) become spaces."""

    def __init__(self, message: str, *parameters: str) -> None:
        message = _LINE_BREAK.sub(" ", str(message).strip(" \t\r\n"))
        marked = tuple(dict.fromkeys(_MARKED.findall(message)))
        super().__init__(_MARKED.sub(r"\1", message))
        self.template: str | None = message if marked else None
        self.parameters: tuple[str, ...] = tuple(dict.fromkeys((*parameters, *marked)))

    def render(self, spell: Callable[[str], str]) -> str | None:
        """The message with each marked setting spelt by ``spell`` (the command line's option
        of a Python name); ``None`` if the message marks none."""
        if self.template is None:
            return None
        return _MARKED.sub(lambda m: spell(m.group(1)), self.template)

    def __reduce__(self):  # pickled as it was made (a Dask worker's error reaches the client whole)
        return (type(self), (self.template or str(self), *self.parameters))


class ClusterLost(ParameterError):
    """The Dask cluster of a run was lost while it ran: no worker left, or a scheduler that did
    not answer, for ``SIPCTL_DASK_TIMEOUT`` seconds; a scheduler gone; a chunk of runs that
    killed every worker that ran it. A sweep keeps its finished runs:
    :func:`sipctl.sweeps.store.saving` sets ``saved`` of ``total`` runs in ``path`` (``None``:
    the sweep had no file), as for a Ctrl-C."""

    saved: int | None = None
    total: int | None = None
    path = None


class GeneratedCodeError(RuntimeError):
    """The generated code is missing, stale or cannot be built."""


class CacheUnusable(GeneratedCodeError):
    """The compiled library cannot be had (no compiler, compile failed, cache not writable): the
    serialised functions can stand in."""


class OutputError(OSError):
    """An output path cannot be written."""


class StdoutError(OutputError):
    """Standard output cannot be written (``> /dev/full``, a full disk)."""


class Terminated(KeyboardInterrupt):
    """SIGTERM (``kill``, a job scheduler's stop), raised where the process is so that it ends
    as after Ctrl-C: temporary files and folders removed, finished runs saved."""


class IntegrationFailure(RuntimeError):
    """An integrator gave up (step size underflow, too many attempts, no Newton convergence)."""


class ExportError(RuntimeError):
    """An exported C package failed its own build or test (nothing was published)."""


class SipctlWarning(UserWarning):
    """The base of sipctl's warnings."""


class DomainWarning(SipctlWarning):
    """Angles beyond the domain on which the generated quadrature is verified to round-off."""


class DegreesWarning(SipctlWarning):
    """Angles that look like degrees where sipctl takes radians."""
