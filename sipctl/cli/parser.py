"""The ``sipctl`` argument parser: its commands, options and help.

The model's parameters, the controllers, their gain flags and defaults, and the integrators are
not listed here: they are read from the catalogue (:mod:`sipctl.model.catalogue`, the
manifest's) and from the registry of integrators (:mod:`sipctl.simulation.integrators`), so a
new controller or integrator appears in every command's options and help by itself.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from functools import cache

from sipctl.errors import GeneratedCodeError, ParameterError
from sipctl.io import ANIMATION_WIDTH_PX
from sipctl.metrics import PAPER_HORIZON_S, SETTLE_TOL
from sipctl.model.catalogue import ControllerInfo, catalogue
from sipctl.ocp.nmpc import NAME as NMPC_NAME
from sipctl.ocp.nmpc import RATE as NMPC_RATE
from sipctl.ocp.nmpc import SOLVERS as NMPC_SOLVERS
from sipctl.ocp.nmpc import NMPCSettings
from sipctl.simulation.integrators import DEFAULT, INTEGRATORS
from sipctl.simulation.sensors import VELOCITY
from sipctl.sweeps import CAUSES, STUDY_CONTROLLERS, TORQUE_BUDGETS

PAIR_OPTIONS = ("--q0", "--dq0", "--qd", "--box", "--grid", "--th0-range", "--th1-range", "--k-range",
                "--kp-range", "--q-max", "--budget-grid")
ANGLE_OPTIONS = ("--q0", "--dq0", "--qd", "--box")  # one value per angle of --model's model
SCALAR_OPTIONS = ("--tau", "--t-final", "--dt", "--rtol", "--atol", "--tol", "--settle-tol", "--hold",
                  "--t-cap", "--control-rate", "--h", "--quantize", "--delay",
                  "--velocity-cutoff", "--nmpc-horizon", "--nmpc-r",
                  "--nmpc-tau-bound")  # besides the parameters and gains
SENSOR_NOISE_VALUES = 4  # --noise-std takes 2 or 4
SHORT_OPTIONS = ("-q", "-v", "-h")  # after a value that may be 2 or 4 numbers: an option


GAINS_GROUP = "gains (defaults: the paper's, by the plant's k; each applies to its controller only)"


class UsageError(Exception):
    """Bad command line."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, no usage block
        raise UsageError(f"{message} (see `{self.prog} --help`)")


class _Version(argparse.Action):
    """``--version``: built only when asked (reads the generated manifest if there is one)."""

    def __init__(self, option_strings, dest=argparse.SUPPRESS, default=argparse.SUPPRESS, help=None):
        super().__init__(option_strings, dest=dest, default=default, nargs=0, help=help)

    def __call__(self, parser, namespace, values, option_string=None):
        print(version_text())
        parser.exit()


def version_text() -> str:
    """``sipctl X.Y.Z (generated code <hash>, CasADi ..., Python ...)``."""
    import platform

    from sipctl import __version__

    parts = []
    try:
        from sipctl.model import generated

        man = generated.manifest()
        parts.append(f"generated code {man['content_hash'][:12]}")
        import casadi

        parts.append(f"CasADi {casadi.__version__}")
    except Exception:  # --version must answer even without generated code
        pass
    parts.append(f"Python {platform.python_version()}")
    return f"sipctl {__version__} ({', '.join(parts)})"


def _verbosity_args(p: argparse.ArgumentParser, top: bool) -> None:
    """``-q``/``-v``, accepted before or after the command (``sipctl -q sweep ...`` or
    ``sipctl sweep ... -q``); below the top level they only override when given."""
    g = p.add_mutually_exclusive_group()
    default = {} if top else {"default": argparse.SUPPRESS}
    g.add_argument("-q", "--quiet", action="store_const", dest="verbosity", const=0, **default,
                   help="print no progress or status lines on stderr (warnings and errors still)")
    g.add_argument("-v", "--verbose", action="store_const", dest="verbosity", const=2, **default,
                   help="print more on stderr: progress every 10%% in a log; for simulate, the resolved "
                        "settings and the integrator's statistics")


def option(key: str) -> str:
    """The option of a setting: ``--t-final`` for ``t_final``, ``--KB`` for ``KB``."""
    return "--" + key.replace("_", "-")


@cache
def value_options() -> dict[str, int]:
    """The options whose values may start with ``-`` (``--q0 pi/4 -pi/4``, ``--KP -1``), and how
    many values each takes."""
    cat = catalogue()
    out = {o: 2 for o in PAIR_OPTIONS} | {o: 1 for o in SCALAR_OPTIONS} | {"--noise-std": SENSOR_NOISE_VALUES,
                                                                             "--nmpc-q": 4}
    out |= {option(p.name): 1 for p in cat.model.parameters}
    for info in cat.controllers.values():
        out |= {option(g.flag): 1 for g in info.gains if g.flag}
        out |= {option(group): len(members) for group, members in info.groups.items()}
    return out


def _angles_of(argv: Sequence[str]) -> int | None:
    """The number of angles of the model ``--model NAME`` in ``argv`` names (a member of the
    family of models), or ``None``: none given, or a name the resolver will refuse."""
    if "--model" not in argv and not any(a.startswith("--model=") for a in argv):
        return None  # the catalogue is not asked (start-up time)
    for i, tok in enumerate(argv):
        name = argv[i + 1] if tok == "--model" and i + 1 < len(argv) else (
            tok.partition("=")[2] if tok.startswith("--model=") else None)
        if name is not None:
            try:
                return catalogue().find_model(name).n_q
            except (ParameterError, GeneratedCodeError):
                return None
    return None


def join_values(argv: Sequence[str]) -> list[str]:
    """Let values start with ``-``: ``--q0 pi/4 -pi/4`` becomes ``--q0=pi/4 -pi/4`` (``--K``
    takes four values; ``--q0`` one per angle of ``--model``'s model) and ``--KP -1`` becomes
    ``--KP=-1``, so argparse does not read ``-pi/4`` as an option."""
    counts = value_options()
    if _angles_of(argv) is not None:  # a member: every value up to the next option, checked by the resolver
        counts = {**counts, **dict.fromkeys(ANGLE_OPTIONS, len(argv))}
    out: list[str] = []
    i = 0
    while i < len(argv):
        tok = argv[i]
        if tok == "--":
            out += argv[i:]
            break
        count = counts.get(tok)
        if count is not None and count > 1:
            vals = []
            for nxt in argv[i + 1:i + 1 + count]:
                if nxt.startswith("--") or nxt in SHORT_OPTIONS:  # the next option, not a value
                    break
                vals.append(nxt)
            if vals:  # too few values: the resolver says how many it needs
                out.append(f"{tok}={' '.join(vals)}")
                i += 1 + len(vals)
                continue
        elif count == 1 and i + 1 < len(argv) and argv[i + 1].startswith("-") \
                and not argv[i + 1].startswith("--"):
            out.append(f"{tok}={argv[i + 1]}")
            i += 2
            continue
        out.append(tok)
        i += 1
    return out


# --- help from the catalogue and the registry ----------------------------------------------------


def _defaults_text(info: ControllerInfo, index: int) -> str:
    """``default 25, or 1 if k >= 2`` for gain ``index`` of ``info`` (its defaults per ``k``)."""
    rows = sorted(info.defaults, key=lambda d: d.k)
    if not rows:
        return "no default"
    values = [row.values[index] for row in rows]
    text = f"default {values[0]:g}"
    for row, value, before in zip(rows[1:], values[1:], values, strict=False):
        if value != before:
            text += f", or {value:g} if k >= {row.k:g}"
    return text + (" (Table I)" if len(set(values)) > 1 else "")


def gain_help(info: ControllerInfo, index: int) -> str:
    """``IDA-PBC K_B (> 0; default 10): desired inertia B_d = K_B B, dimensionless``."""
    g = info.gains[index]
    return (f"{info.title} {g.name} ({'> 0; ' if g.positive else ''}{_defaults_text(info, index)})"
            + (f": {', '.join(p for p in (g.description, g.unit) if p)}" if g.description else ""))


def _equation(text: str) -> str:
    """``eq. (21)`` for an equation number, a section as it is (``Sec. IV-B-1``)."""
    return f"eq. {text}" if text.startswith("(") else text


def controller_help(nmpc: bool = False) -> str:
    """The controllers to choose from, each with its equation (and the NMPC where it runs)."""
    cat = catalogue()
    choices = ", ".join(f"{c.label} ({_equation(c.equation)})" for c in cat.controllers.values() if c.builtin)
    extra = f", {NMPC_NAME} (receding-horizon optimal control, sampled at --control-rate, default " \
            f"{NMPC_RATE:g} Hz; see the NMPC options)" if nmpc else ""
    return (f"{choices}{extra}; default {cat.controller('ida-pbc').label}; or a law of one's own: "
            "FILE.py:NAME or module:NAME, a sipctl.Law or a function returning one (compiled on first use)")


def _nmpc_args(p: argparse.ArgumentParser) -> None:
    """The NMPC's problem (:class:`sipctl.ocp.nmpc.NMPCSettings`), for --controller nmpc."""
    d = NMPCSettings()
    g = p.add_argument_group("NMPC (--controller nmpc: at each sample, the optimal torques over a horizon on "
                             "the model, the first applied; CasADi sqpmethod + qrqp)")
    g.add_argument("--nmpc-horizon", metavar="S", help=f"prediction horizon [s] (default {d.horizon:g})")
    g.add_argument("--nmpc-intervals", metavar="N",
                   help=f"intervals of held torque over the horizon, each one Radau IIA step (default "
                        f"{d.intervals})")
    g.add_argument("--nmpc-q", metavar="'Q0 Q1 Q2 Q3'",
                   help="state weights on (theta0 - qd0, theta1 - qd1, dtheta0, dtheta1) (default "
                        f"{' '.join(f'{v:g}' for v in d.Q)}); the terminal cost is the LQR cost to go "
                        "of Q, R")
    g.add_argument("--nmpc-r", metavar="X", help=f"torque weight (default {d.R:g})")
    g.add_argument("--nmpc-iterations", metavar="N",
                   help=f"SQP steps per sample (default {d.iterations}: real-time iteration, warm-started "
                        "from the previous solution shifted by one period; the first sample is solved to "
                        "convergence)")
    g.add_argument("--nmpc-tau-bound", metavar="X|none",
                   help=f"the largest torque [N m] it plans (default {d.tau_bound:g}; the actuator's "
                        "--tau-max too, if lower); none: only --tau-max")
    g.add_argument("--nmpc-solver", choices=tuple(NMPC_SOLVERS), metavar="|".join(NMPC_SOLVERS),
                   help="sqp (default: " + NMPC_SOLVERS["sqp"] + ", --nmpc-iterations per sample) or ipopt "
                        "(to convergence at every sample: slower, a reference)")


def model_help() -> str:
    """The models to choose from: the default and the members of the family in ``generated/``."""
    cat = catalogue()
    return (f"the model (default {cat.default_model}, the paper's); a member of the family of models "
            "(issue 21): "
            f"{', '.join(n for n in cat.model_names if n != cat.default_model) or 'none generated'}; "
            "a member runs its own ida-pbc, pd, fl or none (the default for a member; the same gain flags) "
            "on SciPy's integrators")


def _model_arg(p: argparse.ArgumentParser, what: str) -> None:
    p.add_argument("--model", metavar="NAME", help=f"{model_help()}; {what}")


def integrator_help() -> str:
    """The integrators to choose from, from the registry."""
    return "; ".join(f"{name}{' (default)' if name == DEFAULT else ''}: {i.description}"
                     for name, i in INTEGRATORS.items())


def _physical(p: argparse.ArgumentParser, k_default: str | None = None,
              without: tuple[str, ...] = ()) -> None:
    params = [q for q in catalogue().model.parameters if q.name not in without]
    shown = " ".join(f"{q.name}={_value(q.default)}" for q in params)
    g = p.add_argument_group(f"plant parameters (defaults: the paper's, {shown})")
    for q in params:
        note = f"; {q.note}" if q.note else ""
        g.add_argument(option(q.name), metavar="X", default=k_default if q.name == "k" else None,
                       help=f"{q.description} [{q.unit}] (default {_value(q.default)}{note})")


def _value(v: float | None) -> str:
    return "none" if v is None else f"{v:g}"


def _gain_args(g) -> None:
    """Every controller's gain flags, and its groups (``--K``), from the catalogue."""
    for info in catalogue().controllers.values():
        for i, gain in enumerate(info.gains):
            if gain.flag:
                g.add_argument(option(gain.flag), dest=gain.flag, metavar="X", help=gain_help(info, i))
        for group, members in info.groups.items():
            g.add_argument(option(group), dest=group, metavar=f"'{' '.join(members)}'",
                           help=f"{info.label} gains {', '.join(members)} at once: {info.formula} "
                                f"({info.description})")


def _ida_pbc_gain_args(p: argparse.ArgumentParser, flags: Sequence[str]) -> None:
    """IDA-PBC's gain ``flags`` for the analyses of Fig. 3, defaulting to the catalogue's first
    row of defaults (Table I's ``k = 1`` row)."""
    info = catalogue().controller("ida-pbc")
    defaults = dict(zip(info.gain_names, info.default_gains(), strict=True))
    for g in info.gains:
        if g.flag in flags:  # not given: the library's default (sipctl.model.stability.ida_pbc_gain)
            p.add_argument(option(g.flag), metavar="X",
                           help=f"IDA-PBC {g.name} (default {defaults[g.name]:g})")


def _early_stop_arg(p, text: str) -> None:
    """``--no-early-stop``: the setting ``early_stop = False`` (:mod:`sipctl.simulation.certificate`)."""
    p.add_argument("--no-early-stop", dest="early_stop", action="store_const", const=False, default=None,
                   help=text)


def _controller_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--controller", help=controller_help())
    _physical(p)
    g = p.add_argument_group(GAINS_GROUP)
    _gain_args(g)


def _sensor_args(p: argparse.ArgumentParser, without: tuple[str, ...] = (), title: str | None = None,
                 defaults: dict[str, str] | None = None) -> None:
    """The sensor's flags (:class:`sipctl.simulation.sensors.Sensor`), but those ``without``."""
    defaults = defaults or {}
    g = p.add_argument_group(title or "sensor (with --control-rate: what the sampled law sees; default: "
                                      "the true state)")
    flags = {
        "noise_std": dict(metavar="'S0 S1 [S2 S3]'",
                          help="Gaussian measurement noise, standard deviations on theta0 theta1 [rad] (and "
                               "on dtheta0 dtheta1 [rad/s] if four values), drawn per sample from --seed"),
        "seed": dict(metavar="N",
                     help="seed of the noise (default 0): a seed gives the same run bit for bit"),
        "quantize": dict(metavar="RAD", help="angles read as multiples of this (Q round(q / Q))"),
        "delay": dict(metavar="S", help="the law at t_k uses the state measured at t_k - S (any S >= 0, not "
                                        "only whole periods; before t = 0 the initial state); default 0"),
        "velocity_filter": dict(choices=VELOCITY, metavar="|".join(VELOCITY),
                                help="the law's rates: measured (default: the sensor's own, as without a "
                                     "sensor model) or difference (backward difference of the measured "
                                     "angles)"),
        "velocity_cutoff": dict(metavar="HZ",
                                help="with --velocity-filter difference: a first-order low-pass of this "
                                     "cut-off"),
    }
    for key, kwargs in flags.items():
        if key in without:
            continue
        if key in defaults:
            kwargs = {**kwargs, "default": defaults[key], "help": f"{kwargs['help']} (here: {defaults[key]})"}
        g.add_argument(option(key), **kwargs)


def _workers_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--workers", metavar="N", help="processes (default: every core this process may use)")


def _sweep_parser(sub) -> None:
    w = sub.add_parser("sweep", help="thousands of runs: basin of attraction, Fig. 3 gain map, robustness; "
                                     "under limits: torque budget, delay margin, noise",
                       allow_abbrev=False)
    kinds = w.add_subparsers(dest="sweep", metavar="SWEEP", parser_class=_Parser)
    kinds.required = True
    b = kinds.add_parser("basin", allow_abbrev=False,
                         help="which starts (at rest) reach q_d by t-final, how fast, with what torque")
    _controller_args(b)
    b.add_argument("--grid", metavar="'N0 N1'", default="100 100", help="starts per axis (default 100 100)")
    _early_stop_arg(b, "run every start to --t-final, also those certified to stay settled (IDA-PBC's "
                       "H_d < c; README, Exact early stops)")
    u = kinds.add_parser("budget", allow_abbrev=False,
                         help="how much torque each controller needs: the basin under actuator limits",
                         description="For each controller and each actuator limit tau_max, the starts at "
                                     "rest on a grid that settle at q_d by t-final (the law's torque clipped "
                                     "to tau_max, as every closed loop of sipctl clips it): success rate and "
                                     "basin area against tau_max, one curve per controller (--plot).")
    u.add_argument("--controllers", nargs="+", metavar="NAME", default=list(STUDY_CONTROLLERS),
                   help="the controllers, each with its paper gains for k: ida-pbc pd fl state-feedback ... "
                        "and lqr (state feedback with sipctl.control.lqr's gains, Q = diag(1, 1, 0.1, 0.1), "
                        f"R = 1) (default {' '.join(STUDY_CONTROLLERS)})")
    budgets = [f"{v:g}" for v in TORQUE_BUDGETS]
    u.add_argument("--tau-max", nargs="+", metavar="N_M", default=budgets,
                   help=f"the actuator limits [N m], increasing; inf: no limit (default {' '.join(budgets)})")
    _physical(u, without=("tau_max",))
    u.add_argument("--grid", metavar="'N0 N1'", default="11 11", help="starts per axis (default 11 11)")
    y = kinds.add_parser("delay", allow_abbrev=False,
                         help="the delay margin of each controller: the largest sensor delay at which it "
                              "still settles (bisection)",
                         description="For each controller and start (at rest), the largest delay D of the "
                                     "sensor at which the sampled run (--control-rate) still settles at q_d "
                                     "by t-final, by bisection on [0, --d-max] to --resolution: the margin "
                                     "is the largest delay tried that settled, the smallest tried above it "
                                     "did not. Bisection assumes one boundary; --out keeps all tried.")
    z = kinds.add_parser("noise", allow_abbrev=False,
                         help="success rate and final error of each controller over N seeded noise draws",
                         description="For each controller, --n sampled runs (--control-rate) from --q0 "
                                     "behind a noisy sensor, seeded --seed, --seed + 1, ...: the share that "
                                     "settle at q_d by t-final, and the final error max |q(T) - q_d|.")
    for p in (y, z):
        p.add_argument("--controllers", nargs="+", metavar="NAME", default=list(STUDY_CONTROLLERS),
                       help="the controllers, each with its paper gains for k, lqr, and nmpc (its defaults, "
                            f"at --control-rate) (default {' '.join(STUDY_CONTROLLERS)})")
        p.add_argument("--control-rate", metavar="HZ", default="200",
                       help="the law is evaluated this many times a second, its torque held (default 200)")
        _physical(p)
        p.add_argument("--qd", metavar="'TH0 TH1'", help="the target q_d (default 0 0)")
        p.add_argument("--workers", metavar="N",
                       help="processes running the runs (default: every core this process may use)")
    y.add_argument("--q0", metavar="'TH0 TH1'", action="append",
                   help="a start at rest (repeat for more; default: Table I's three starts for k)")
    y.add_argument("--d-max", metavar="S", default="0.2", help="largest delay tried [s] (default 0.2)")
    y.add_argument("--resolution", metavar="S", default="0.001",
                   help="the bisection stops when the bracket is this narrow [s] (default 0.001)")
    _sensor_args(y, without=("delay",), title="the sensor besides its delay (default: ideal)")
    z.add_argument("--q0", metavar="'TH0 TH1'",
                   help="the start at rest (default: the left equilibrium, Fig. 5)")
    z.add_argument("--n", metavar="N", default="20", help="noise draws per controller (default 20)")
    _sensor_args(z, title="the sensor", defaults={"noise_std": "0.01 0.01"})
    r = kinds.add_parser("robustness", allow_abbrev=False,
                         help="Monte-Carlo over mismatched plants; the controller keeps its nominal model",
                         description="Monte-Carlo over mismatched plants; the controller keeps its nominal "
                                     "model. Each run ends with a cause: " + ", ".join(CAUSES[1:]) + " (the "
                                     "first that applies; README, What a result means).")
    _controller_args(r)
    r.add_argument("--spread", metavar="X", default="0.1",
                   help="relative spread: each of m, D, k, beta of each plant is its nominal value times "
                        "1 + X*u, u uniform on [-1, 1], drawn independently per parameter and plant from "
                        "--seed; l, g and the controller's model stay nominal (default 0.1)")
    r.add_argument("--n", metavar="N", default="200", help="plants (default 200)")
    r.add_argument("--seed", metavar="N", default="0",
                   help="seed of the random plants (default 0; the same seed gives the same plants)")
    r.add_argument("--q0", metavar="'TH0 TH1'", help="start (default: the left equilibrium of Fig. 5)")
    r.add_argument("--qd", metavar="'TH0 TH1'",
                   help="the target q_d (default 0 0; a plant that cannot be held there fails with the "
                        "cause 'no equilibrium at q_d')")
    u.add_argument("--qd", metavar="'TH0 TH1'", help="the target q_d (default 0 0)")
    for p in (b, u):
        p.add_argument("--th0-range", metavar="'A B'", default="-2*pi 2*pi",
                       help="theta0 range (default +-2 pi)")
        p.add_argument("--th1-range", metavar="'A B'", default="-6*pi 6*pi",
                       help="theta1 range (default +-6 pi)")
    for p in (b, r, u, y, z):
        p.add_argument("--settle-tol", "--tol", dest="settle_tol", metavar="RAD", default=str(SETTLE_TOL),
                       help="a run succeeds when it settles within this band of q_d by t-final: "
                            f"max |q - q_d| <= tol from some sample to the end (default {SETTLE_TOL:g})")
        p.add_argument("--t-final", metavar="S", default=f"{PAPER_HORIZON_S:g}",
                       help=f"horizon [s] (default {PAPER_HORIZON_S:g}: the paper's runs settle by 33 s)")
        p.add_argument("--dt", metavar="S", default="0.01", help="output sampling [s] (default 0.01)")
        p.add_argument("--rtol", metavar="X", default="1e-6", help="rtol = atol (default 1e-6)")
        p.add_argument("--resume", action="store_true",
                       help="continue the --out file of an interrupted sweep")
        p.add_argument("--force", action="store_true",
                       help="overwrite an --out file that holds unfinished work or other settings, and run "
                            "a --qd the SIP cannot be held at (both refused without it)")
        p.add_argument("--dask", metavar="ADDRESS",
                       help="run on this Dask scheduler (pip install 'sipctl[dask]')")
    g = kinds.add_parser("gains", allow_abbrev=False,
                         help="Fig. 3: stability over k x K_P from the linearisation, "
                              "with the exact boundary")
    _physical(g)
    g.add_argument("--k-range", metavar="'A B'", default="0.5 5", help="stiffness range (default 0.5 5)")
    g.add_argument("--kp-range", metavar="'A B'", default="0 40", help="K_P range (default 0 40)")
    g.add_argument("--grid", metavar="'NK NP'", default="60 60", help="points per axis (default 60 60)")
    _ida_pbc_gain_args(g, ("KB", "KV"))
    for p in (b, r, g, u, y, z):
        p.add_argument("--out", metavar="NPZ",
                       help="results and settings as NPZ (basin, robustness: saved as runs finish; the "
                            "format: README, Files)")
        p.add_argument("--plot", metavar="PNG", help="draw the result")
        p.add_argument("--json", action="store_true", help="print one JSON summary to stdout")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``sipctl`` (reads the catalogue and the runtime's defaults)."""
    from sipctl.settings import DEFAULTS

    parser = _Parser(prog="sipctl", allow_abbrev=False,
                     description="Soft inverted pendulum: simulate the paper's IDA-PBC, PD and FL "
                                 "controllers, analyse equilibria and stability, reproduce its figures, "
                                 "assess them under torque limits, sampling, delay and noise, and against "
                                 "the optimal swing-up. Numbers accept pi expressions (pi/4, -6*pi).")
    parser.add_argument("--version", action=_Version,
                        help="print the version of sipctl, of its generated code, CasADi and Python")
    _verbosity_args(parser, top=True)
    parser.set_defaults(verbosity=1)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True

    s = sub.add_parser("simulate", help="simulate one closed-loop run", allow_abbrev=False,
                       description="Simulate eq. (1) in closed loop. Precedence: defaults < --scenario "
                                   "< --config file < flags.")
    s.add_argument("--scenario", help="preset: table1-1..table1-6, fig5-ida, fig5-pd, fig5-fl")
    s.add_argument("--config", metavar="FILE.toml", help="TOML file with the same keys as the flags")
    s.add_argument("--controller", help=controller_help(nmpc=True))
    _model_arg(s, "--q0, --dq0, --qd then take one angle each (default for a member: scipy-radau, "
                  "--controller none)")
    _physical(s)
    g = s.add_argument_group("start and target")
    g.add_argument("--q0", metavar="'TH0 TH1'", help="start configuration [rad], e.g. --q0 pi/4 -pi/4")
    g.add_argument("--dq0", metavar="'DTH0 DTH1'", help="start velocity [rad/s] (default 0 0)")
    g.add_argument("--qd", metavar="'TH0 TH1'",
                   help="target q_d [rad] (default 0 0); one the SIP cannot be held at (k H q_d + G(q_d) not "
                        "along A) is refused, naming a nearby one")
    g.add_argument("--force", action="store_true", default=None,
                   help="run a target that cannot be held all the same")
    g = s.add_argument_group(GAINS_GROUP)
    _gain_args(g)
    g = s.add_argument_group("horizon and settling")
    g.add_argument("--t-final", metavar="S|auto",
                   help=f"horizon [s], or 'auto': until the run has settled and held (--hold), at most "
                        f"--t-cap; default a --scenario's horizon ({PAPER_HORIZON_S:g} s for the paper's "
                        f"presets), else {DEFAULTS['t_final']}")
    g.add_argument("--settle-tol", metavar="RAD",
                   help="settling band: the settling time is the first sample from which max |q - q_d| <= "
                        f"this to the end (default {DEFAULTS['settle_tol']:g})")
    g.add_argument("--hold", metavar="S",
                   help=f"--t-final auto: stay settled this long (default {DEFAULTS['hold']:g})")
    g.add_argument("--t-cap", metavar="S",
                   help=f"--t-final auto: stop here at the latest (default {DEFAULTS['t_cap']:g})")
    _early_stop_arg(g, "--t-final auto: wait for the hold even where the run is certified to stay settled "
                       "(IDA-PBC's H_d < c; README, Exact early stops)")
    g.add_argument("--control-rate", metavar="HZ",
                   help="a discrete controller: the law is evaluated this many times a second and its torque "
                        "held in between (zero-order hold); default: continuous")
    _sensor_args(s)
    _nmpc_args(s)
    g = s.add_argument_group("integration")
    g.add_argument("--dt", metavar="S", help=f"output sampling [s] (default {DEFAULTS['dt']:g})")
    g.add_argument("--rtol", metavar="X", help=f"relative tolerance (default {DEFAULTS['rtol']:g})")
    g.add_argument("--atol", metavar="X", help=f"absolute tolerance (default {DEFAULTS['atol']:g})")
    g.add_argument("--integrator", help=integrator_help())
    g.add_argument("--h", metavar="S",
                   help="step [s] of the fixed-step integrators (default 1e-4, at most --dt; radau-fixed "
                        "fails a step whose Newton iteration misses rtol/atol); refused with the adaptive "
                        "ones")
    g = s.add_argument_group("outputs")
    g.add_argument("--out", metavar="FILE",
                   help="trajectory .csv or .npz, and its settings beside it: traj.csv -> traj.params.json "
                        "(the format: README, Files)")
    g.add_argument("--plot", metavar="PNG", help="theta0, theta1, tau against time (Fig. 4a)")
    g.add_argument("--shape", metavar="PNG", help="the backbone over time (Fig. 4d)")
    g.add_argument("--animate", metavar="GIF|MP4",
                   help="animated backbone, paced by motion (the start transient in slow motion): "
                        ".gif, or .mp4 (needs ffmpeg)")
    g.add_argument("--size", metavar="PX",
                   help=f"width of the --animate frames [px], 160 to 3840 (default {ANIMATION_WIDTH_PX}: the "
                        "paper's runs "
                        "are 800 x 707, the height of a 1280 x 720 slide); text and lines scale with it")
    g.add_argument("--json", action="store_true", help="print one JSON object to stdout")

    a = sub.add_parser("assess", allow_abbrev=False,
                       help="IDA-PBC, PD, FL and LQR side by side under ideal and realistic conditions, with "
                            "the torque-budget and delay-margin figures, into report.md",
                       description=("Run the paper's three controllers (its gains for k) and an LQR "
                                    "design from Table I's three starts, under the paper's ideal "
                                    "conditions and under a realistic set (default: a 20 N m actuator, the "
                                    "law at 200 Hz, a sensor 5 ms late with 0.01 rad of noise on the "
                                    "angles): settles, settling time, RMSE, abs(int tau dt), int tau^2 dt, "
                                    "peak torque, time saturated, and the sipctl simulate command of each "
                                    "run; then the torque budget (sweep budget) and the delay margin "
                                    "(sweep delay) as figures."))
    a.add_argument("--out", metavar="DIR", default="assessment",
                   help="folder for report.md, assess.json, budget.png, delay.png (default assessment)")
    a.add_argument("--k", metavar="X", default="1", help="stiffness [N m/rad] (default 1: Table I tests 1-3)")
    from sipctl.paper.assessment import REALISTIC  # the one statement of the realistic set

    real = {k: " ".join(f"{v:g}" for v in x) if isinstance(x, tuple) else f"{x:g}"
            for k, x in REALISTIC.settings().items()}
    g = a.add_argument_group("the realistic set")
    g.add_argument("--tau-max", metavar="N_M", default=real["tau_max"],
                   help=f"actuator limit [N m] (default {real['tau_max']})")
    g.add_argument("--control-rate", metavar="HZ", default=real["control_rate"],
                   help=f"the law's rate [Hz] (default {real['control_rate']})")
    g.add_argument("--delay", metavar="S", default=real["delay"],
                   help=f"sensor delay [s] (default {real['delay']})")
    g.add_argument("--noise-std", metavar="'S0 S1'", default=real["noise_std"],
                   help=f"noise on theta0 theta1 [rad] (default {real['noise_std']})")
    g.add_argument("--seed", metavar="N", default=real["seed"],
                   help=f"seed of the noise (default {real['seed']})")
    g.add_argument("--quantize", metavar="RAD", help="angles quantised to this (default: not)")
    a.add_argument("--t-final", metavar="S", default=f"{PAPER_HORIZON_S:g}",
                   help=f"horizon of every run [s] (default {PAPER_HORIZON_S:g})")
    a.add_argument("--controllers", nargs="+", metavar="NAME", default=list(STUDY_CONTROLLERS),
                   help=f"the controllers side by side, each with its paper gains for --k (default "
                        f"{' '.join(STUDY_CONTROLLERS)}); also a law of one's own, FILE.py:NAME or "
                        "module:NAME, with its defaults")
    a.add_argument("--budget-grid", metavar="'N0 N1'", default="7 7",
                   help="starts per axis of the torque budget (default 7 7)")
    a.add_argument("--no-studies", action="store_true",
                   help="the table only: no torque budget, no delay margin (a minute instead of several)")
    _workers_arg(a)
    a.add_argument("--json", action="store_true", help="print the assessment as one JSON object")

    o = sub.add_parser("optimal", allow_abbrev=False,
                       help="the open-loop optimal swing-up (minimum int tau^2 dt), the yardstick of the "
                            "controllers",
                       description=("The torque that brings the SIP from its start to q_d at rest in exactly "
                                    "--t-final seconds with the least int tau^2 dt (or int |tau| dt, or in "
                                    "the least time for --tau-max), held constant on each of --intervals "
                                    "intervals: Radau IIA collocation on the generated dynamics (IPOPT), "
                                    "polished by multiple shooting (CVODES), then verified: the held torques "
                                    "applied open loop on the generated adaptive integrator must end within "
                                    "1e-3 of q_d at rest; and the mesh check: the cost on twice the "
                                    "intervals."))
    o.add_argument("--scenario", help="the start of a preset (sipctl scenarios), e.g. table1-2")
    o.add_argument("--q0", metavar="'TH0 TH1'",
                   help="start configuration [rad] (or q_sv; default pi/4 -pi/4, as simulate's)")
    o.add_argument("--dq0", metavar="'W0 W1'", help="start rates [rad/s] (default 0 0)")
    o.add_argument("--qd", metavar="'TH0 TH1'", help="target [rad] (default 0 0; one that cannot be held "
                                                      "at rest is refused)")
    o.add_argument("--t-final", metavar="S", default="10",
                   help="the horizon T [s] (default 10); with --objective time, the first guess of T, at "
                        "most 10 times it")
    _physical(o)
    o.add_argument("--intervals", metavar="N", default="50",
                   help="intervals of held torque, at least 4 (4 end conditions; default 50)")
    o.add_argument("--objective", choices=("effort", "l1", "time"), default="effort",
                   help="effort: int tau^2 dt (default); l1: int |tau| dt; time: the least T (needs "
                        "--tau-max)")
    o.add_argument("--warm", metavar="START", default=["line"], nargs="+",
                   help=f"initial guess: a straight line at rest (line, the default) or a controller's run "
                        f"({', '.join(STUDY_CONTROLLERS)}, or a law of one's own: FILE.py:NAME or "
                        "module:NAME); several: the collocation from each, the best kept (the problem is not "
                        "convex)")
    o.add_argument("--q-max", metavar="'A B'",
                   help="bounds on |theta0|, |theta1| [rad] (default: the quadrature's inner box, 5 pi, "
                        "10 pi)")
    o.add_argument("--no-refine", action="store_true", help="skip the mesh check on 2 N intervals")
    o.add_argument("--no-shooting", action="store_true",
                   help="collocation only (faster; its held torques may not verify open loop)")
    o.add_argument("--substeps", metavar="M", default="1",
                   help="Radau IIA steps per interval of held torque in the collocation (default 1; 4 brings "
                        "the collocation's cost within about 1e-4 of the shooting's)")
    o.add_argument("--out", metavar="FILE", help="t, theta0, theta1, dtheta0, dtheta1, tau as .csv or .npz "
                                                  "(tau held on [t_k, t_k+1)), and FILE's .params.json")
    o.add_argument("--plot", metavar="PNG",
                   help="the optimum beside IDA-PBC, PD, FL and LQR from the same start")
    o.add_argument("--json", action="store_true", help="print one JSON object")

    y = sub.add_parser("yardstick", allow_abbrev=False,
                       help="the optimum beside every controller over Table I's starts and actuator limits, "
                            "and the Pareto front, into yardstick.md",
                       description=("For Table I's three starts (of --k; Fig. 5 starts at q_sv) and each "
                                    "actuator limit of --tau-grid, the least int tau^2 dt that brings the "
                                    "SIP to q_d at rest in --t-final (sipctl optimal's collocation with "
                                    "--substeps steps per interval, and its mesh check on twice the "
                                    "intervals), beside what IDA-PBC, PD, FL, LQR and NMPC spend over the "
                                    "same horizon under the same limit where they have settled by then, "
                                    "and the ratio; and the "
                                    "Pareto front: the optimal effort against the horizon for a few limits, "
                                    "from [pi/4, -pi/4]. Several minutes: the optima run in --workers "
                                    "processes."))
    y.add_argument("--out", metavar="DIR", default="yardstick",
                   help="folder for yardstick.md, yardstick.json, pareto.png (default yardstick)")
    from sipctl.ocp import yardstick as ys

    def words(values) -> str:
        return " ".join("none" if v is None else f"{v:g}" for v in values)

    y.add_argument("--k", metavar="X", default="1", help="stiffness [N m/rad] (default 1)")
    y.add_argument("--t-final", metavar="S", default=f"{ys.T_FINAL:g}",
                   help=f"the horizon T of the table [s] (default {ys.T_FINAL:g})")
    y.add_argument("--tau-grid", metavar="'X ...'", default=words(ys.TAU_GRID),
                   help=f"actuator limits [N m] of the table, none for no limit (default "
                        f"{words(ys.TAU_GRID)})")
    y.add_argument("--controllers", nargs="+", metavar="NAME", default=list(ys.CONTROLLERS),
                   help=f"beside the optimum (default {' '.join(ys.CONTROLLERS)}); also a law of one's own, "
                        "FILE.py:NAME or module:NAME")
    y.add_argument("--intervals", metavar="N", default=str(ys.INTERVALS),
                   help=f"intervals of held torque (default {ys.INTERVALS})")
    y.add_argument("--substeps", metavar="M", default=str(ys.SUBSTEPS),
                   help=f"Radau IIA steps per interval (default {ys.SUBSTEPS})")
    y.add_argument("--pareto-horizons", metavar="'S ...'", default=words(ys.PARETO_HORIZONS),
                   help=f"horizons of the Pareto front [s] (default {words(ys.PARETO_HORIZONS)})")
    y.add_argument("--pareto-tau", metavar="'X ...'", default=words(ys.PARETO_TAU),
                   help=f"its limits [N m] (default {words(ys.PARETO_TAU)})")
    y.add_argument("--no-pareto", action="store_true", help="the table only")
    _workers_arg(y)
    y.add_argument("--json", action="store_true", help="print the result as one JSON object")

    m = sub.add_parser(
        "compare", allow_abbrev=False, formatter_class=argparse.RawDescriptionHelpFormatter,
        help="several runs or controllers side by side: overlaid trajectories, torque and figures of merit",
        description=(
            "Compare runs as Fig. 5 compares PD, FL and IDA-PBC: a table of their figures of merit\n"
            "(settling time, RMSE of theta0 and theta1, |int tau dt|, int tau^2 dt, peak |tau|) on stdout,\n"
            "and with --plot their theta0, theta1 and tau overlaid, the first 0.2 s beside the whole\n"
            "runs.\n\n"
            "Each RUN is\n"
            "  a run file: run.csv or run.npz, run.params.json beside it (sipctl simulate --out), or\n"
            "  SCENARIO: a preset of sipctl scenarios (fig5-pd), run to its horizon (or --t-final), or\n"
            "  SCENARIO:CONTROLLER: that preset's plant, start and horizon under another controller with\n"
            "    its paper gains (table1-2:pd, table1-2:fl, table1-2:my_laws.py:sat_pd).\n\n"
            "examples:\n"
            "  sipctl compare fig5-ida fig5-pd fig5-fl --plot fig5-compared.png   # Fig. 5's three\n"
            "  sipctl compare table1-2 table1-2:pd table1-2:fl --json\n"
            "  sipctl simulate --scenario table1-1 --out a.npz && sipctl compare a.npz table1-1:pd"))
    m.add_argument("runs", nargs="+", metavar="RUN", help="a run file (.csv, .npz) or SCENARIO[:CONTROLLER]")
    m.add_argument("--t-final", metavar="S|auto",
                   help=f"horizon of the SCENARIO runs [s] (default their preset's, {PAPER_HORIZON_S:g} s); "
                        "run files keep their own")
    m.add_argument("--plot", metavar="PNG", help="the runs overlaid, with the table (Fig. 5 style)")
    m.add_argument("--json", action="store_true", help="print one JSON object: every run's figures of merit")

    c = sub.add_parser("scenarios", help="list the paper's presets", allow_abbrev=False)
    c.add_argument("--json", action="store_true",
                   help="print one JSON object to stdout: every preset with its start (q_sv solved) and "
                        "gains")

    e = sub.add_parser("equilibria", help="equilibria of eq. (2) and their stability (Fig. 2)",
                       allow_abbrev=False)
    _physical(e)
    e.add_argument("--tau", metavar="NM", default="0", help="torque [N m] (default 0)")
    e.add_argument("--box", metavar="'TH0MAX TH1MAX'",
                   help="search box (default 4*pi 8*pi; for --model, one bound per angle: 4*pi for one, "
                        "4*pi 8*pi 4*pi for three)")
    _model_arg(e, "its equilibria from its generated sip_static")
    e.add_argument("--plot", metavar="PNG",
                   help="draw Fig. 2: (a) over tau at this k, (b) over k at this tau")
    e.add_argument("--json", action="store_true",
                   help="print one JSON object to stdout: each equilibrium with its stability, the box, the "
                        "start grid and the parameters")

    t = sub.add_parser("stability", help="open-loop threshold (3) and the closed-loop K_P bound (Fig. 3)",
                       allow_abbrev=False)
    _physical(t)
    _ida_pbc_gain_args(t, ("KB", "KV"))
    t.add_argument("--KP", metavar="X", help="also check this K_P")
    _model_arg(t, "its open-loop threshold k/(m g l) (the analogue of (3)), its IDA-PBC's exact boundary "
                  "at q_d = 0 and, with --KP, the eigenvalues of its linearised closed loop")
    t.add_argument("--plot", metavar="PNG", help="draw Fig. 3 at this K_B")
    t.add_argument("--json", action="store_true",
                   help="print one JSON object to stdout: thresholds, the K_P bound and, with --KP, the "
                        "eigenvalues of (23)")

    r = sub.add_parser("reproduce", help="run Table I and Fig. 5, draw Figs. 2-5, write report.md with the "
                                         "Sec. IV-C study", allow_abbrev=False,
                       description="Run Table I and Fig. 5 to the horizon, draw Figs. 2-5, and write "
                                   "report.md: whether and when each run settled, RMSE and cost beside the "
                                   "paper's, and the Sec. IV-C study (horizon study and the tests of why the "
                                   "paper's numbers differ, sipctl.paper.comparison).")
    r.add_argument("--out", metavar="DIR", default="results", help="output folder (default results)")
    r.add_argument("--t-final", metavar="S", default=f"{PAPER_HORIZON_S:g}",
                   help=f"horizon [s] (default {PAPER_HORIZON_S:g}: every run of the paper settles by then)")
    r.add_argument("--dt", metavar="S", default="0.01", help="sampling [s] (default 0.01)")
    r.add_argument("--rtol", metavar="X", default=str(DEFAULTS["rtol"]),
                   help=f"rtol = atol (default {DEFAULTS['rtol']:g})")
    r.add_argument("--integrator", default=DEFAULT, help=f"as for simulate: {', '.join(INTEGRATORS)}")
    r.add_argument("--study", choices=("standard", "full", "none"), default="standard",
                   help="the Sec. IV-C study in the report (horizons 10-60 s, and the tests of why the "
                        "paper's numbers differ; sipctl.paper.comparison): standard (default, about 10 s), "
                        "full (adds SciPy's RK45, Radau IIA at h = 1e-3 and Euler at h = 1e-4; about 30 s "
                        "more) or none")
    r.add_argument("--yardstick", action="store_true",
                   help="add the optimum beside the controllers (sipctl yardstick at its defaults, on every "
                        "core: several minutes) as the report's last section, with pareto.png")
    _sweep_parser(sub)
    x = sub.add_parser("export", help="a controller as a standalone C99 library (tested, timed, documented)",
                       allow_abbrev=False,
                       description="Write the control law of generated/ (or a sipctl.Law of one's "
                                   "own) as a self-contained C99 "
                                   "package into DIR: sip_<c>.c/.h (no heap, re-entrant, libm only), "
                                   "reference vectors from the paper's runs, test_<c>.c, bench_<c>.c, a "
                                   "Makefile and a README. The package is built and tested before it is "
                                   "moved into place (when a C compiler and make are present).")
    x.add_argument("--controller", required=True,
                   help=", ".join(f"{c.label} ({_equation(c.equation)})"
                                  for c in catalogue().controllers.values() if c.builtin and c.gains)
                   + "; or a law of one's own, FILE.py:NAME or module:NAME (a sipctl.Law with defaults, "
                     "its vectors from the law itself)"),
    x.add_argument("--out", required=True, metavar="DIR",
                   help="the package folder (must not exist, or be empty)")
    x.add_argument("--force", action="store_true", help="replace DIR if it holds a previous export")
    x.add_argument("--precision", default="double", help="double (default) or float (for MCUs without a "
                                                          "double FPU; the loss is measured and reported)")
    x.add_argument("--with-model", action="store_true",
                   help="also the forward dynamics (double) and closed_loop_<c>.c: the law at 1 kHz with "
                        "zero-order hold on the plant, for hardware-in-the-loop tests")
    x.add_argument("--json", action="store_true", help="print one JSON summary to stdout")
    for command in all_subparsers(parser):
        _verbosity_args(command, top=False)
    return parser


def all_subparsers(parser: argparse.ArgumentParser) -> list[argparse.ArgumentParser]:
    """Every parser below ``parser`` that runs a command (the leaves: ``sweep basin``, ...)."""
    out = []
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for child in dict.fromkeys(action.choices.values()):
                below = all_subparsers(child)
                out += below or [child]
    return out


def options_of(parser: argparse.ArgumentParser) -> dict[str, str]:
    """Python setting -> its option in ``parser`` (``t_final`` -> ``--t-final``; the sweeps'
    ``dt_out`` -> ``--dt``), for :func:`sipctl.cli.text.in_cli_terms`."""
    out: dict[str, str] = {}
    for action in parser._actions:
        longs = [o for o in action.option_strings if o.startswith("--")]
        if longs and action.dest not in out:
            out[action.dest] = longs[0]
    for alias, dest in (("dt_out", "dt"), ("tol", "settle_tol")):
        if dest in out and alias not in out:
            out[alias] = out[dest]
    return out
