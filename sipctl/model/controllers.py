"""The controllers the generated library provides, with the paper's gains as defaults."""

from __future__ import annotations

import math
from dataclasses import dataclass

from sipctl.params import Gains, ParameterError

# CLI name -> generated name; the paper's gains: Table I (k = 1) and Sec. IV-B.
CONTROLLERS = {"ida-pbc": "ida_pbc", "pd": "pd", "fl": "fl", "none": "none",
               "state-feedback": "state_feedback"}
# Gain names as the paper writes them; the order is the generated functions' ``gains`` input.
GAIN_NAMES = {"ida_pbc": ("K_B", "K_P", "K_V"), "pd": ("K_P", "K_D"), "fl": ("phi_P", "phi_D"),
              "none": (), "state_feedback": ("K0", "K1", "K2", "K3", "tau_ff")}
BUILT_IN = frozenset(GAIN_NAMES)  # the generated library's controllers; others are registered laws
# state feedback has no paper gains: by default K = 0 and tau_ff = 0 (no torque)
PAPER_GAINS = {"ida_pbc": (10.0, 25.0, 1.0), "pd": (3.0, 0.01), "fl": (1.0, 1.0), "none": (),
               "state_feedback": (0.0, 0.0, 0.0, 0.0, 0.0)}
EQUATIONS = {"ida_pbc": "IDA-PBC, eq. (21)", "pd": "PD, Sec. IV-B-1",
             "fl": "collocated feedback linearization, Sec. IV-B-2", "none": "tau = 0",
             "state_feedback": "linear state feedback, tau = tau_ff - K (x - x_d), x_d = [q_d, 0, 0]"}


@dataclass(frozen=True)
class Controller:
    """A controller: its generated name and its gains."""

    name: str  # generated name, e.g. "ida_pbc"
    gains: Gains

    @property
    def label(self) -> str:
        return {v: k for k, v in CONTROLLERS.items()}[self.name]


def generated_name(name: str) -> str:
    """``ida_pbc`` for ``ida-pbc`` (or ``ida_pbc``); :class:`ParameterError` naming the choices."""
    key = CONTROLLERS.get(name, name)
    if key not in GAIN_NAMES:
        raise ParameterError(f"unknown controller {name!r}; choose from {', '.join(CONTROLLERS)}")
    return key


def gain_name(name: str, key: str) -> str:
    """The canonical name of gain ``key`` of controller ``name``: ``K_P`` for ``KP``, ``kp`` or
    ``K_P``; the FL gains also answer to ``kp``/``kd`` (the CLI's ``--fl-kp``)."""
    c = generated_name(name)
    norm = {n.lower().replace("_", ""): n for n in GAIN_NAMES[c]}
    if c == "fl":
        norm |= {"kp": "phi_P", "kd": "phi_D"}
    if c == "state_feedback":
        norm |= {"k": "K"}  # the vector of K0..K3
    found = norm.get(str(key).lower().replace("_", ""))
    if found is None:
        names = ", ".join(GAIN_NAMES[c]) or "none"
        raise ParameterError(f"{name} has no gain {key!r}; its gains: {names}")
    return found


def controller(name: str, gains: tuple[float, ...] | dict | None = None) -> Controller:
    """Look a controller up by its CLI name (``ida-pbc``) or generated name (``ida_pbc``);
    ``gains`` in the generated order, or by name (``{"K_P": 30}``, missing ones from
    :data:`PAPER_GAINS`)."""
    key = generated_name(name)
    if isinstance(gains, dict):
        values = dict(zip(GAIN_NAMES[key], PAPER_GAINS[key], strict=True))
        values |= {gain_name(key, k): v for k, v in gains.items()}
        gains = tuple(values[n] for n in GAIN_NAMES[key])
    values = PAPER_GAINS[key] if gains is None else tuple(gains)
    return Controller(key, Gains(key, values, GAIN_NAMES[key]))


def register_controller(name: str, gains: tuple[str, ...], defaults: tuple[float, ...] | None,
                        description: str) -> None:
    """Make ``name`` a controller like the built-in ones (a user's law, :mod:`sipctl.laws`,
    whose functions ``ctrl_<name>``, ``integrate_radau_<name>``, ... are registered with
    :func:`sipctl.generated.register`). Without ``defaults`` its gains must be given."""
    if name in BUILT_IN or name in CONTROLLERS:
        raise ParameterError(f"{name!r} is a built-in controller")
    CONTROLLERS[name] = name
    GAIN_NAMES[name] = tuple(gains)
    PAPER_GAINS[name] = (tuple(float(v) for v in defaults) if defaults is not None
                         else (math.nan,) * len(gains))  # NaN: to be given (sipctl.run)
    EQUATIONS[name] = description
