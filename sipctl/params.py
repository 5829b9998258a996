"""Physical parameters and controller gains: frozen, validated once, passed explicitly."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields

import numpy as np

# Magnitudes beyond these overflow double precision somewhere in the model, the closed-loop
# Jacobian or the stability formula (products such as (m g l)^2 K_B K_P); nothing physical
# needs them.
MAX_PARAMETER = 1e6  # |m|, |l|, |D|, |g|, |beta|, |k|
MAX_GAIN = 1e9  # every controller gain
MAX_TORQUE = 1e6  # a constant torque, as `equilibria --tau` takes


class ParameterError(ValueError):
    """A parameter is missing, non-numeric, non-finite or out of range."""


def _finite(name: str, value: float, bound: float = math.inf) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError, OverflowError):
        raise ParameterError(f"{name} must be a number, got {value!r}") from None
    if not math.isfinite(v):
        raise ParameterError(f"{name} must be finite, got {value!r}")
    if abs(v) > bound:
        raise ParameterError(f"{name} must be at most {bound:g} in magnitude, got {v:g}")
    return v


def check_gain(name: str, value: float) -> float:
    """``value`` as a float if it is a finite gain within :data:`MAX_GAIN`."""
    return _finite(name, value, MAX_GAIN)


@dataclass(frozen=True)
class PhysicalParams:
    """SIP parameters (MODEL.md): tip mass ``m``, length ``l``, diameter ``D``, gravity ``g``,
    damping ``beta`` (the ``beta H qd`` of eq. (1)) and stiffness ``k`` (the ``k H q``)."""

    m: float = 1.0
    l: float = 1.0  # noqa: E741 - the paper's symbol
    D: float = 0.1
    g: float = 9.81
    beta: float = 0.1
    k: float = 1.0

    def __post_init__(self) -> None:
        for f in fields(self):
            object.__setattr__(self, f.name, _finite(f.name, getattr(self, f.name), MAX_PARAMETER))
        for name in ("m", "l", "D"):
            if getattr(self, name) <= 0:
                raise ParameterError(f"{name} must be > 0, got {getattr(self, name)}")
        if self.beta < 0:
            raise ParameterError(f"beta must be >= 0, got {self.beta}")
        if self.g < 0:
            raise ParameterError(f"g must be >= 0, got {self.g}")

    def vector(self) -> np.ndarray:
        """``[m, l, D, g, beta, k]``, the ``params`` input of every generated function."""
        return np.array([self.m, self.l, self.D, self.g, self.beta, self.k])

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class Gains:
    """The gains of one controller, in the order its generated function expects."""

    controller: str
    values: tuple[float, ...]
    names: tuple[str, ...]

    def __post_init__(self) -> None:
        if len(self.values) != len(self.names):
            raise ParameterError(f"{self.controller}: expected gains {self.names}")
        vals = tuple(_finite(f"{self.controller} gain {n}", v, MAX_GAIN)
                     for n, v in zip(self.names, self.values, strict=True))
        object.__setattr__(self, "values", vals)
        if self.controller == "ida_pbc" and vals[0] <= 0:
            raise ParameterError(f"K_B must be > 0, got {vals[0]}")

    def vector(self) -> np.ndarray:
        return np.array(self.values, dtype=float)

    def to_dict(self) -> dict:
        return dict(zip(self.names, self.values, strict=True))
