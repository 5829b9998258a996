"""One catalogue of what the generated code holds, read from ``generated/manifest.json``.

``derive/`` says once what the model and each controller are (``derive/codegen.py``,
``derive/controllers.py``); the manifest carries it; this module reads it, and every other
part of the runtime asks here: the model's configuration, state, parameter and input names,
``A`` and ``H`` of eqs. (1), (5), its functions by role; each controller's names, its gains by
the paper's names (with meaning, unit, flag, constraints), the paper's gains as defaults per
stiffness ``k``, its equation and formula, its functions by role. Laws written at run time
(:class:`sipctl.laws.Law`) are registered here too, and are then controllers like the
built-in ones.

Defaults per ``k``: a controller's default gains are the row with the largest ``k`` not above
the plant's stiffness, or the first row below all of them. For IDA-PBC that is Table I's
``k = 1`` row (``K_B, K_P, K_V = 10, 25, 1``) below ``k = 2`` and its ``k = 2`` row
(``10, 1, 0.1``) from there on (the boundary ``kp_min`` falls with ``k``, so they stay
stabilising).
"""

from __future__ import annotations

import threading
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields, replace
from functools import cache

import casadi as ca
import numpy as np

from sipctl import checks
from sipctl.errors import GeneratedCodeError, ParameterError
from sipctl.model import generated
from sipctl.params import Gains, PhysicalParams

# --- the model --------------------------------------------------------------------------------

NOT_DERIVED = "not derived for this model yet: issue 21 point 1"  # a member's controllers, closed loop


@dataclass(frozen=True)
class Parameter:
    """One parameter: its name, unit, meaning and the paper's value (``None``: none, as the
    actuator's limit ``tau_max``)."""

    name: str
    unit: str
    description: str
    default: float | None
    note: str = ""


@dataclass(frozen=True)
class ModelInfo:
    """The model of the generated code (manifest ``models.<name>``)."""

    name: str
    description: str
    configuration: tuple[str, ...]  # q, e.g. theta0, theta1
    state: tuple[str, ...]  # x = [q, qd]
    inputs: tuple[Parameter, ...]  # name, unit, meaning (default unused)
    parameters: tuple[Parameter, ...]  # in the order of every ``params`` input
    A: tuple[float, ...]  # the input vector of eq. (5)
    H: tuple[tuple[float, ...], ...]  # the Hankel matrix of eq. (1)
    functions: Mapping[str, str]  # role -> generated function name
    member: bool = False  # a member of the family in generated/<name>/ (its own manifest)
    stability: Mapping = field(default_factory=dict)  # the manifest's "stability" (thresholds, boundary)
    domain: Mapping = field(default_factory=dict)  # the quadrature's verified box (per configuration name)
    controllers: Mapping[str, ControllerInfo] = field(default_factory=dict)  # a member's own, in order

    @property
    def n_q(self) -> int:
        return len(self.configuration)

    @property
    def n_x(self) -> int:
        return len(self.state)

    @property
    def parameter_names(self) -> tuple[str, ...]:
        return tuple(p.name for p in self.parameters)

    @property
    def input_names(self) -> tuple[str, ...]:
        return tuple(p.name for p in self.inputs)

    def function(self, role: str) -> ca.Function:
        """The generated function of ``role`` (``"forward_dynamics"`` -> ``sip_forward_dynamics``)."""
        return generated.function(self.function_name(role))

    def controller(self, name: str) -> ControllerInfo:
        """A member's controller ``name`` (label or generated name, derive/family_controllers.py);
        :class:`ParameterError` naming the member's controllers otherwise."""
        found = self.controllers.get(name) or next(
            (c for c in self.controllers.values() if c.label == name), None)
        if found is None:
            labels = ", ".join(c.label for c in self.controllers.values()) or "none"
            raise ParameterError(f"controller {name!r} is not derived for model {self.name}; its "
                                 f"controllers: {labels}, or a Python callable tau(t, x)",
                                 "controller", "model")
        return found

    def function_name(self, role: str) -> str:
        try:
            return self.functions[role]
        except KeyError:
            raise KeyError(f"model {self.name} has no function {role!r}; it has "
                           f"{', '.join(self.functions)}") from None


# --- the controllers ----------------------------------------------------------------------------


@dataclass(frozen=True)
class GainInfo:
    """One gain of a controller: its name as the paper writes it, what it does, its unit, the
    command line's flag key (``KB`` for ``--KB``; ``None``: only through ``gains``), other
    spellings a ``gains`` mapping accepts, and whether it must be positive."""

    name: str
    description: str = ""
    unit: str = ""
    flag: str | None = None
    aliases: tuple[str, ...] = ()
    positive: bool = False

    @property
    def doc(self) -> str:
        """``desired inertia B_d = K_B B, dimensionless, > 0``."""
        return ", ".join(p for p in (self.description, self.unit, "> 0" if self.positive else "") if p)


@dataclass(frozen=True)
class DefaultGains:
    """Default gains from stiffness ``k`` on, with where they come from."""

    k: float
    values: tuple[float, ...]
    source: str = ""


def _key(text: str) -> str:
    return str(text).lower().replace("_", "")


@dataclass(frozen=True)
class ControllerInfo:
    """A controller of the catalogue (module docstring): a built-in one of ``generated/`` or a
    law registered at run time."""

    name: str  # generated name (ctrl_<name>, ...)
    label: str  # how a user names it (--controller ida-pbc)
    title: str  # short, for figures and tables
    description: str
    equation: str
    formula: str
    gains: tuple[GainInfo, ...]
    defaults: tuple[DefaultGains, ...]  # empty: the gains must be given
    functions: Mapping[str, str]  # role -> function name
    groups: Mapping[str, tuple[str, ...]] = field(default_factory=dict)  # one key for several gains
    example_gains: tuple[float, ...] | None = None
    quadrature: bool = True  # does the law evaluate backbone integrals?
    builtin: bool = True
    holds: str | None = None  # the gain that, the others 0, is the law's constant torque

    @property
    def gain_names(self) -> tuple[str, ...]:
        return tuple(g.name for g in self.gains)

    def gain(self, name: str) -> GainInfo:
        return next(g for g in self.gains if g.name == name)

    def function(self, role: str) -> ca.Function:
        """The controller's function of ``role`` (``"ctrl"``: the law, ``"closed_loop"``,
        ``"integrate_radau"``, ...: :data:`sipctl.simulation.radau.ROLES`)."""
        return generated.function(self.functions[role])

    def default_gains(self, k: float | None = None) -> tuple[float, ...]:
        """The default gains at stiffness ``k`` (module docstring; the first row if ``None``);
        :class:`ParameterError` for a law registered without defaults."""
        if not self.defaults:
            missing = ", ".join(self.gain_names)
            raise ParameterError(f"controller {self.label} has no default for {missing}: give "
                                 f"gains={{{', '.join(repr(g) + ': ...' for g in self.gain_names)}}}",
                                 "gains")
        rows = sorted(self.defaults, key=lambda d: d.k)
        chosen = rows[0]
        for row in rows:
            if k is not None and row.k <= k:
                chosen = row
        return chosen.values

    def default_gain(self, name: str, k: float | None = None) -> float:
        """The default of gain ``name`` at stiffness ``k`` (:meth:`default_gains`)."""
        return self.default_gains(k)[self.gain_names.index(name)]

    def canonical(self, key: str) -> str:
        """The name of gain ``key``: ``K_P`` for ``KP``, ``kp`` or ``K_P`` (case and ``_``
        ignored), a gain's alias (FL's ``kp`` for ``phi_P``) or a group (state feedback's ``K``
        for ``K0..K3``); :class:`ParameterError` naming the gains otherwise."""
        spellings = {_key(g.name): g.name for g in self.gains}
        spellings |= {_key(a): g.name for g in self.gains for a in g.aliases}
        spellings |= {_key(group): group for group in self.groups}
        found = spellings.get(_key(key))
        if found is None:
            names = ", ".join(self.gain_names) or "none"
            raise ParameterError(f"{self.label} has no gain {key!r}; its gains: {names}", "gains")
        return found

    def check(self, values: Sequence[float]) -> Gains:
        """``values`` (in the order of :attr:`gain_names`) as validated :class:`Gains`: finite,
        within :data:`sipctl.params.MAX_GAIN`, and positive where the law needs it."""
        gains = Gains(self.name, tuple(values), self.gain_names)
        for g, v in zip(self.gains, gains.values, strict=True):
            if g.positive and not v > 0:
                raise ParameterError(f"{g.name} must be > 0, got {v:g}", g.name)
        return gains


def _controller_info(name: str, entry: Mapping) -> ControllerInfo:
    details = entry.get("gain_details", {})
    gains = tuple(GainInfo(g, **{k: tuple(v) if k == "aliases" else v for k, v in details.get(g, {}).items()})
                  for g in entry["gains"])
    return ControllerInfo(
        name=name, label=entry.get("label", name), title=entry.get("title", name),
        description=entry.get("description", ""), equation=entry.get("equation", ""),
        formula=entry.get("formula", ""), gains=gains,
        defaults=tuple(DefaultGains(d["k"], tuple(float(v) for v in d["values"]), d.get("source", ""))
                       for d in entry.get("defaults", [])),
        functions=dict(entry.get("functions", {})),
        groups={k: tuple(v) for k, v in entry.get("groups", {}).items()},
        example_gains=None if entry.get("example_gains") is None else tuple(entry["example_gains"]),
        quadrature=bool(entry.get("quadrature", True)), holds=entry.get("holds"))


def _model_info(name: str, entry: Mapping, member: bool = False, stability: Mapping | None = None,
                domain: Mapping | None = None) -> ModelInfo:
    def params(items) -> tuple[Parameter, ...]:
        return tuple(Parameter(p["name"], p.get("unit", ""), p.get("description", ""),
                               None if p.get("default") is None else float(p["default"]), p.get("note", ""))
                     for p in items)

    functions = dict(entry["functions"])
    if member:  # generated/<name>/'s functions, by their qualified names
        functions = {role: generated.member_qualified(name, fn) for role, fn in functions.items()}
    return ModelInfo(name=name, description=entry.get("description", ""),
                     configuration=tuple(entry["configuration"]), state=tuple(entry["state"]),
                     inputs=params(entry["inputs"]), parameters=params(entry["parameters"]),
                     A=tuple(float(v) for v in entry["A"]),
                     H=tuple(tuple(float(v) for v in row) for row in entry["H"]),
                     functions=functions, member=member, stability=dict(stability or {}),
                     domain=dict(domain or {}))


class Catalogue:
    """The model and the controllers: the built-in ones of the manifest, then those registered
    at run time (:meth:`register`)."""

    def __init__(self, manifest: Mapping) -> None:
        try:
            self.models = {n: _model_info(n, e) for n, e in manifest["models"].items()}
            self.default_model = manifest["model"]
            entries = manifest["controllers"]
            order = manifest.get("controller_order", list(entries))
            self._controllers = {n: _controller_info(n, entries[n]) for n in order}
            self._lock = threading.Lock()
            self._members: dict[str, ModelInfo] = {}
        except (KeyError, TypeError) as err:
            raise GeneratedCodeError(f"the manifest has no catalogue of the model and its controllers "
                                     f"({err}): run `make derive`") from None
        typed = tuple((f.name, f.default) for f in fields(PhysicalParams))
        listed = tuple((p.name, p.default) for p in self.model.parameters)
        if typed != listed:
            raise GeneratedCodeError(f"the generated model's parameters {listed} are not those of "
                                     f"sipctl.PhysicalParams {typed}: run `make derive` with this sipctl")

    @property
    def model(self) -> ModelInfo:
        """The model of the generated code."""
        return self.models[self.default_model]

    @property
    def model_names(self) -> tuple[str, ...]:
        """Every model a run may name: the default first, then the members of the family with a
        folder in ``generated/`` (:func:`sipctl.model.generated.member_names`)."""
        return tuple(dict.fromkeys((self.default_model, *self.models, *generated.member_names())))

    def find_model(self, name: str | None = None) -> ModelInfo:
        """The model ``name`` (``None``: the default, the paper's ``affine-tip``, with its controllers
        and generated Radau IIA driver); a member of the family from ``generated/<name>/manifest.json``
        (its model functions and its own controllers, issue 21); :class:`ParameterError` naming the
        choices otherwise."""
        if name is None or name in self.models:
            return self.models[self.default_model if name is None else name]
        if not isinstance(name, str) or name not in generated.member_names():
            choices = ", ".join(f"{n} (default)" if n == self.default_model else n for n in self.model_names)
            raise ParameterError(f"unknown model {name!r}; choose from {choices}", "model")
        with self._lock:
            found = self._members.get(name)
            if found is None:
                found = self._members[name] = _member_info(name, self.model)
        return found

    @property
    def controllers(self) -> dict[str, ControllerInfo]:
        """Every controller by generated name, built-in first."""
        return dict(self._controllers)

    @property
    def labels(self) -> tuple[str, ...]:
        """How users name the controllers (``ida-pbc``, ``pd``, ...), built-in first."""
        return tuple(c.label for c in self._controllers.values())

    def controller(self, name: str) -> ControllerInfo:
        """The controller ``name`` (its label, ``ida-pbc``, or generated name, ``ida_pbc``);
        :class:`ParameterError` naming the choices otherwise."""
        found = self._controllers.get(name) or next(
            (c for c in self._controllers.values() if c.label == name), None)
        if found is None:
            raise ParameterError(f"unknown controller {name!r}; choose from {', '.join(self.labels)}")
        return found

    def hold(self) -> tuple[ControllerInfo, str]:
        """The controller that holds a constant torque, and the gain that sets it (the
        manifest's ``holds``, checked by ``derive/``: state feedback with ``K = 0``,
        ``tau = tau_ff``): what the zero-order hold of a sampled law runs between samples."""
        found = next((c for c in self._controllers.values() if c.builtin and c.holds), None)
        if found is None:
            raise GeneratedCodeError("no generated controller holds a constant torque (the "
                                     "manifest's 'holds'): run `make derive`")
        return found, found.holds  # type: ignore[return-value]

    def register(self, info: ControllerInfo) -> None:
        """Add a controller built at run time (its functions registered with
        :func:`sipctl.model.generated.register`); a built-in name is refused. Copy on write:
        a reader in another thread sees the catalogue before or after, never half of it."""
        with self._lock:
            current = self._controllers
            known = current.get(info.name)
            if known is not None and known.builtin:
                raise ParameterError(f"{info.name!r} is a built-in controller", "controller")
            if any(c.label == info.label and c.name != info.name for c in current.values()):
                raise ParameterError(f"{info.label!r} names another controller", "controller")
            self._controllers = {**current, info.name: info}


def _member_info(name: str, default: ModelInfo) -> ModelInfo:
    """The member ``name`` of ``generated/<name>/manifest.json``; its parameters must be the
    default's (those of :class:`PhysicalParams`)."""
    man = generated.member_manifest(name)
    try:
        info = _model_info(name, man["models"][name], member=True, stability=man.get("stability"),
                           domain=man.get("quadrature", {}).get("verified_domain"))
    except (KeyError, TypeError) as err:
        raise GeneratedCodeError(f"the manifest of generated/{name} has no model {name!r} ({err}): run "
                                 f"`make derive MODEL={name}`") from None
    if [(p.name, p.default) for p in info.parameters] != [(p.name, p.default) for p in default.parameters]:
        raise GeneratedCodeError(f"the parameters of model {name} are not those of sipctl.PhysicalParams: "
                                 f"run `make derive MODEL={name}` with this sipctl")
    try:
        entries = man.get("controllers", {})
        order = man.get("controller_order", list(entries))
        controllers = {}
        for c in order:
            ci = _controller_info(c, entries[c])
            qualified = {role: generated.member_qualified(name, fn) for role, fn in ci.functions.items()}
            controllers[c] = replace(ci, functions=qualified)
    except (KeyError, TypeError) as err:
        raise GeneratedCodeError(f"the manifest of generated/{name} has a malformed controller ({err}): run "
                                 f"`make derive MODEL={name}`") from None
    return replace(info, controllers=controllers)


@cache
def catalogue() -> Catalogue:
    """The catalogue of ``generated/`` (read once per process)."""
    return Catalogue(generated.manifest())


def model(name: str | None = None) -> ModelInfo:
    """The model ``name`` (:meth:`Catalogue.find_model`): by default the model of the generated
    code (:attr:`Catalogue.model`); ``model("quadratic-tip")`` a member of the family."""
    return catalogue().model if name is None else catalogue().find_model(name)


# --- a controller with its gains ------------------------------------------------------------------


@dataclass(frozen=True)
class Controller:
    """A controller of the catalogue with its gains: what a run needs of it."""

    info: ControllerInfo
    gains: Gains

    @property
    def name(self) -> str:
        """Generated name (``ida_pbc``)."""
        return self.info.name

    @property
    def label(self) -> str:
        """How a user names it (``ida-pbc``)."""
        return self.info.label

    @property
    def title(self) -> str:
        return self.info.title

    def function(self, role: str) -> ca.Function:
        return self.info.function(role)


def gain_values(info: ControllerInfo, given: Mapping[str, float],
                k: float | None = None) -> tuple[float, ...]:
    """``info``'s gains: the defaults at stiffness ``k`` under ``given`` (by any spelling
    :meth:`ControllerInfo.canonical` accepts; a group such as ``K`` sets its members)."""
    values = dict(zip(info.gain_names, info.default_gains(k), strict=True)) if info.defaults else {}
    for key, value in given.items():
        name = info.canonical(key)
        if name in info.groups:
            members = info.groups[name]
            parts = np.ravel(np.asarray(value, dtype=float))
            if len(parts) != len(members):
                raise ParameterError(f"{name} must be {len(members)} numbers ({' '.join(members)}), "
                                     f"got {value!r}", name)
            values |= dict(zip(members, parts.tolist(), strict=True))
        else:
            values[name] = value
    missing = [g for g in info.gain_names if g not in values]
    if missing:
        info.default_gains()  # raises: no defaults, and not all gains given
    return tuple(values[g] for g in info.gain_names)


def controller(name: str | ControllerInfo, gains: Sequence[float] | Mapping[str, float] | None = None,
               params: PhysicalParams | None = None, model: ModelInfo | None = None) -> Controller:
    """A controller of the catalogue with its gains: ``name`` by label (``ida-pbc``) or generated
    name (``ida_pbc``); ``gains`` in order, or by name (``{"K_P": 30}``, the others from the
    defaults), or ``None`` for the defaults; the defaults are those of ``params.k`` (the plant's
    stiffness; Table I's ``k = 1`` row without ``params``). One rule for every caller: the
    Python API, the CLI, :mod:`sipctl.control` and the sweeps. ``model``, a member of the family
    (:func:`model`), takes the member's own controller of that name (issue 21)."""
    if isinstance(name, ControllerInfo):
        info = name
    elif model is not None and model.member:
        info = model.controller(name)
    else:
        info = catalogue().controller(name)
    k = None if params is None else params.k
    if gains is None:
        values = info.default_gains(k)
    elif isinstance(gains, Mapping):
        values = gain_values(info, gains, k)
    else:
        names = ", ".join(info.gain_names) or "none"
        values = checks.items("gains", gains, f"a mapping of {info.label}'s gain names to numbers, or "
                              f"{len(info.gain_names)} numbers in order ({names})")
        if len(values) != len(info.gain_names):
            raise ParameterError(f"{info.label} takes {len(info.gain_names)} gains "
                                 f"({', '.join(info.gain_names) or 'none'}), got {len(values)}", "gains")
    return Controller(info, info.check(values))
