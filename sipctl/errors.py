"""Every exception and warning sipctl raises, in one place (SymForce's and SciPy's way).

A library error names the Python parameter it is about (``t_final``, not ``--t-final``):
:class:`ParameterError` keeps those names in :attr:`~ParameterError.parameters`, and only the
command line (:mod:`sipctl.cli`) turns them into its flags when it prints the message.

Warnings are :class:`SipctlWarning` subclasses, so that a caller can filter them all at once
(``warnings.simplefilter("error", sipctl.errors.SipctlWarning)``); progress and status go to
the ``sipctl`` logger (:mod:`logging`), never to ``print``.
"""

from __future__ import annotations


class ParameterError(ValueError):
    """A setting is missing, of the wrong kind or out of range: the one error of bad input.

    ``parameters`` are the Python names of the settings the message names, in the message's
    words (``ParameterError("t_final must be > 0, got -1", "t_final")``)."""

    def __init__(self, message: str, *parameters: str) -> None:
        super().__init__(message)
        self.parameters: tuple[str, ...] = tuple(parameters)

    def __reduce__(self):  # pickled as it was made (a Dask worker's error reaches the client whole)
        return (type(self), (str(self), *self.parameters))


class GeneratedCodeError(RuntimeError):
    """The generated code is missing, stale or cannot be built."""


class CacheUnusable(GeneratedCodeError):
    """The compiled library cannot be had (no compiler, compile failed, cache not writable): the
    serialised functions can stand in."""


class OutputError(OSError):
    """An output path cannot be written."""


class StdoutError(OutputError):
    """Standard output cannot be written (``> /dev/full``, a full disk)."""


class IntegrationFailure(RuntimeError):
    """An integrator gave up (step size underflow, too many attempts, no Newton convergence)."""


class ExportError(RuntimeError):
    """An exported C package failed its own build or test (nothing was published)."""


class SipctlWarning(UserWarning):
    """The base of sipctl's warnings."""


class FallbackWarning(SipctlWarning):
    """Compiled code could not be had; CasADi's virtual machine runs the same functions (slower)."""


class DomainWarning(SipctlWarning):
    """Angles beyond the domain on which the generated quadrature is verified to round-off."""
