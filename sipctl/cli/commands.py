"""The ``sipctl`` command line: parse, call one library function, write or print.

Exit codes: 0 success; 2 bad input or environment (one line on stderr, no traceback); 3 a
simulation that diverged or whose integrator failed (what was computed is still written);
130 interrupted (Ctrl-C; a sweep says what it saved and how to resume); 1 only for an
unexpected internal error, a bug (set ``SIPCTL_DEBUG=1`` for the traceback).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import sys
import warnings
from collections.abc import Sequence

from sipctl.cli import progress
from sipctl.metrics import PAPER_HORIZON_S, SETTLE_TOL
from sipctl.params import ParameterError

EXIT_OK, EXIT_INTERNAL, EXIT_USAGE, EXIT_SIMULATION, EXIT_INTERRUPTED = 0, 1, 2, 3, 130
PAIR_OPTIONS = {"--q0", "--dq0", "--qd", "--box", "--grid", "--th0-range", "--th1-range", "--k-range",
                "--kp-range"}
MULTI_OPTIONS = {**dict.fromkeys(PAIR_OPTIONS, 2), "--K": 4}  # options that take several values
VALUE_OPTIONS = {"--m", "--l", "--D", "--g", "--beta", "--k", "--tau", "--KB", "--KP", "--KV", "--pd-kp",
                 "--pd-kd", "--fl-kp", "--fl-kd", "--t-final", "--dt", "--rtol", "--atol", "--tol",
                 "--settle-tol", "--hold", "--t-cap", "--tau-ff", "--control-rate", "--h"}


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


def join_values(argv: Sequence[str]) -> list[str]:
    """Let values start with ``-``: ``--q0 pi/4 -pi/4`` becomes ``--q0=pi/4 -pi/4`` (``--K``
    takes four values) and ``--KP -1`` becomes ``--KP=-1``, so argparse does not read
    ``-pi/4`` as an option."""
    out: list[str] = []
    i = 0
    while i < len(argv):
        tok = argv[i]
        if tok == "--":
            out += argv[i:]
            break
        if tok in MULTI_OPTIONS:
            count = MULTI_OPTIONS[tok]
            vals = []
            for nxt in argv[i + 1:i + 1 + count]:
                if nxt.startswith("--"):
                    break
                vals.append(nxt)
            if vals:  # too few values: the resolver says how many it needs
                out.append(f"{tok}={' '.join(vals)}")
                i += 1 + len(vals)
                continue
        elif tok in VALUE_OPTIONS and i + 1 < len(argv) and argv[i + 1].startswith("-") \
                and not argv[i + 1].startswith("--"):
            out.append(f"{tok}={argv[i + 1]}")
            i += 2
            continue
        out.append(tok)
        i += 1
    return out


PHYSICAL_HELP = (("m", "tip mass [kg] (default 1)"), ("l", "length [m] (default 1)"),
                 ("D", "diameter [m] (default 0.1)"), ("g", "gravity [m/s^2] (default 9.81)"),
                 ("beta", "damping, the beta H qdot of eq. (1) (default 0.1)"),
                 ("k", "stiffness, the k H q of eq. (1) (default 1; Table I also uses 2)"))
GAIN_HELP = (("--KB", "IDA-PBC K_B (> 0; default 10)"),
             ("--KP", "IDA-PBC K_P (default 25, or 1 if k >= 2: Table I)"),
             ("--KV", "IDA-PBC K_V (default 1, or 0.1 if k >= 2: Table I)"),
             ("--pd-kp", "PD K_P (default 3, Sec. IV-B-1)"), ("--pd-kd", "PD K_D (default 0.01)"),
             ("--fl-kp", "FL phi_P (default 1, Sec. IV-B-2)"), ("--fl-kd", "FL phi_D (default 1)"))
CONTROLLER_HELP = ("ida-pbc (eq. (21), default), pd, fl (Sec. IV-B), state-feedback (--K, --tau-ff) or none "
                   "(tau = 0)")


def _physical(p: argparse.ArgumentParser, k_default: str | None = None) -> None:
    g = p.add_argument_group("physical parameters (defaults: the paper's, m=1 l=1 D=0.1 g=9.81 beta=0.1 k=1)")
    for name, help_ in PHYSICAL_HELP:
        g.add_argument(f"--{name}", metavar="X", help=help_, default=k_default if name == "k" else None)


def _controller_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--controller", help=CONTROLLER_HELP)
    _physical(p)
    g = p.add_argument_group("gains (defaults: the paper's; each applies to its controller only)")
    for flag, help_ in GAIN_HELP:
        g.add_argument(flag, metavar="X", help=help_)
    _state_feedback_args(g)


def _state_feedback_args(g) -> None:
    g.add_argument("--K", metavar="'K0 K1 K2 K3'",
                   help="state-feedback gain: tau = tau_ff - K (x - x_d), x = [theta0, theta1, dtheta0, "
                        "dtheta1], x_d = [q_d, 0, 0] (e.g. from sipctl.control.lqr)")
    g.add_argument("--tau-ff", metavar="NM", help="state-feedback feed-forward torque [N m] (default 0)")


def _sweep_parser(sub) -> None:
    w = sub.add_parser("sweep", help="thousands of runs: basin of attraction, Fig. 3 gain map, robustness",
                       allow_abbrev=False)
    kinds = w.add_subparsers(dest="sweep", metavar="SWEEP", parser_class=_Parser)
    kinds.required = True
    b = kinds.add_parser("basin", allow_abbrev=False,
                         help="which starts (at rest) reach q_d by t-final, how fast, with what torque")
    _controller_args(b)
    b.add_argument("--grid", metavar="'N0 N1'", default="100 100", help="starts per axis (default 100 100)")
    b.add_argument("--th0-range", metavar="'A B'", default="-2*pi 2*pi", help="theta0 range (default +-2 pi)")
    b.add_argument("--th1-range", metavar="'A B'", default="-6*pi 6*pi", help="theta1 range (default +-6 pi)")
    r = kinds.add_parser("robustness", allow_abbrev=False,
                         help="Monte-Carlo over mismatched plants; the controller keeps its nominal model")
    _controller_args(r)
    r.add_argument("--spread", metavar="X", default="0.1",
                   help="relative spread of m, D, k, beta (default 0.1)")
    r.add_argument("--n", metavar="N", default="200", help="plants (default 200)")
    r.add_argument("--seed", metavar="N", default="0",
                   help="seed of the random plants (default 0; the same seed gives the same plants)")
    r.add_argument("--q0", metavar="'TH0 TH1'", help="start (default: the left equilibrium of Fig. 5)")
    for p in (b, r):
        p.add_argument("--settle-tol", "--tol", dest="settle_tol", metavar="RAD", default=str(SETTLE_TOL),
                       help="a run succeeds when it settles within this band of q_d by t-final: "
                            f"max |q - q_d| <= tol from some sample to the end (default {SETTLE_TOL:g})")
        p.add_argument("--t-final", metavar="S", default=f"{PAPER_HORIZON_S:g}",
                       help=f"horizon [s] (default {PAPER_HORIZON_S:g}: the paper's runs settle by 33 s)")
        p.add_argument("--dt", metavar="S", default="0.01", help="output sampling [s] (default 0.01)")
        p.add_argument("--rtol", metavar="X", default="1e-6", help="rtol = atol (default 1e-6)")
        p.add_argument("--resume", action="store_true",
                       help="continue the --out file of an interrupted sweep")
        p.add_argument("--dask", metavar="ADDRESS",
                       help="run on this Dask scheduler (pip install 'sipctl[dask]')")
    g = kinds.add_parser("gains", allow_abbrev=False,
                         help="Fig. 3: stability over k x K_P from the linearisation, "
                              "with the exact boundary")
    _physical(g)
    g.add_argument("--k-range", metavar="'A B'", default="0.5 5", help="stiffness range (default 0.5 5)")
    g.add_argument("--kp-range", metavar="'A B'", default="0 40", help="K_P range (default 0 40)")
    g.add_argument("--grid", metavar="'NK NP'", default="60 60", help="points per axis (default 60 60)")
    g.add_argument("--KB", metavar="X", default="10", help="K_B (default 10)")
    g.add_argument("--KV", metavar="X", default="1", help="K_V (default 1)")
    for p in (b, r, g):
        p.add_argument("--out", metavar="NPZ",
                       help="results and settings as NPZ (basin, robustness: saved as runs finish; the "
                            "format: README, Files)")
        p.add_argument("--plot", metavar="PNG", help="draw the result")
        p.add_argument("--json", action="store_true", help="print one JSON summary to stdout")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``sipctl`` (imports the runtime for its defaults)."""
    from sipctl.settings import DEFAULTS

    parser = _Parser(prog="sipctl", allow_abbrev=False,
                     description="Soft inverted pendulum: simulate the paper's IDA-PBC, PD and FL "
                                 "controllers, analyse equilibria and stability, reproduce its figures. "
                                 "Numbers accept pi expressions (pi/4, -6*pi).")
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
    s.add_argument("--controller", help=CONTROLLER_HELP)
    _physical(s)
    g = s.add_argument_group("start and target")
    g.add_argument("--q0", metavar="'TH0 TH1'", help="start configuration [rad], e.g. --q0 pi/4 -pi/4")
    g.add_argument("--dq0", metavar="'DTH0 DTH1'", help="start velocity [rad/s] (default 0 0)")
    g.add_argument("--qd", metavar="'TH0 TH1'", help="target q_d [rad] (default 0 0)")
    g = s.add_argument_group("gains (defaults: the paper's; IDA-PBC per Table I: "
                             "10 25 1, or 10 1 0.1 if k >= 2)")
    for flag, help_ in GAIN_HELP:
        g.add_argument(flag, metavar="X", help=help_)
    _state_feedback_args(g)
    g = s.add_argument_group("horizon and settling")
    g.add_argument("--t-final", metavar="S|auto",
                   help=f"horizon [s] (default {DEFAULTS['t_final']:g}); 'auto': until the run has settled "
                        "and held (--hold), at most --t-cap")
    g.add_argument("--settle-tol", metavar="RAD",
                   help="settling band: the settling time is the first sample from which max |q - q_d| <= "
                        f"this to the end (default {DEFAULTS['settle_tol']:g})")
    g.add_argument("--hold", metavar="S",
                   help=f"--t-final auto: stay settled this long (default {DEFAULTS['hold']:g})")
    g.add_argument("--t-cap", metavar="S",
                   help=f"--t-final auto: stop here at the latest (default {DEFAULTS['t_cap']:g})")
    g.add_argument("--control-rate", metavar="HZ",
                   help="a discrete controller: the law is evaluated this many times a second and its torque "
                        "held in between (zero-order hold); default: continuous")
    g = s.add_argument_group("integration")
    g.add_argument("--dt", metavar="S", help=f"output sampling [s] (default {DEFAULTS['dt']:g})")
    g.add_argument("--rtol", metavar="X", help=f"relative tolerance (default {DEFAULTS['rtol']:g})")
    g.add_argument("--atol", metavar="X", help=f"absolute tolerance (default {DEFAULTS['atol']:g})")
    g.add_argument("--integrator",
                   help="radau (default), radau-fixed, rk4, scipy-radau, scipy-bdf, scipy-lsoda")
    g.add_argument("--h", metavar="S",
                   help="step [s] of radau-fixed and rk4 (default 1e-4, at most --dt; radau-fixed fails a "
                        "step whose Newton iteration misses rtol/atol); refused with the adaptive ones")
    g = s.add_argument_group("outputs")
    g.add_argument("--out", metavar="FILE",
                   help="trajectory .csv or .npz, and its settings beside it: traj.csv -> traj.params.json "
                        "(the format: README, Files)")
    g.add_argument("--plot", metavar="PNG", help="theta0, theta1, tau against time (Fig. 4a)")
    g.add_argument("--shape", metavar="PNG", help="the backbone over time (Fig. 4d)")
    g.add_argument("--animate", metavar="GIF|MP4",
                   help="animated backbone, paced by motion (the start transient in slow motion): "
                        ".gif, or .mp4 (needs ffmpeg)")
    g.add_argument("--json", action="store_true", help="print one JSON object to stdout")

    c = sub.add_parser("scenarios", help="list the paper's presets", allow_abbrev=False)
    c.add_argument("--json", action="store_true",
                   help="print one JSON object to stdout: every preset with its start (q_sv solved) and "
                        "gains")

    e = sub.add_parser("equilibria", help="equilibria of eq. (2) and their stability (Fig. 2)",
                       allow_abbrev=False)
    _physical(e)
    e.add_argument("--tau", metavar="NM", default="0", help="torque [N m] (default 0)")
    e.add_argument("--box", metavar="'TH0MAX TH1MAX'", help="search box (default 4*pi 8*pi)")
    e.add_argument("--plot", metavar="PNG",
                   help="draw Fig. 2: (a) over tau at this k, (b) over k at this tau")
    e.add_argument("--json", action="store_true",
                   help="print one JSON object to stdout: each equilibrium with its stability, the box, the "
                        "start grid and the parameters")

    t = sub.add_parser("stability", help="open-loop threshold (3) and the closed-loop K_P bound (Fig. 3)",
                       allow_abbrev=False)
    _physical(t)
    t.add_argument("--KB", metavar="X", default="10", help="IDA-PBC K_B (default 10)")
    t.add_argument("--KP", metavar="X", help="also check this K_P")
    t.add_argument("--KV", metavar="X", default="1", help="IDA-PBC K_V (default 1)")
    t.add_argument("--plot", metavar="PNG", help="draw Fig. 3 at this K_B")
    t.add_argument("--json", action="store_true",
                   help="print one JSON object to stdout: thresholds, the K_P bound and, with --KP, the "
                        "eigenvalues of (23)")

    r = sub.add_parser("reproduce", help="run Table I and Fig. 5, draw Figs. 2-5, write report.md with the "
                                         "Sec. IV-C study", allow_abbrev=False,
                       description="Run Table I and Fig. 5 to the horizon, draw Figs. 2-5, and write "
                                   "report.md: whether and when each run settled, RMSE and cost beside the "
                                   "paper's, and the Sec. IV-C study (horizon study and the tests of why the "
                                   "paper's numbers differ, sipctl.comparison).")
    r.add_argument("--out", metavar="DIR", default="results", help="output folder (default results)")
    r.add_argument("--t-final", metavar="S", default=f"{PAPER_HORIZON_S:g}",
                   help=f"horizon [s] (default {PAPER_HORIZON_S:g}: every run of the paper settles by then)")
    r.add_argument("--dt", metavar="S", default="0.01", help="sampling [s] (default 0.01)")
    r.add_argument("--rtol", metavar="X", default=str(DEFAULTS["rtol"]),
                   help=f"rtol = atol (default {DEFAULTS['rtol']:g})")
    r.add_argument("--integrator", default="radau",
                   help="radau (default), radau-fixed, rk4, scipy-radau, scipy-bdf or scipy-lsoda "
                        "(as for simulate)")
    r.add_argument("--study", choices=("standard", "full", "none"), default="standard",
                   help="the Sec. IV-C study in the report (horizons 10-60 s, and the tests of why the "
                        "paper's numbers differ; sipctl.comparison): standard (default, about 10 s), full "
                        "(adds SciPy's RK45, Radau IIA at h = 1e-3 and Euler at h = 1e-4; about 30 s more) "
                        "or none")
    _sweep_parser(sub)
    x = sub.add_parser("export", help="a controller as a standalone C99 library (tested, timed, documented)",
                       allow_abbrev=False,
                       description="Write the control law of generated/ as a self-contained C99 "
                                   "package into DIR: sip_<c>.c/.h (no heap, re-entrant, libm only), "
                                   "reference vectors from the paper's runs, test_<c>.c, bench_<c>.c, a "
                                   "Makefile and a README. The package is built and tested before it is "
                                   "moved into place (when a C compiler and make are present).")
    x.add_argument("--controller", required=True,
                   help="ida-pbc (eq. (21)), pd, fl (Sec. IV-B) or state-feedback "
                        "(tau = tau_ff - K (x - x_d))")
    x.add_argument("--out", required=True, metavar="DIR",
                   help="the package folder (must not exist, or be empty)")
    x.add_argument("--force", action="store_true", help="replace DIR if it holds a previous export")
    x.add_argument("--precision", default="double", help="double (default) or float (for MCUs without a "
                                                          "double FPU; the loss is measured and reported)")
    x.add_argument("--with-model", action="store_true",
                   help="also the forward dynamics (double) and closed_loop_<c>.c: the law at 1 kHz with "
                        "zero-order hold on the plant, for hardware-in-the-loop tests")
    x.add_argument("--json", action="store_true", help="print one JSON summary to stdout")
    for command in _all_subparsers(parser):
        _verbosity_args(command, top=False)
    return parser


def _all_subparsers(parser: argparse.ArgumentParser) -> list[argparse.ArgumentParser]:
    """Every parser below ``parser`` that runs a command (the leaves: ``sweep basin``, ...)."""
    out = []
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for child in dict.fromkeys(action.choices.values()):
                below = _all_subparsers(child)
                out += below or [child]
    return out


def _print_json(obj) -> None:
    sys.stdout.write(json.dumps(obj, indent=2, allow_nan=False) + "\n")


class _Stdout:
    """``sys.stdout`` whose write errors (``> /dev/full``, a full disk) are an
    :class:`OutputError`, so that they are reported in one line with exit code 2."""

    def __init__(self, stream):
        self._stream = stream

    def _guard(self, call, *args):
        try:
            return call(*args)
        except BrokenPipeError:
            raise
        except OSError as err:
            from sipctl.io import StdoutError

            raise StdoutError(f"cannot write to standard output: {err.strerror or err}") from None

    def write(self, text: str) -> int:
        try:
            return self._guard(self._stream.write, text)
        except UnicodeEncodeError:  # e.g. a file name of undecodable bytes from the command line
            encoding = getattr(self._stream, "encoding", None) or "utf-8"
            return self._guard(self._stream.write, text.encode(encoding, "backslashreplace").decode(encoding))

    def flush(self) -> None:
        self._guard(self._stream.flush)

    def __getattr__(self, name):
        return getattr(self._stream, name)


def _one_line_warning(message, category, filename, lineno, file=None, line=None) -> None:
    """Warnings (NumPy's RuntimeWarnings, say) as one line, without the source line."""
    where = f"{os.path.basename(filename)}:{lineno}"
    print(f"sipctl: warning: {category.__name__}: {message} ({where})", file=sys.stderr)


def _silence_stdout() -> None:
    """Point file descriptor 1 at /dev/null, so that the interpreter's final flush of what
    could not be written raises nothing more (Python's advice for SIGPIPE)."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.__stdout__.fileno())
    except (OSError, AttributeError, ValueError):
        pass


# --- human-readable output: aligned, rounded, named ----------------------------------------------


def number(v) -> str:
    """A value for people: 4 significant digits (``7.02``, not ``7.0200000000000005``),
    integers as they are, ``None`` as ``none``."""
    if v is None:
        return "none"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def controller_label(name: str) -> str:
    """The CLI's name of a controller (``ida-pbc`` for the generated ``ida_pbc``)."""
    from sipctl.model.controllers import CONTROLLERS

    return {v: k for k, v in CONTROLLERS.items()}.get(name, name)


def named(values: dict) -> str:
    """``K_B = 10, K_P = 25, K_V = 1`` (``none`` for no values)."""
    return ", ".join(f"{k} = {number(v)}" for k, v in values.items()) or "none"


def named_gains(controller: str, gains) -> str:
    """A controller's gains by their names in the paper; ``gains`` a dict or a list in the
    generated order."""
    from sipctl.model.controllers import GAIN_NAMES, generated_name

    if isinstance(gains, dict):
        return named(gains)
    names = GAIN_NAMES.get(generated_name(controller), ())
    return named(dict(zip(names, gains, strict=True))) if len(names) == len(gains) else str(gains)


UNITS = {"th0_range": "rad", "th1_range": "rad", "q0": "rad", "q_d": "rad", "t_final": "s", "dt_out": "s",
         "tol": "rad", "median_time_to_reach_s": "s", "max_peak_torque": "N m"}


def _summary_value(key: str, value, summary: dict) -> str:
    text = _summary_text(key, value, summary)
    return f"{text} {UNITS[key]}" if key in UNITS and value is not None else text


def _summary_text(key: str, value, summary: dict) -> str:
    if key == "controller":
        return controller_label(value)
    if key == "gains":
        return named_gains(summary.get("controller", ""), value)
    if key == "grid" and isinstance(value, list):
        return " x ".join(map(str, value))
    if (key.endswith("_fraction") or key.endswith("_rate")) and isinstance(value, float):
        return f"{100 * value:.1f} %"
    if isinstance(value, dict):
        return named(value)
    if isinstance(value, list):
        return "[" + ", ".join(number(v) for v in value) + "]"
    return number(value)


def aligned(rows: Sequence[tuple[str, str]], indent: str = "  ") -> str:
    """``key   value`` lines with the values in one column."""
    width = max((len(k) for k, _ in rows), default=0)
    return "\n".join(f"{indent}{k:<{width}}  {v}" for k, v in rows)


def table(rows: Sequence[Sequence[str]], header: Sequence[str]) -> str:
    """Rows of text in aligned columns under ``header``."""
    widths = [max(len(r[i]) for r in [header, *rows]) for i in range(len(header))]
    return "\n".join("  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip()
                     for r in [header, *rows])


def eigenvalues_text(pairs: Sequence[Sequence[float]]) -> str:
    """``[re, im]`` pairs as ``-300 +- 460i, -0.12`` (a conjugate pair once)."""
    out = []
    for real, im in pairs:
        if im < 0 and [real, -im] in [list(p) for p in pairs]:
            continue
        out.append(f"{real:.4g} +- {abs(im):.4g}i" if im else f"{real:.4g}")
    return ", ".join(out)


def _simulate(args: argparse.Namespace) -> int:
    from sipctl import settings as run

    config = run.load_config(args.config) if args.config else {}
    outputs = {k: getattr(args, k) or config.get(k) for k in run.OUTPUT_KEYS}
    run.check_outputs(outputs)
    if outputs["animate"]:  # the format, before anything runs
        from sipctl.plots.animation import check_animation_path

        check_animation_path(outputs["animate"])
    settings = {k: getattr(args, k, None) for k in run.RUN_KEYS}
    spec, traj = run.run(settings, config)
    progress.detail(f"sipctl simulate: settings {json.dumps(spec.to_dict())}")
    progress.detail(f"sipctl simulate: {traj.integrator}: {json.dumps(traj.stats)}, "
                    f"wall time {traj.wall_time_s:.3f} s")
    for warning in traj.warnings:
        print(f"sipctl: warning: {warning}", file=sys.stderr)
    written = run.write_outputs(traj, spec, **outputs)
    result = run.summary(traj, spec)
    if args.json:
        _print_json(result)
    else:
        head, *rest = repr(traj).split("\n")
        given = spec.to_dict()
        start = (f"  gains {named_gains(spec.controller, given['gains'])}; q0 = "
                 f"[{number(given['q0'][0])}, {number(given['q0'][1])}] rad")
        print("\n".join([head, start, *rest]))
        if traj.ok and not traj.reached and spec.t_final != "auto":
            print("  hint: a longer --t-final, or --t-final auto (runs until it settles and holds, "
                  f"at most {number(spec.t_cap)} s)")
        for path in written:
            print(f"  wrote {path}")
    if not traj.ok:
        print(f"sipctl: simulation {traj.status}: {traj.message}; kept {len(traj.t)} samples up to "
              f"t = {result['t_end']:g} s", file=sys.stderr)
        return EXIT_SIMULATION
    return EXIT_OK


def _scenarios(args: argparse.Namespace) -> int:
    from sipctl.paper.scenarios import list_scenarios

    items = list_scenarios()
    if args.json:
        _print_json({"scenarios": items})
        return EXIT_OK
    rows = [(s["name"], s["controller"], number(s["k"]), s["q0_text"],
             f"[{s['q0'][0]:+.4f}, {s['q0'][1]:+.4f}]", named_gains(s["controller"], s["gains"]), s["figure"])
            for s in items]
    print(table(rows, ("scenario", "controller", "k", "start", "q0 [rad]", "gains", "paper")))
    print("every preset targets q_d = [0, 0]; q_sv is the left equilibrium of eq. (2) for its k")
    return EXIT_OK


def _equilibria(args: argparse.Namespace) -> int:
    from sipctl import api, io
    from sipctl.angles import parse_number, parse_pair
    from sipctl.model import equilibrium
    from sipctl.settings import PHYSICAL, physical_params

    if args.plot:
        io.check_writable(args.plot, io.IMAGE_SUFFIXES)
    physical = {k: getattr(args, k) for k in PHYSICAL if getattr(args, k) is not None}
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        eqs = api.equilibria(tau=args.tau, box=args.box, **physical)
    for w in caught:  # the API's warnings (a box beyond the verified domain) as one line each
        print(f"sipctl: warning: {w.message}", file=sys.stderr)
    params, tau = physical_params(physical), parse_number(args.tau, "tau")
    box = parse_pair(args.box, "box") if args.box else equilibrium.DEFAULT_BOX
    starts = equilibrium.start_grid(box)
    if args.plot:
        from sipctl.paper import reproduce  # matplotlib: only for a figure (0.5-1 s of start-up)

        reproduce.figure2(params, args.plot, tau=tau, box=box,
                          progress=progress.ProgressBar("equilibria for Fig. 2", unit="Newton iterations"))
    if args.json:
        _print_json({"equilibria": [e.to_dict() for e in eqs], "k": params.k, "tau": tau,
                     "box": {"theta0": [-box[0], box[0]], "theta1": [-box[1], box[1]]},
                     "starts": list(starts), "params": params.to_dict()})
    else:
        print(f"equilibria of eq. (2) at k = {params.k:g}, tau = {tau:g} in |th0| <= {box[0]:.4g}, "
              f"|th1| <= {box[1]:.4g} (Newton from a {starts[0]} x {starts[1]} grid of starts):")
        for e in eqs:
            print(f"  theta = [{e.theta[0]:+.6f}, {e.theta[1]:+.6f}]  {'stable' if e.stable else 'unstable'}")
        if args.plot:
            print(f"wrote {args.plot}")
    return EXIT_OK


def _math_text(formula: str) -> str:
    """A formula as SymPy prints it (``3*g**2*l**2``) in the notation of the paper's text
    (``3 g^2 l^2``): powers with ``^``, products by juxtaposition."""
    return re.sub(r"(?<=[\w)])\*(?=[\w(])", " ", formula.replace("**", "^"))


def _stability(args: argparse.Namespace) -> int:
    from sipctl import io
    from sipctl.angles import parse_number
    from sipctl.model import stability as analysis
    from sipctl.settings import physical_params

    params = physical_params(vars(args))
    K_B, K_V = parse_number(args.KB, "KB"), parse_number(args.KV, "KV")
    K_P = parse_number(args.KP, "KP") if args.KP is not None else None
    if args.plot:
        io.check_writable(args.plot, io.IMAGE_SUFFIXES)
    report = analysis.stability_report(params, K_B, K_P, K_V)
    if args.plot:
        from sipctl.paper import reproduce  # matplotlib: only for a figure

        reproduce.figure3(params, K_B, args.plot, K_V=K_V)
    if args.json:
        _print_json(report)
    else:
        word = {True: "stable", False: "unstable"}
        ratio = "undefined (l g m = 0)" if report["k_over_lgm"] is None else f"{report['k_over_lgm']:.6g}"
        print(f"open loop (eq. (3)): k/(l g m) = {ratio} vs threshold "
              f"{report['open_loop_threshold']:.6g}: {word[report['open_loop_stable']]}")
        if report["kp_min"] is None:
            print(f"closed loop: k = {params.k:g} <= k_min = {report['k_min']:.6g}: no K_P stabilises")
        else:
            print(f"closed loop at K_B = {K_B:g}: stable iff K_P > kp_min = {report['kp_min']:.6g}")
        if K_P is not None:
            print(f"  K_P = {K_P:g}, K_V = {K_V:g}: {word[report['closed_loop_stable']]} "
                  f"(eigenvalues of (23): {word[report['closed_loop_stable_eigenvalues']]})")
            print(f"  eigenvalues of (23) at q = q_d = 0 [1/s]: {eigenvalues_text(report['eigenvalues'])}")
        print(f"  {_math_text(report['formula'])}")
        if args.plot:
            print(f"wrote {args.plot}")
    return EXIT_OK


def _reproduce(args: argparse.Namespace) -> int:
    from sipctl.angles import parse_number
    from sipctl.paper.reproduce import reproduce
    from sipctl.settings import resolve

    t_final, dt, rtol = (parse_number(v, n) for v, n in ((args.t_final, "t-final"), (args.dt, "dt"),
                                                          (args.rtol, "rtol")))
    resolve({"t_final": t_final, "dt": dt, "rtol": rtol, "integrator": args.integrator})  # validate
    rep = reproduce(args.out, t_final=t_final, dt=dt, integrator=args.integrator, rtol=rtol, study=args.study,
                    progress=lambda text: progress.status(f"sipctl reproduce: {text}"))
    print(rep.out_dir / "report.md")
    if not rep.ok:
        bad = ", ".join(n for n, (_, t) in rep.runs.items() if not t.ok)
        print(f"sipctl: some runs did not complete: {bad} (see the report)", file=sys.stderr)
        return EXIT_SIMULATION
    return EXIT_OK


SWEEP_SETTINGS = ("controller", "m", "l", "D", "g", "beta", "k", "KB", "KP", "KV", "pd_kp", "pd_kd",
                  "fl_kp", "fl_kd", "K", "tau_ff", "dt", "rtol", "q0", "qd")


def _sweep(args: argparse.Namespace) -> int:
    import numpy as np

    from sipctl import api, io
    from sipctl.settings import PHYSICAL
    from sipctl.sweeps import store

    for path, suffix in ((args.out, (".npz",)), (args.plot, io.IMAGE_SUFFIXES)):
        if path:
            io.check_writable(path, suffix)
    if args.sweep == "gains":
        physical = {k: getattr(args, k) for k in PHYSICAL if getattr(args, k) is not None}
        result = api.sweep_gains(k_range=args.k_range, kp_range=args.kp_range, grid=args.grid, KB=args.KB,
                                 KV=args.KV, **physical)
        if args.out:
            store.save(args.out, result.meta, {
                "k": result.k, "K_P": result.K_P, "max_real_eig": result.max_real_eig,
                "stable_linearisation": result.stable_linearisation,
                "stable_boundary": result.stable_boundary, "kp_min": result.kp_min,
                "k_min": np.array(result.k_min)})
    else:
        settings = {k: getattr(args, k) for k in SWEEP_SETTINGS if getattr(args, k, None) is not None}
        common = dict(t_final=args.t_final, settle_tol=args.settle_tol, atol=args.rtol, out=args.out,
                      resume=args.resume, dask=args.dask,
                      progress=progress.ProgressBar(f"sweep {args.sweep}"))
        if args.sweep == "basin":
            result = api.sweep_basin(grid=args.grid, th0_range=args.th0_range, th1_range=args.th1_range,
                                     **common, **settings)
        else:
            result = api.sweep_robustness(spread=args.spread, n=args.n, seed=args.seed, **common, **settings)
    if args.plot:
        from sipctl import plots  # matplotlib: only for a figure

        figure = {"gains": plots.gain_map_figure, "basin": plots.basin_figure,
                  "robustness": plots.robustness_figure}[args.sweep]
        marks = {}
        if args.sweep == "basin":  # Table I's starts, where they fall in the grid
            from sipctl.paper.scenarios import table1_starts
            from sipctl.params import PhysicalParams

            marks = {"starts": table1_starts(PhysicalParams(**result.meta["params"]))}
        plots.save(figure(result, **marks), args.plot)
    summary = result.to_dict()
    if args.json:
        _print_json(summary)
    else:
        settings = set(result.meta) - {"sweep"}
        print(f"sweep {args.sweep}, settings:")
        print(aligned([(k, _summary_value(k, v, summary)) for k, v in summary.items() if k in settings]))
        print("results:")
        print(aligned([(k, _summary_value(k, v, summary)) for k, v in summary.items()
                       if k not in settings and k != "sweep"]))
        for path in (args.out, args.plot):
            if path:
                print(f"wrote {path}")
    return EXIT_OK


def _export(args: argparse.Namespace) -> int:
    from sipctl.export import cexport

    try:
        result = cexport.export(args.controller, args.out, force=args.force, precision=args.precision,
                                with_model=args.with_model)
    except cexport.ExportError as err:
        print(f"sipctl: export failed, nothing written: {err}", file=sys.stderr)
        return EXIT_SIMULATION
    if args.json:
        _print_json(result.to_dict())
        return EXIT_OK
    man = result.manifest
    print(f"wrote {result.out}: {', '.join(result.files)}")
    if result.check is None:
        print(f"  not built or tested here: {result.skipped}")
    else:
        print(f"  make test passed: {result.vectors} vectors, max |tau - tau_ref| = "
              f"{result.check['max_abs_error']:.3g} N m, max relative {result.check['max_rel_error']:.3g}"
              + (" (float against double)" if man["precision"] == "float" else ""))
    print(f"  make -C {result.out} test bench")
    return EXIT_OK


def _interrupted(err: BaseException) -> None:
    """One line for Ctrl-C: for a sweep (:class:`sipctl.store.Interrupted`), what is saved
    and how to continue."""
    total, path = getattr(err, "total", None), getattr(err, "path", None)
    if total is None:
        print("sipctl: interrupted", file=sys.stderr)
    elif path is None:
        print("sipctl: interrupted; nothing was saved (the sweep had no --out)", file=sys.stderr)
    else:
        print(f"sipctl: interrupted: {err.saved} of {total} runs are saved in {path}; run the same "
              "command with --resume to continue", file=sys.stderr)


COMMANDS = {"sweep": _sweep, "simulate": _simulate, "scenarios": _scenarios, "equilibria": _equilibria,
            "stability": _stability, "reproduce": _reproduce, "export": _export}


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``sipctl`` with ``argv`` (default ``sys.argv[1:]``); return the exit code."""
    from sipctl.io import OutputError, StdoutError
    from sipctl.model.generated import GeneratedCodeError
    argv = list(sys.argv[1:] if argv is None else argv)
    real_stdout, real_showwarning, level = sys.stdout, warnings.showwarning, progress.verbosity()
    sys.stdout, warnings.showwarning = _Stdout(real_stdout), _one_line_warning
    try:
        args = build_parser().parse_args(join_values(argv))
        progress.set_verbosity(args.verbosity)
        code = COMMANDS[args.command](args)
        sys.stdout.flush()  # a failing stdout is reported here, not at exit
        return code
    except (UsageError, ParameterError, OutputError, GeneratedCodeError) as err:
        if isinstance(err, StdoutError):
            _silence_stdout()
        print(f"sipctl: error: {err}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt as err:
        _interrupted(err)
        return EXIT_INTERRUPTED
    except BrokenPipeError:
        _silence_stdout()
        return EXIT_OK
    except MemoryError:  # the estimate (sipctl.limits) let it start, the machine did not
        print("sipctl: error: out of memory: make the run smaller (t-final, dt, grid, n) or free memory",
              file=sys.stderr)
        return EXIT_USAGE
    except Exception as err:  # never a traceback for the user, unless asked
        from sipctl.sweeps.store import caused_by_interrupt

        if caused_by_interrupt(err):  # a Ctrl-C that CasADi wrapped into a SystemError
            _interrupted(err)
            return EXIT_INTERRUPTED
        if os.environ.get("SIPCTL_DEBUG"):
            raise
        print(f"sipctl: internal error: {type(err).__name__}: {err} (SIPCTL_DEBUG=1 shows the traceback)",
              file=sys.stderr)
        return EXIT_INTERNAL
    finally:  # a caller in the same process (the API, a test) gets its settings back
        sys.stdout, warnings.showwarning = real_stdout, real_showwarning
        progress.set_verbosity(level)
