"""One simulation run, resolved from defaults, a preset, a TOML file and explicit settings.

Precedence, lowest first: the defaults (the model's parameters and the controllers' default
gains, from the catalogue), the scenario (``scenario`` from the settings or the file), the
TOML file, the explicit settings (the Python API's keywords, the command line's flags). Every
value is validated here, once, before anything runs; errors name the Python settings.

Settings use these keys (the CLI flags with ``-`` written ``_``; a TOML file may use either):
physical ``m l D g beta k``; start and target ``q0 dq0 qd`` (pairs; ``q_d`` also works);
gains by name in a mapping ``gains`` (``{"K_P": 30}``: IDA-PBC ``K_B K_P K_V`` of eq. (21),
PD ``K_P K_D`` and FL ``phi_P phi_D`` of Sec. IV-B; missing ones keep their defaults) or as
the flat keys of the catalogue's gain flags (``KB KP KV``, ``pd_kp pd_kd``, ``fl_kp fl_kd``,
``K``, ``tau_ff``); ``controller`` (a name, a :class:`sipctl.laws.Law`, or a Python callable
``tau(t, x)``), ``scenario``, ``t_final`` (a number, or ``auto``: until settled and held, see
:mod:`sipctl.metrics`), ``dt`` (output sampling), ``rtol``, ``atol``, ``integrator``, ``h``
(the step of the fixed-step integrators, at most ``dt``; refused with the adaptive ones,
which choose their own steps), ``settle_tol``, ``hold``, ``t_cap``, ``control_rate``; with it,
the sensor (:mod:`sipctl.simulation.sensors`): ``noise_std`` (2 or 4 numbers), ``seed``,
``quantize``, ``delay``, ``velocity_filter`` (``measured`` or ``difference``),
``velocity_cutoff``; the actuator's limit is the plant parameter ``tau_max``; with ``controller
= "nmpc"`` (:mod:`sipctl.ocp.nmpc`, sampled: ``control_rate`` defaults to 100 Hz), its problem:
``nmpc_horizon``, ``nmpc_intervals``, ``nmpc_q`` (4 weights), ``nmpc_r``, ``nmpc_iterations``,
``nmpc_solver`` (``sqp``, ``ipopt``), ``nmpc_tau_bound`` (N m, or ``none``).
``model``: a member of the family of models (issue 21, ``pcc-tip``, ``quadratic-tip``, ...;
default the paper's ``affine-tip``), whose open loop runs (:func:`_resolve_member`): ``q0``,
``dq0``, ``qd`` then have one angle per configuration coordinate.
Numbers may be given as ``pi`` expressions (:mod:`sipctl.angles`).
"""

from __future__ import annotations

import inspect
import math
import tomllib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, fields
from functools import cache
from pathlib import Path

from sipctl import checks
from sipctl.angles import (
    parse_angles,
    parse_integer,
    parse_limit,
    parse_number,
    parse_pair,
    split_values,
    warn_if_degrees,
)
from sipctl.errors import ParameterError, setting
from sipctl.model.catalogue import (
    Controller,
    ControllerInfo,
    ModelInfo,
    catalogue,
    controller,
    gain_values,
)
from sipctl.ocp.nmpc import NAME as NMPC_NAME
from sipctl.ocp.nmpc import NMPC, NMPCSettings
from sipctl.params import Gains, PhysicalParams, check_gain
from sipctl.presets import Q_SV, get_scenario, q_sv
from sipctl.simulation.integrators import FIXED_STEP, MEMBERS, PYTHON_LAWS, integrator
from sipctl.simulation.runner import simulate
from sipctl.simulation.sensors import Sensor, check_sampled
from sipctl.simulation.trajectory import Trajectory

PHYSICAL = tuple(f.name for f in fields(PhysicalParams))  # m l D g beta k tau_max: the model's parameters
PAIRS = ("q0", "dq0", "qd")
NUMBERS = (*PHYSICAL, "dt", "rtol", "atol", "settle_tol", "hold", "t_cap")
TEXTS = ("controller", "scenario", "integrator", "model")
SENSOR_KEYS = ("noise_std", "seed", "quantize", "delay", "velocity_filter", "velocity_cutoff")
NMPC_KEYS = ("nmpc_horizon", "nmpc_intervals", "nmpc_q", "nmpc_r", "nmpc_iterations",
             "nmpc_solver", "nmpc_tau_bound")  # sipctl.ocp.nmpc
OUTPUT_KEYS = ("out", "plot", "shape", "animate")  # the files of `sipctl simulate`, also in its TOML file
OUTPUT_OPTIONS = ("size",)  # how they are drawn: the animation's width [px]
_SIM = inspect.signature(simulate).parameters  # the simulator's own defaults, not a copy
DEFAULTS: dict = {"controller": "ida-pbc", "q0": (math.pi / 4, -math.pi / 4), "dq0": (0.0, 0.0),
                  "qd": (0.0, 0.0), "t_final": checks.AUTO, "dt": _SIM["dt_out"].default,
                  "rtol": _SIM["rtol"].default, "atol": _SIM["atol"].default,
                  "integrator": _SIM["integrator"].default, "settle_tol": _SIM["settle_tol"].default,
                  "hold": _SIM["hold"].default, "t_cap": _SIM["t_cap"].default, **PhysicalParams().to_dict()}


@cache
def gain_flags() -> dict[str, tuple[str, str]]:
    """The flat gain keys (the CLI's flags), from the catalogue: ``key -> (controller label,
    gain or group name)``, e.g. ``"KB" -> ("ida-pbc", "K_B")``, ``"K" -> ("state-feedback", "K")``."""
    out: dict[str, tuple[str, str]] = {}
    for info in catalogue().controllers.values():
        for g in info.gains:
            if g.flag:
                out[g.flag] = (info.label, g.name)
        for group in info.groups:
            out[group] = (info.label, group)
    return out


def run_keys() -> tuple[str, ...]:
    """Every key a run's settings may have."""
    return (*NUMBERS, *gain_flags(), "gains", "t_final", "control_rate", "h", *PAIRS, *TEXTS, *SENSOR_KEYS,
            *NMPC_KEYS, "force", "early_stop")


@dataclass(frozen=True)
class RunSpec:
    """Everything a run needs, resolved and validated."""

    controller: str  # how the user names it: ida-pbc, pd, fl, none, a law's name, python
    params: PhysicalParams
    gains: Gains
    q0: tuple[float, ...]
    dq0: tuple[float, ...]
    q_d: tuple[float, ...]
    t_final: float | str  # seconds, or "auto"
    dt: float
    rtol: float
    atol: float
    integrator: str
    scenario: str | None = None
    settle_tol: float = DEFAULTS["settle_tol"]
    hold: float = DEFAULTS["hold"]
    t_cap: float = DEFAULTS["t_cap"]
    control_rate: float | None = None  # Hz: sampled control with zero-order hold; None: continuous
    h: float | None = None  # s: the step of a fixed-step integrator (radau-fixed, rk4); None: adaptive
    law: object | None = None  # a sipctl.laws.Law (compiled when the run starts) or PythonLaw, else None
    sensor: Sensor | None = None  # what the sampled law sees; None: the true state (no sensor settings)
    early_stop: bool = True  # t_final auto: end where the run is certified to stay settled (simulate's)
    model: ModelInfo | None = None  # a member of the family of models (issue 21); None: the default

    def make_controller(self) -> Controller:
        """The controller with its gains; a :class:`sipctl.laws.Law` is built and compiled here
        (once per content), when the run starts, not while its settings are resolved."""
        from sipctl.laws import Law, compile_law

        if isinstance(self.law, Law):
            compile_law(self.law)
            return controller(self.law.name, self.gains.values)
        if self.law is not None:  # a Python callable
            return self.law
        return controller(self.controller, self.gains.values, model=self.model)

    def to_dict(self) -> dict:
        """The resolved parameters, as saved next to outputs and printed by ``--json``."""
        return {"scenario": self.scenario, "controller": self.controller,
                "physical": self.params.to_dict(), "gains": self.gains.to_dict(),
                "q0": list(self.q0), "dq0": list(self.dq0), "q_d": list(self.q_d),
                "t_final": self.t_final, "dt": self.dt, "rtol": self.rtol, "atol": self.atol,
                "integrator": self.integrator, "settle_tol": self.settle_tol,
                **({"hold": self.hold, "t_cap": self.t_cap, "early_stop": self.early_stop}
                   if self.t_final == "auto" else {}),
                **({"control_rate": self.control_rate} if self.control_rate is not None else {}),
                **({"sensor": self.sensor.to_dict()} if self.sensor is not None else {}),
                **({"nmpc": self.law.settings.to_dict()} if isinstance(self.law, NMPC) else {}),
                **({"h": self.h} if self.h is not None else {}),
                **({"model": self.model.name} if self.model is not None else {})}


def normalise(settings: Mapping, source: str, allowed: tuple[str, ...] | None = None) -> dict:
    """``settings`` with ``-`` in keys read as ``_`` and ``q_d`` as ``qd``; unknown keys
    refused and ``None`` values dropped."""
    allowed = run_keys() if allowed is None else allowed
    out = {}
    for key, value in settings.items():
        k = str(key).replace("-", "_")
        k = "qd" if k == "q_d" else k
        if k not in allowed:
            raise ParameterError(f"{source}: unknown setting {key!r}")
        if value is not None:
            out[k] = value
    return out


def load_config(path: str | Path) -> dict:
    """The settings of a TOML file (flat keys, see the module docstring, plus ``out``,
    ``plot``, ``shape``, ``animate``)."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise ParameterError(f"config file {path} does not exist", "config") from None
    except (OSError, UnicodeDecodeError) as err:
        raise ParameterError(f"cannot read config file {path}: {err}", "config") from None
    except tomllib.TOMLDecodeError as err:
        raise ParameterError(f"config file {path} is not valid TOML: {err}", "config") from None
    except ValueError:  # Python reads integers of at most 4300 digits
        raise ParameterError(f"config file {path} holds an integer with too many digits to read",
                             "config") from None
    return normalise(data, f"config file {path}", (*run_keys(), *OUTPUT_KEYS, *OUTPUT_OPTIONS))


def _text(key: str, value) -> str:
    if not isinstance(value, str):
        raise ParameterError(f"{key} must be a string, got {value!r}", key)
    return value



def _numbers_and_horizon(merged: dict) -> tuple[dict, PhysicalParams, float | str, bool, float]:
    """The numeric settings of a run (parsed), its plant, its horizon (a number or ``auto``,
    checked against ``t_cap``), whether it is ``auto``, and its output sampling, checked."""
    num = {k: _number(merged[k], k) for k in NUMBERS if k in merged}
    params = PhysicalParams(**{k: num[k] for k in PHYSICAL})
    t_final = merged["t_final"]
    if not (isinstance(t_final, str) and t_final.strip().lower() == checks.AUTO):
        t_final = parse_number(t_final, "t_final")
    t_final = checks.horizon(t_final, num["t_cap"])
    for key in ("rtol", "atol", "settle_tol", "hold", "t_cap"):
        checks.positive(key, num[key])
    auto = t_final == checks.AUTO
    dt = checks.sampling(num["dt"], num["t_cap"] if auto else t_final, "t_cap" if auto else "t_final")
    return num, params, t_final, auto, dt

def resolve(settings: Mapping | None = None, config: Mapping | None = None) -> RunSpec:
    """The :class:`RunSpec` from explicit ``settings`` over ``config`` over the scenario over
    the defaults (see the module docstring)."""
    from sipctl import laws

    flags = normalise(settings or {}, "settings")
    own = flags.get("controller")
    law = None  # a law of one's own: a Law (compiled when it runs) or a Python callable
    if own is not None and not isinstance(own, str):
        if isinstance(own, laws.Law):
            law, flags["controller"] = own.validate(), own.name
        elif isinstance(own, NMPC):
            law, flags["controller"] = own, NMPC_NAME
        elif callable(own):
            law, flags["controller"] = laws.PythonLaw(own), laws.PYTHON
            _check_python_law(flags)
        else:
            raise ParameterError(f"controller must be a name, a sipctl.laws.Law, a sipctl.NMPC or a callable "
                                 f"tau(t, x), "
                                 f"got {own!r}", "controller")
    allowed = (*run_keys(), *OUTPUT_KEYS, *OUTPUT_OPTIONS)
    file = {k: v for k, v in normalise(config or {}, "config", allowed).items() if k in run_keys()}
    scenario_name = flags.get("scenario", file.get("scenario"))
    system = _model(flags.get("model", file.get("model")))
    if system.member:  # a member of the family (runner.simulate's model_info)
        return _resolve_member(system, law, flags, file, scenario_name)
    preset = get_scenario(_text("scenario", scenario_name)).settings() if scenario_name is not None else {}
    merged = {**DEFAULTS, **preset, **file, **flags}

    if law is None and laws.is_reference(merged["controller"]):  # FILE.py:NAME or module:NAME
        law = laws.load_law(merged["controller"]).validate()
        merged["controller"] = law.name
    python_law = isinstance(law, laws.PythonLaw)
    nmpc_given = [k for k in NMPC_KEYS if k in merged]
    if law is None and isinstance(merged["controller"], str) and merged["controller"].strip() == NMPC_NAME:
        law = _nmpc(merged)
    if isinstance(law, NMPC):  # its problem is its settings; a scenario's gains are its own controller's
        gains_given = sorted(k for k in (*flags, *file) if k in gain_flags() or k == "gains")
        if gains_given:
            raise ParameterError(f"nmpc takes no gains ({gains_given[0]}): its problem is set by "
                                 "nmpc_horizon, nmpc_intervals, nmpc_q, nmpc_r, ...", gains_given[0])
    elif nmpc_given and isinstance(law, NMPC):
        raise ParameterError(f"{', '.join(nmpc_given)}: an NMPC object carries its settings", *nmpc_given)
    elif nmpc_given:
        raise ParameterError(f"{', '.join(nmpc_given)} set{'s' if len(nmpc_given) == 1 else ''} the NMPC: "
                             f"give controller {NMPC_NAME}", *nmpc_given)
    if python_law:
        merged["integrator"] = flags.get("integrator", PYTHON_LAW_INTEGRATOR)
        info = None
    elif isinstance(law, NMPC):
        info = None
    elif isinstance(law, laws.Law):
        info = law.info()
    else:
        info = catalogue().controller(_text("controller", merged["controller"]))
    label = (NMPC_NAME if isinstance(law, NMPC) else laws.PYTHON) if info is None else info.label
    method = integrator(_text("integrator", merged["integrator"]))
    num, params, t_final, auto, dt = _numbers_and_horizon(merged)
    gains = (law.gains if isinstance(law, NMPC) else Gains(laws.PYTHON, (), ())) if info is None else _gains(
        info, params, [(preset, None), (file, "config"), (flags, "settings")])
    rate = merged.get("control_rate")
    rate = None if rate is None else checks.positive("control_rate", parse_number(rate, "control_rate"), "Hz")
    if isinstance(law, NMPC) and rate is None:
        rate = law.rate  # the NMPC is sampled by nature
    h = _step(merged.get("h"), method.name, dt)
    sensor = _sensor(merged, rate)
    start = merged["q0"]
    q0 = q_sv(params) if isinstance(start, str) and start == Q_SV else parse_pair(start, "q0")
    q_d = parse_pair(merged["qd"], "qd")
    for name, value in (("q0", q0), ("qd", q_d)):
        warn_if_degrees(name, value)
    if not merged.get("force"):  # a target the SIP cannot be held at, refused (eq. (1) at rest)
        from sipctl.model.equilibrium import check_target

        check_target(params, q_d)
    return RunSpec(controller=label, params=params, gains=gains, q0=tuple(q0),
                   dq0=parse_pair(merged["dq0"], "dq0"), q_d=q_d,
                   t_final=t_final, dt=dt, rtol=num["rtol"], atol=num["atol"],
                   integrator=method.name, scenario=scenario_name, settle_tol=num["settle_tol"],
                   hold=num["hold"], t_cap=num["t_cap"], control_rate=rate, h=h, law=law, sensor=sensor,
                   early_stop=_flag("early_stop", merged.get("early_stop", True)))


def _model(name) -> ModelInfo:
    """The model a run names (``None``: the default, the paper's)."""
    return catalogue().find_model(None if name is None else _text("model", name))


def _resolve_member(system: ModelInfo, law, flags: dict, file: dict, scenario_name) -> RunSpec:
    """A run of a member of the family (issue 21): one of its own controllers (IDA-PBC for ``n``
    angles, PD, collocated FL, ``none``, the default: derive/family_controllers.py) with their
    gains as for the paper's model, or a Python callable ``tau(t, x)``, on SciPy's integrators
    (default ``scipy-radau``, with the member's generated Jacobian); ``q0`` is required, with one
    angle per configuration coordinate, ``dq0`` and ``qd`` default to zeros, and a target that
    cannot be held is refused unless ``force``. The paper's presets, the laws compiled at run
    time, sampling, sensors and the generated Radau IIA drivers are the default model's, and are
    refused here."""
    from sipctl import laws

    given = {**file, **flags}
    name = system.name
    if scenario_name is not None:
        raise ParameterError(f"{setting('scenario')} {scenario_name} is a preset of the paper's model "
                             f"({catalogue().default_model}), not of {setting('model')} {name}")
    python_law = isinstance(law, laws.PythonLaw)
    label = laws.PYTHON if python_law else given.get("controller", "none")
    if not python_law and (law is not None or not isinstance(label, str)):
        shown = getattr(law, "name", None) or label
        raise ParameterError(f"controller {shown} is not derived for model {name}: its own controllers "
                             f"({', '.join(c.label for c in system.controllers.values())}) or a Python "
                             "callable tau(t, x)", "controller", "model")
    info = None if python_law else system.controller(_text("controller", label).strip())
    extra = sorted(k for k in given if k in ("control_rate", "h", *SENSOR_KEYS, *NMPC_KEYS))
    if extra:
        raise ParameterError(f"{extra[0]} does not apply to model {name}: its runs are continuous, with "
                             "no sensor, on SciPy's adaptive integrators", extra[0], "model")
    method = integrator(_text("integrator", given.get("integrator", MEMBERS[0])))
    if method.name not in MEMBERS:
        raise ParameterError(f"{setting('integrator')} {method.name} is the generated driver of the default "
                             f"model ({catalogue().default_model}) only; {setting('model')} {name} runs on "
                             f"{', '.join(MEMBERS)}")
    if "q0" not in given:
        raise ParameterError(f"model {name}: give q0, its {system.n_q} angle{'s' if system.n_q != 1 else ''} "
                             f"({' '.join(system.configuration)})", "q0", "model")
    merged = {**DEFAULTS, **given}
    num, params, t_final, auto, dt = _numbers_and_horizon(merged)
    if info is None:
        gains = Gains(label, (), ())
    else:
        known = {g.flag for c in system.controllers.values() for g in c.gains if g.flag}
        foreign = sorted(k for k in given if k in gain_flags() and k not in known)
        if foreign:
            owner = gain_flags()[foreign[0]][0]
            raise ParameterError(f"{foreign[0]} is a gain of the paper's model's {owner}, which model {name} "
                                 "does not have", foreign[0])
        gains = _gains(info, params, [(file, "config"), (flags, "settings")])
        label = info.label
    zeros = (0.0,) * system.n_q
    q0, dq0, q_d = (parse_angles(given.get(key, zeros), key, system.configuration, name)
                    for key in ("q0", "dq0", "qd"))
    for key, value in (("q0", q0), ("qd", q_d)):
        warn_if_degrees(key, value)
    if info is not None and not merged.get("force"):  # as for the paper's model, none included
        from sipctl.model.equilibrium import check_target

        check_target(params, q_d, system)
    return RunSpec(controller=label, params=params, gains=gains, q0=q0, dq0=dq0, q_d=q_d,
                   t_final=t_final, dt=dt, rtol=num["rtol"], atol=num["atol"], integrator=method.name,
                   settle_tol=num["settle_tol"], hold=num["hold"], t_cap=num["t_cap"], law=law,
                   early_stop=_flag("early_stop", merged.get("early_stop", True)), model=system)


def _flag(name: str, value) -> bool:
    """A yes/no setting: a bool (a TOML file's ``true``/``false``), else refused naming ``name``."""
    if not isinstance(value, bool):
        raise ParameterError(f"{name} must be true or false, got {value!r}", name)
    return value


def _nmpc(merged: Mapping) -> NMPC:
    """The NMPC of the settings ``nmpc_*`` (:class:`sipctl.ocp.nmpc.NMPCSettings`' defaults for
    the others)."""
    given = {}
    for key, field in (("nmpc_horizon", "horizon"), ("nmpc_r", "R")):
        if key in merged:
            given[field] = parse_number(merged[key], key)
    for key, field in (("nmpc_intervals", "intervals"), ("nmpc_iterations", "iterations")):
        if key in merged:
            given[field] = parse_integer(merged[key], key, minimum=1)
    if "nmpc_tau_bound" in merged:
        given["tau_bound"] = parse_limit(merged["nmpc_tau_bound"], "nmpc_tau_bound")
    if "nmpc_solver" in merged:
        given["solver"] = _text("nmpc_solver", merged["nmpc_solver"])
    if "nmpc_q" in merged:
        given["Q"] = tuple(parse_number(v, "nmpc_q") for v in split_values(merged["nmpc_q"]))
    return NMPC(NMPCSettings(**given))


def _sensor(merged: Mapping, rate: float | None) -> Sensor | None:
    """The run's :class:`~sipctl.simulation.sensors.Sensor` from its settings, or ``None`` when
    none is given; a sensor other than the ideal one needs ``control_rate``."""
    given = {k: merged[k] for k in SENSOR_KEYS if merged.get(k) is not None}
    if not given:
        return None
    std = split_values(given.get("noise_std", ()))
    cutoff = given.get("velocity_cutoff")
    quantize = given.get("quantize")
    sensor = Sensor(noise_std=tuple(parse_number(v, "noise_std") for v in std),
                    seed=parse_integer(given.get("seed", 0), "seed", minimum=0, maximum=2**64 - 1),
                    quantize=None if quantize is None else parse_number(quantize, "quantize"),
                    delay=parse_number(given.get("delay", 0.0), "delay"),
                    velocity=_text("velocity_filter", given.get("velocity_filter", "measured")),
                    cutoff=None if cutoff is None else parse_number(cutoff, "velocity_cutoff"))
    check_sampled(sensor, rate, tuple(given))  # a Python callable has no control_rate: refused before
    return sensor


PYTHON_LAW_INTEGRATOR = PYTHON_LAWS[0]  # a callable runs on the registry's first that can: SciPy's Radau


def _check_python_law(flags: dict) -> None:
    """A Python callable ``tau(t, x)`` takes no gains (close over them), runs on SciPy's
    integrators, and is continuous (no ``control_rate``)."""
    given = sorted(k for k in flags if k in gain_flags() or k == "gains")
    if given:
        raise ParameterError(f"a controller given as a Python callable takes no gains ({given[0]}); "
                             "let the callable hold them", given[0])
    name = flags.get("integrator")
    if name is not None and name not in PYTHON_LAWS:
        raise ParameterError("a controller given as a Python callable runs on "
                             f"{', '.join(PYTHON_LAWS[:-1])} or "
                             f"{PYTHON_LAWS[-1]}, not {name}; for generated-code speed write it as a "
                             "sipctl.laws.Law", "integrator")
    if flags.get("control_rate") is not None:
        raise ParameterError("control_rate needs a generated law (sipctl.laws.Law), not a Python callable",
                             "control_rate")


def _step(value, name: str, dt: float) -> float | None:
    """The fixed step ``h`` of the fixed-step integrators (default: the simulator's); refused
    with the adaptive integrators, which choose their own steps (by ``rtol``, ``atol``), and
    beyond ``dt`` (the steps land on every output sample, so they would be ``dt`` instead)."""
    if name not in FIXED_STEP:
        if value is not None:
            raise ParameterError(f"h is the step of the fixed-step integrators ({', '.join(FIXED_STEP)}); "
                                 f"{name} chooses its own steps (set rtol and atol instead)", "h")
        return None
    h = checks.positive("h", _SIM["h"].default if value is None else parse_number(value, "h"))
    if h > dt:
        raise ParameterError(f"h ({h:g}) must not exceed dt ({dt:g}): the fixed steps land on every output "
                             "sample", "h", "dt")
    return h


def _gain_level(level: Mapping, info: ControllerInfo, source: str | None) -> dict:
    """The gains one precedence level gives controller ``info``: canonical name -> (value, the
    key the user wrote), from its flat flag keys and its ``gains`` mapping. A level that chose
    another controller (a preset, a config file) gives none: its gains are that
    controller's. Otherwise a gain of another controller, or the same gain twice with two
    values, is refused (naming ``source``)."""
    out: dict = {}
    own = level.get("controller")
    if isinstance(own, str) and own not in (info.label, info.name):
        return out  # a level that chose another controller: its gains are that controller's
    for flag, (owner, gain) in gain_flags().items():
        if flag in level:
            if owner == info.label:
                out[gain] = (level[flag], flag)
            elif source is not None:
                raise ParameterError(f"{source}: {flag} is a gain of {owner}, not of {info.label}", flag)
    given = level.get("gains")
    if given is None:
        return out
    if not isinstance(given, Mapping):
        raise ParameterError(f"{source or 'scenario'}: gains must be a mapping of names to numbers, "
                             f"got {given!r}", "gains")
    for key, value in given.items():
        gain = info.canonical(key)
        if gain in out and out[gain][0] != value:
            raise ParameterError(f"{source}: gain {gain} given twice ({out[gain][0]!r} and {value!r})",
                                 "gains")
        out[gain] = (value, gain)
    return out


def _gains(info: ControllerInfo, params: PhysicalParams, levels) -> Gains:
    """The gains of controller ``info``: its defaults for the plant's stiffness (the catalogue's
    rule: IDA-PBC per Table I by ``k``) under the levels, lowest first, each number parsed
    (naming the key the user wrote) and checked (:meth:`ControllerInfo.check`)."""
    given: dict = {}
    for level, source in levels:
        given |= _gain_level(level, info, source)
    parsed = {}
    for name, (value, key) in given.items():
        if name in info.groups:
            parts = split_values(value)
            members = info.groups[name]
            if len(parts) != len(members):
                raise ParameterError(f"{key} must be {len(members)} numbers ({' '.join(members)}), "
                                     f"got {value!r}",
                                     key)
            parsed[name] = [check_gain(key, parse_number(v, key)) for v in parts]
        else:  # checked here, under the key the user wrote (KP, not K_P, which PD has too)
            parsed[name] = check_gain(key, parse_number(value, key))
    return info.check(gain_values(info, parsed, params.k))


def execute(spec: RunSpec, progress: Callable[[float], None] | None = None) -> Trajectory:
    """Simulate ``spec`` (eq. (1) in closed loop with the chosen controller)."""
    traj = simulate(spec.make_controller(), spec.params, spec.q0, dq0=spec.dq0, q_d=spec.q_d,
                    t_final=spec.t_final, dt_out=spec.dt, integrator=spec.integrator,
                    rtol=spec.rtol, atol=spec.atol, progress=progress, settle_tol=spec.settle_tol,
                    hold=spec.hold, t_cap=spec.t_cap, control_rate=spec.control_rate, sensor=spec.sensor,
                    early_stop=spec.early_stop, model_info=spec.model,
                    **({"h": spec.h} if spec.h is not None else {}))
    traj.settings = spec.to_dict()
    return traj


def summary(traj: Trajectory, spec: RunSpec | None = None) -> dict:
    """The figures of merit of one run (:meth:`Trajectory.to_dict`), with ``spec``'s resolved
    parameters under ``params``."""
    out = traj.to_dict()
    if spec is not None:
        out["params"] = spec.to_dict()
    return out


def run(settings: Mapping | None = None, config: Mapping | None = None,
        progress: Callable[[float], None] | None = None) -> tuple[RunSpec, Trajectory]:
    """Resolve and simulate in one call: what ``sipctl simulate`` does."""
    spec = resolve(settings, config)
    return spec, execute(spec, progress)


def _number(value, name: str) -> float | None:
    """``value`` parsed (:func:`sipctl.angles.parse_number`); ``None`` stays ``None`` where the
    default is ``None`` (``tau_max``: no limit), and so does ``"none"``."""
    if DEFAULTS.get(name, 0.0) is None and (value is None or str(value).strip().lower() in ("none", "inf")):
        return None
    return parse_number(value, name)


def physical_params(settings: Mapping | None = None) -> PhysicalParams:
    """:class:`PhysicalParams` from ``settings`` (``m l D g beta k``; others ignored) over the
    defaults, numbers parsed as in :func:`resolve`."""
    given = {k: v for k, v in (settings or {}).items() if k in PHYSICAL and v is not None}
    return PhysicalParams(**{k: _number(v, k) for k, v in {**DEFAULTS, **given}.items()
                             if k in PHYSICAL})
