"""The checks of a run's settings, each written once, naming the Python parameter.

The resolver (:mod:`sipctl.settings`) checks everything a run is given before it starts;
:func:`sipctl.simulation.runner.simulate` and the sweeps check their own arguments for callers
that go to them directly. Both use these functions, so a bad value is refused with the same
words wherever it enters (and :mod:`sipctl.cli` turns the names into its flags).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np

from sipctl.errors import ParameterError

AUTO = "auto"  # t_final: integrate until the run has settled and held (sipctl.metrics.hold_index)


def number(name: str, value) -> float:
    """``value`` as a finite float; :class:`ParameterError` naming ``name`` otherwise."""
    try:
        v = float(value)
    except (TypeError, ValueError, OverflowError):
        raise ParameterError(f"{name} must be a number, got {value!r}", name) from None
    if not math.isfinite(v):
        raise ParameterError(f"{name} must be finite, got {value!r}", name)
    return v


def items(name: str, value, accepted: str) -> tuple:
    """The items of ``value``, a list, a tuple or a 1-D array, as a tuple; :class:`ParameterError`
    saying what was given and what is ``accepted`` for anything else: a text or bytes (whose
    items would be its characters), a mapping, a number, an array of other dimensions."""
    if isinstance(value, str | bytes | Mapping) or not isinstance(value, Sequence | np.ndarray) or \
            np.ndim(value) != 1:
        raise ParameterError(f"{name} must be {accepted}, got {value!r}", name)
    return tuple(v.item() if isinstance(v, np.generic) else v for v in value)


def positive(name: str, value, unit: str = "") -> float:
    """``value`` as a finite float ``> 0``."""
    v = number(name, value)
    if not v > 0:
        raise ParameterError(f"{name} must be > 0{' ' + unit if unit else ''}, got {v:g}", name)
    return v


def horizon(t_final, t_cap) -> float | str:
    """``t_final``: a number ``> 0``, or ``"auto"`` (then ``t_cap`` bounds the run)."""
    if isinstance(t_final, str) and t_final.strip().lower() == AUTO:
        positive("t_cap", t_cap)
        return AUTO
    if isinstance(t_final, str):
        raise ParameterError(f"t_final must be a number > 0 or 'auto', got {t_final!r}", "t_final")
    v = number("t_final", t_final)
    if not v > 0:
        raise ParameterError(f"t_final must be > 0 or 'auto', got {v:g}", "t_final")
    return v


def sampling(dt: float, t_end: float, horizon_name: str = "t_final", name: str = "dt") -> float:
    """The output sampling ``dt`` (called ``name``): ``> 0`` and not beyond the horizon ``t_end``."""
    dt = positive(name, dt)
    if dt > t_end:
        raise ParameterError(f"{name} ({dt:g}) must not exceed {horizon_name} ({t_end:g})", name,
                             horizon_name)
    return dt


def vector(name: str, values: Sequence[float], n: int, bound: float) -> np.ndarray:
    """``n`` finite numbers within ``+-bound`` (a state beyond the divergence bound has diverged
    before it starts)."""
    v = np.asarray(values, dtype=float)
    if v.shape != (n,) or not np.all(np.isfinite(v)):
        raise ParameterError(f"{name} must be {n} finite numbers, got {values!r}", name)
    if np.any(np.abs(v) > bound):
        shown = ", ".join(f"{x:g}" for x in v)
        raise ParameterError(f"{name} must be within +-{bound:g} (the divergence bound), got [{shown}]", name)
    return v
