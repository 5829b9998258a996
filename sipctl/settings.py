"""One simulation run, resolved from defaults, a preset, a TOML file and explicit settings.

Precedence, lowest first: the defaults (MODEL.md's parameters, the paper's gains), the
scenario (``scenario`` from the settings or the file), the TOML file, the explicit settings
(the command-line flags). Every value is validated here, once, before anything runs.

Settings use these keys (the CLI flags with ``-`` written ``_``; a TOML file may use either):
physical ``m l D g beta k``; start and target ``q0 dq0 qd`` (pairs; ``q_d`` also works);
gains by name in a mapping ``gains`` (``{"K_P": 30}``: IDA-PBC ``K_B K_P K_V`` of eq. (21),
PD ``K_P K_D`` and FL ``phi_P phi_D`` of Sec. IV-B; missing ones keep their defaults) or as
the CLI's flat keys ``KB KP KV``, ``pd_kp pd_kd``, ``fl_kp fl_kd``; ``controller``,
``scenario``, ``t_final`` (a number, or ``auto``: until settled and held, see
:mod:`sipctl.metrics`), ``dt`` (output sampling), ``rtol``, ``atol``, ``integrator``, ``h``
(the step of the fixed-step integrators ``radau-fixed`` and ``rk4``, at most ``dt``; refused
with the adaptive ones, which choose their own steps), ``settle_tol``, ``hold``, ``t_cap``.
Numbers may be given as ``pi`` expressions (:mod:`sipctl.angles`).
"""

from __future__ import annotations

import inspect
import math
import os
import tomllib
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sipctl.angles import parse_number, parse_pair
from sipctl.model.controllers import (
    CONTROLLERS,
    GAIN_NAMES,
    PAPER_GAINS,
    Controller,
    controller,
    gain_name,
    generated_name,
)
from sipctl.paper.scenarios import Q_SV, default_ida_gains, get_scenario, q_sv
from sipctl.params import ParameterError, PhysicalParams
from sipctl.simulation.runner import FIXED_STEP, INTEGRATORS, simulate
from sipctl.simulation.trajectory import Trajectory

PHYSICAL = ("m", "l", "D", "g", "beta", "k")
PAIRS = ("q0", "dq0", "qd")
# The CLI's gain flags: flag key -> (controller, gain name).
GAIN_FLAGS = {"KB": ("ida-pbc", "K_B"), "KP": ("ida-pbc", "K_P"), "KV": ("ida-pbc", "K_V"),
              "pd_kp": ("pd", "K_P"), "pd_kd": ("pd", "K_D"),
              "fl_kp": ("fl", "phi_P"), "fl_kd": ("fl", "phi_D"), "tau_ff": ("state-feedback", "tau_ff"),
              "K": ("state-feedback", "K")}  # K: the four K0..K3 at once
NUMBERS = (*PHYSICAL, "dt", "rtol", "atol", "settle_tol", "hold", "t_cap")
TEXTS = ("controller", "scenario", "integrator")
RUN_KEYS = (*NUMBERS, *GAIN_FLAGS, "gains", "t_final", "control_rate", "h", *PAIRS, *TEXTS)
OUTPUT_KEYS = ("out", "plot", "shape", "animate")  # allowed in a TOML file, used by the CLI
_SIM = inspect.signature(simulate).parameters  # the simulator's own defaults, not a copy
DEFAULTS: dict = {"controller": "ida-pbc", "q0": (math.pi / 4, -math.pi / 4), "dq0": (0.0, 0.0),
                  "qd": (0.0, 0.0), "t_final": _SIM["t_final"].default, "dt": _SIM["dt_out"].default,
                  "rtol": _SIM["rtol"].default, "atol": _SIM["atol"].default,
                  "integrator": _SIM["integrator"].default, "settle_tol": _SIM["settle_tol"].default,
                  "hold": _SIM["hold"].default, "t_cap": _SIM["t_cap"].default, **PhysicalParams().to_dict()}


@dataclass(frozen=True)
class RunSpec:
    """Everything a run needs, resolved and validated."""

    controller: str  # CLI name: ida-pbc, pd, fl, none
    params: PhysicalParams
    gains: tuple[float, ...]
    q0: tuple[float, float]
    dq0: tuple[float, float]
    q_d: tuple[float, float]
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
    law: object | None = None  # a Python callable's controller (sipctl.laws.PythonLaw), else None

    def make_controller(self) -> Controller:
        return self.law if self.law is not None else controller(self.controller, self.gains)

    def to_dict(self) -> dict:
        """The resolved parameters, as saved next to outputs and printed by ``--json``."""
        return {"scenario": self.scenario, "controller": self.controller,
                "physical": self.params.to_dict(), "gains": self.make_controller().gains.to_dict(),
                "q0": list(self.q0), "dq0": list(self.dq0), "q_d": list(self.q_d),
                "t_final": self.t_final, "dt": self.dt, "rtol": self.rtol, "atol": self.atol,
                "integrator": self.integrator, "settle_tol": self.settle_tol,
                **({"hold": self.hold, "t_cap": self.t_cap} if self.t_final == "auto" else {}),
                **({"control_rate": self.control_rate} if self.control_rate is not None else {}),
                **({"h": self.h} if self.h is not None else {})}


def normalise(settings: Mapping, source: str, allowed: tuple[str, ...] = RUN_KEYS) -> dict:
    """``settings`` with ``-`` in keys read as ``_`` and ``q_d`` as ``qd``; unknown keys and
    ``None`` values dropped/refused."""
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
        raise ParameterError(f"config file {path} does not exist") from None
    except (OSError, UnicodeDecodeError) as err:
        raise ParameterError(f"cannot read config file {path}: {err}") from None
    except tomllib.TOMLDecodeError as err:
        raise ParameterError(f"config file {path} is not valid TOML: {err}") from None
    except ValueError:  # Python reads integers of at most 4300 digits
        raise ParameterError(f"config file {path} holds an integer with too many digits to read") from None
    return normalise(data, f"config file {path}", (*RUN_KEYS, *OUTPUT_KEYS))


def _text(key: str, value) -> str:
    if not isinstance(value, str):
        raise ParameterError(f"{key} must be a string, got {value!r}")
    return value


def resolve(settings: Mapping | None = None, config: Mapping | None = None) -> RunSpec:
    """The :class:`RunSpec` from explicit ``settings`` over ``config`` over the scenario over
    the defaults (see the module docstring)."""
    flags = normalise(settings or {}, "settings")
    python_law = None
    if "controller" in flags and not isinstance(flags["controller"], str):
        # A law of one's own: a Law (compiled and registered as a controller) or a callable.
        from sipctl import laws

        own = flags["controller"]
        if isinstance(own, laws.Law):
            flags["controller"] = laws.compile_law(own).name
        elif callable(own):
            python_law, flags["controller"] = laws.PythonLaw(own), laws.PYTHON
            _check_python_law(flags)
    file = {k: v for k, v in normalise(config or {}, "config", (*RUN_KEYS, *OUTPUT_KEYS)).items()
            if k in RUN_KEYS}
    scenario_name = flags.get("scenario", file.get("scenario"))
    preset = get_scenario(_text("scenario", scenario_name)).settings() if scenario_name is not None else {}
    merged = {**DEFAULTS, **preset, **file, **flags}

    name = _text("controller", merged["controller"])
    name = {"ida_pbc": "ida-pbc"}.get(name, name)
    if python_law is not None:
        merged["integrator"] = flags.get("integrator", PYTHON_LAW_INTEGRATOR)
    elif name not in CONTROLLERS:
        raise ParameterError(f"unknown controller {name!r}; choose from {', '.join(CONTROLLERS)}")
    integrator = _text("integrator", merged["integrator"])
    if integrator not in INTEGRATORS:
        raise ParameterError(f"unknown integrator {integrator!r}; choose from {', '.join(INTEGRATORS)}")
    num = {k: parse_number(merged[k], k.replace("_", "-")) for k in NUMBERS if k in merged}
    params = PhysicalParams(**{k: num[k] for k in PHYSICAL})
    t_final = merged["t_final"]
    auto = isinstance(t_final, str) and t_final.strip().lower() == "auto"
    t_final = "auto" if auto else parse_number(t_final, "t-final")
    for key in ("dt", "rtol", "atol", "settle_tol", "hold", "t_cap"):
        if num[key] <= 0:
            raise ParameterError(f"{key.replace('_', '-')} must be > 0, got {num[key]:g}")
    horizon = num["t_cap"] if auto else t_final
    if not auto and t_final <= 0:
        raise ParameterError(f"t-final must be > 0 or 'auto', got {t_final:g}")
    if num["dt"] > horizon:
        raise ParameterError(f"dt ({num['dt']:g}) must not exceed t-final ({horizon:g})")
    gains = () if python_law is not None else _gains(name, params, [(preset, None), (file, "config"),
                                                                       (flags, "settings")])
    rate = merged.get("control_rate")
    rate = None if rate is None else parse_number(rate, "control-rate")
    if rate is not None and rate <= 0:
        raise ParameterError(f"control-rate must be > 0 Hz, got {rate:g}")
    h = _step(merged.get("h"), integrator, num["dt"])
    q0 = q_sv(params) if merged["q0"] == Q_SV else parse_pair(merged["q0"], "q0")
    return RunSpec(controller=name, params=params, gains=gains, q0=tuple(q0),
                   dq0=parse_pair(merged["dq0"], "dq0"), q_d=parse_pair(merged["qd"], "qd"),
                   t_final=t_final, dt=num["dt"], rtol=num["rtol"], atol=num["atol"],
                   integrator=integrator, scenario=scenario_name, settle_tol=num["settle_tol"],
                   hold=num["hold"], t_cap=num["t_cap"], control_rate=rate, h=h, law=python_law)


PYTHON_LAW_INTEGRATOR = "scipy-radau"  # a callable runs on SciPy (see benchmarks/results.md)


def _check_python_law(flags: dict) -> None:
    """A Python callable ``tau(t, x)`` takes no gains (close over them), runs on SciPy's
    integrators, and is continuous (no ``control_rate``)."""
    given = sorted(k for k in flags if k in GAIN_FLAGS or k == "gains")
    if given:
        raise ParameterError(f"a controller given as a Python callable takes no gains ({given[0]}); "
                             "let the callable hold them")
    integrator = flags.get("integrator")
    if integrator is not None and not str(integrator).startswith("scipy-"):
        raise ParameterError(f"a controller given as a Python callable runs on scipy-radau, scipy-bdf or "
                             f"scipy-lsoda, not {integrator}; for generated-code speed write it as a "
                             "sipctl.laws.Law")
    if flags.get("control_rate") is not None:
        raise ParameterError("control_rate needs a generated law (sipctl.laws.Law), not a Python callable")


def _step(value, integrator: str, dt: float) -> float | None:
    """The fixed step ``h`` of ``radau-fixed`` and ``rk4`` (default: the simulator's); refused
    with the adaptive integrators, which choose their own steps (by ``rtol``, ``atol``), and
    beyond ``dt`` (the steps land on every output sample, so they would be ``dt`` instead)."""
    if integrator not in FIXED_STEP:
        if value is not None:
            raise ParameterError(f"h is the step of the fixed-step integrators ({', '.join(FIXED_STEP)}); "
                                 f"{integrator} chooses its own steps (set rtol and atol instead)")
        return None
    h = _SIM["h"].default if value is None else parse_number(value, "h")
    if not h > 0:
        raise ParameterError(f"h must be > 0, got {h:g}")
    if h > dt:
        raise ParameterError(f"h ({h:g}) must not exceed dt ({dt:g}): the fixed steps land on every output "
                             "sample")
    return h


def _gain_level(level: Mapping, controller: str, source: str | None) -> dict:
    """The gains one precedence level gives ``controller``: canonical name -> (value, the key
    the user wrote), from its flat flag keys and its ``gains`` mapping. A level that chose
    another controller (a preset, a config file) gives none: its gains are that
    controller's. Otherwise a gain of another controller, or the same gain twice with two
    values, is refused (naming ``source``)."""
    out: dict = {}
    own = level.get("controller")
    if own is not None and {"ida_pbc": "ida-pbc"}.get(own, own) != controller:
        return out  # a level that chose another controller: its gains are that controller's
    for flag, (owner, gain) in GAIN_FLAGS.items():
        if flag in level:
            if owner == controller:
                out[gain] = (level[flag], flag.replace("_", "-"))
            elif source is not None:
                raise ParameterError(f"{source}: {flag.replace('_', '-')} is a gain of {owner}, "
                                     f"not of {controller}")
    given = level.get("gains")
    if given is None:
        return out
    if not isinstance(given, Mapping):
        raise ParameterError(f"{source or 'scenario'}: gains must be a mapping of names to numbers, "
                             f"got {given!r}")
    for key, value in given.items():
        gain = gain_name(controller, key)
        if gain in out and out[gain][0] != value:
            raise ParameterError(f"{source}: gain {gain} given twice ({out[gain][0]!r} and {value!r})")
        out[gain] = (value, gain)
    return out


def _gains(name: str, params: PhysicalParams, levels) -> tuple[float, ...]:
    """The gains of controller ``name``: the defaults (the paper's; IDA-PBC per Table I by
    ``k``) under the levels, lowest first."""
    key = generated_name(name)
    default = default_ida_gains(params.k) if name == "ida-pbc" else PAPER_GAINS[key]
    values = {g: (v, g) for g, v in zip(GAIN_NAMES[key], default, strict=True)}
    for level, source in levels:
        values |= _gain_level(level, name, source)
    if "K" in values:  # state feedback: the vector K stands for K0..K3
        vector, label = values.pop("K")
        parts = vector.replace(",", " ").split() if isinstance(vector, str) else list(np.ravel(vector))
        if len(parts) != 4:
            raise ParameterError(f"{label} must be 4 numbers (K0 K1 K2 K3), got {vector!r}")
        values |= {f"K{i}": (v, label) for i, v in enumerate(parts)}
    missing = [g for g in GAIN_NAMES[key] if isinstance(values[g][0], float) and math.isnan(values[g][0])]
    if missing:  # a registered law without defaults
        raise ParameterError(f"controller {name} has no default for {', '.join(missing)}: give "
                             f"gains={{{', '.join(repr(g) + ': ...' for g in missing)}}}")
    gains = tuple(parse_number(*values[g]) for g in GAIN_NAMES[key])
    if name == "ida-pbc" and gains[0] <= 0:
        raise ParameterError(f"KB (K_B) must be > 0, got {gains[0]:g}")
    return gains


def execute(spec: RunSpec, progress: Callable[[float], None] | None = None) -> Trajectory:
    """Simulate ``spec`` (eq. (1) in closed loop with the chosen controller)."""
    traj = simulate(spec.make_controller(), spec.params, spec.q0, dq0=spec.dq0, q_d=spec.q_d,
                    t_final=spec.t_final, dt_out=spec.dt, integrator=spec.integrator,
                    rtol=spec.rtol, atol=spec.atol, progress=progress, settle_tol=spec.settle_tol,
                    hold=spec.hold, t_cap=spec.t_cap, control_rate=spec.control_rate,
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


def physical_params(settings: Mapping | None = None) -> PhysicalParams:
    """:class:`PhysicalParams` from ``settings`` (``m l D g beta k``; others ignored) over the
    defaults, numbers parsed as in :func:`resolve`."""
    given = {k: v for k, v in (settings or {}).items() if k in PHYSICAL and v is not None}
    return PhysicalParams(**{k: parse_number(v, k) for k, v in {**DEFAULTS, **given}.items()
                             if k in PHYSICAL})


def check_outputs(outputs: Mapping[str, object]) -> None:
    """Refuse, before anything runs, outputs that cannot be written: a value that is not a
    file name, a format the output cannot have (``out``: ``.csv`` or ``.npz``; ``plot`` and
    ``shape``: an image, ``.png``, ``.pdf``, ``.svg``, ...; ``animate``: ``.gif``), a path
    that is not a regular file or whose folder does not exist, and two outputs that name
    one file (the trajectory's ``.params.json`` included)."""
    from sipctl import io

    suffixes = {"out": io.TRAJECTORY_SUFFIXES, "plot": io.IMAGE_SUFFIXES, "shape": io.IMAGE_SUFFIXES,
                "animate": io.ANIMATION_SUFFIXES}
    seen: dict[str, str] = {}
    for key, path in outputs.items():
        if path is None:
            continue
        if not isinstance(path, str | os.PathLike) or not str(path):
            raise ParameterError(f"{key} must be a file name, got {path!r}")
        files = [(key, io.check_writable(path, suffixes.get(key)))]
        if key == "out":
            files.append((f"{key}'s parameters", io.check_writable(io.params_path(path))))
        for name, file in files:
            real = os.path.realpath(file)
            if real in seen:
                raise ParameterError(f"{seen[real]} and {name} name the same file {file}")
            seen[real] = name


def write_outputs(traj: Trajectory, spec: RunSpec, out: str | None = None, plot: str | None = None,
                  shape: str | None = None, animate: str | None = None) -> list[Path]:
    """Write the requested files for one run (atomically): trajectory and parameters, the
    Fig. 4a-style time plot, the Fig. 4d-style shape plot, the animation."""
    from sipctl import io

    check_outputs({"out": out, "plot": plot, "shape": shape, "animate": animate})
    written: list[Path] = []
    gains = ", ".join(f"{n} = {v:g}" for n, v in spec.make_controller().gains.to_dict().items())
    title = f"{spec.scenario or spec.controller}" + (f" ({gains})" if gains else "") + \
        f": k = {spec.params.k:g}, q0 = [{spec.q0[0]:.4g}, {spec.q0[1]:.4g}]"
    if out:
        written += io.write_trajectory(out, traj, spec.to_dict())
    if plot or shape or animate:
        from sipctl import plots  # matplotlib: only when a figure is asked for (start-up time)
    if plot:
        written.append(plots.save(plots.trajectory_figure(traj, "time", title), plot))
    if shape:
        written.append(plots.save(plots.trajectory_figure(traj, "shape", title), shape))
    if animate:
        written.append(plots.animate(traj, animate))
    return written
