"""Physical parameters and controller gains: frozen, validated once, passed explicitly.

:class:`PhysicalParams` is the typed face of the model's parameters; their order, units,
meanings and the paper's values are the catalogue's (:mod:`sipctl.model.catalogue`, read from
the manifest), which checks that it lists the same names in the same order and values.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace

import numpy as np

from sipctl import checks
from sipctl.errors import ParameterError

# Magnitudes beyond these overflow double precision somewhere in the model, the closed-loop
# Jacobian or the stability formula (products such as (m g l)^2 K_B K_P); nothing physical
# needs them.
MAX_PARAMETER = 1e6  # |m|, |l|, |D|, |g|, |beta|, |k|, tau_max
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
    the defaults are the paper's values. And the actuator's limit ``tau_max`` (N m): the plant
    applies ``clip(tau, -tau_max, tau_max)`` of the commanded torque; ``None`` (or ``inf``), the
    default, is the paper's ideal actuator."""

    m: float = 1.0
    l: float = 1.0  # noqa: E741 - the paper's symbol
    D: float = 0.1
    g: float = 9.81
    beta: float = 0.1
    k: float = 1.0
    tau_max: float | None = None

    def __post_init__(self) -> None:
        limit = self.tau_max
        if limit is not None:
            try:
                limit = float(limit)
            except (TypeError, ValueError):
                raise ParameterError(f"tau_max must be a number (N m) or None for no limit, got "
                                     f"{self.tau_max!r}", "tau_max") from None
            limit = None if limit == math.inf else limit  # inf: no limit, as the params vector has it
        if limit is not None:
            limit = _finite("tau_max", limit, MAX_PARAMETER)
            if limit <= 0:
                raise ParameterError(f"tau_max must be > 0 N m, got {limit:g}", "tau_max")
        object.__setattr__(self, "tau_max", limit)
        for f in fields(self):
            if f.name != "tau_max":
                object.__setattr__(self, f.name, _finite(f.name, getattr(self, f.name), MAX_PARAMETER))
        for name in ("m", "l", "D"):
            if getattr(self, name) <= 0:
                raise ParameterError(f"{name} must be > 0, got {getattr(self, name)}", name)
        if self.beta < 0:
            raise ParameterError(f"beta must be >= 0, got {self.beta}", "beta")
        if self.g < 0:
            raise ParameterError(f"g must be >= 0, got {self.g}", "g")

    def vector(self) -> np.ndarray:
        """``[m, l, D, g, beta, k, tau_max]``, the ``params`` input of every generated function
        (no limit: ``tau_max = inf``, where the generated clip is exactly the identity)."""
        values = [getattr(self, f.name) for f in fields(self)]
        return np.array([math.inf if v is None else v for v in values], dtype=float)

    @classmethod
    def from_vector(cls, vector) -> PhysicalParams:
        """The parameters of a ``params`` vector (:meth:`vector`'s inverse)."""
        return cls(**dict(zip((f.name for f in fields(cls)), (float(v) for v in vector), strict=True)))

    def to_dict(self) -> dict:
        return asdict(self)

    def without_limit(self) -> PhysicalParams:
        """These parameters with no actuator limit: the model a controller designs on, or a
        problem that bounds the torque by constraints of its own."""
        return replace(self, tau_max=None)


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
