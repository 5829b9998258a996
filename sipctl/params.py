"""Physical parameters and controller gains: frozen, validated once, passed explicitly.

:class:`PhysicalParams` is the typed face of the model's parameters; their order, units,
meanings and the paper's values are the catalogue's (:mod:`sipctl.model.catalogue`, read from
the manifest), which checks that it lists the same names in the same order and values.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields

import numpy as np

from sipctl import checks
from sipctl.errors import ParameterError

# Magnitudes beyond these overflow double precision somewhere in the model, the closed-loop
# Jacobian or the stability formula (products such as (m g l)^2 K_B K_P); nothing physical
# needs them.
MAX_PARAMETER = 1e6  # |m|, |l|, |D|, |g|, |beta|, |k|
MAX_GAIN = 1e9  # every controller gain
MAX_TORQUE = 1e6  # a constant torque, as `equilibria --tau` takes


def _finite(name: str, value: float, bound: float = math.inf) -> float:
    v = checks.number(name, value)
    if abs(v) > bound:
        raise ParameterError(f"{name} must be at most {bound:g} in magnitude, got {v:g}", name)
    return v


def check_gain(name: str, value: float) -> float:
    """``value`` as a float if it is a finite gain within :data:`MAX_GAIN`."""
    return _finite(name, value, MAX_GAIN)


@dataclass(frozen=True)
class PhysicalParams:
    """SIP parameters (docs/model.md): tip mass ``m``, length ``l``, diameter ``D``, gravity
    ``g``, damping ``beta`` (the ``beta H qd`` of eq. (1)) and stiffness ``k`` (the ``k H q``);
    the defaults are the paper's values."""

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
                raise ParameterError(f"{name} must be > 0, got {getattr(self, name)}", name)
        if self.beta < 0:
            raise ParameterError(f"beta must be >= 0, got {self.beta}", "beta")
        if self.g < 0:
            raise ParameterError(f"g must be >= 0, got {self.g}", "g")

    def vector(self) -> np.ndarray:
        """``[m, l, D, g, beta, k]``, the ``params`` input of every generated function."""
        return np.array([getattr(self, f.name) for f in fields(self)])

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class Gains:
    """The gains of one controller by name, in the order its generated function expects
    (finite, within :data:`MAX_GAIN`; the constraints of a controller's own gains are checked by
    :meth:`sipctl.model.catalogue.ControllerInfo.check`)."""

    controller: str
    values: tuple[float, ...]
    names: tuple[str, ...]

    def __post_init__(self) -> None:
        if len(self.values) != len(self.names):
            raise ParameterError(f"{self.controller}: expected gains {self.names}", "gains")
        vals = tuple(_finite(n, v, MAX_GAIN) for n, v in zip(self.names, self.values, strict=True))
        object.__setattr__(self, "values", vals)

    def vector(self) -> np.ndarray:
        return np.array(self.values, dtype=float)

    def to_dict(self) -> dict:
        return dict(zip(self.names, self.values, strict=True))
