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
import sys
import warnings
from collections.abc import Sequence

from sipctl.metrics import PAPER_HORIZON_S, SETTLE_TOL
from sipctl.params import ParameterError

EXIT_OK, EXIT_INTERNAL, EXIT_USAGE, EXIT_SIMULATION, EXIT_INTERRUPTED = 0, 1, 2, 3, 130
PAIR_OPTIONS = {"--q0", "--dq0", "--qd", "--box", "--grid", "--th0-range", "--th1-range", "--k-range",
                "--kp-range"}
VALUE_OPTIONS = {"--m", "--l", "--D", "--g", "--beta", "--k", "--tau", "--KB", "--KP", "--KV", "--pd-kp",
                 "--pd-kd", "--fl-kp", "--fl-kd", "--t-final", "--dt", "--rtol", "--atol", "--tol",
                 "--settle-tol", "--hold", "--t-cap"}


class UsageError(Exception):
    """Bad command line."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, no usage block
        raise UsageError(f"{message} (see `{self.prog} --help`)")


def join_values(argv: Sequence[str]) -> list[str]:
    """Let values start with ``-``: ``--q0 pi/4 -pi/4`` becomes ``--q0=pi/4 -pi/4`` and
    ``--KP -1`` becomes ``--KP=-1``, so argparse does not read ``-pi/4`` as an option."""
    out: list[str] = []
    i = 0
    while i < len(argv):
        tok = argv[i]
        if tok == "--":
            out += argv[i:]
            break
        if tok in PAIR_OPTIONS:
            vals = []
            for nxt in argv[i + 1:i + 3]:
                if nxt.startswith("--"):
                    break
                vals.append(nxt)
            if len(vals) == 2:
                out.append(f"{tok}={vals[0]} {vals[1]}")
                i += 3
                continue
        elif tok in VALUE_OPTIONS and i + 1 < len(argv) and argv[i + 1].startswith("-") \
                and not argv[i + 1].startswith("--"):
            out.append(f"{tok}={argv[i + 1]}")
            i += 2
            continue
        out.append(tok)
        i += 1
    return out


def _physical(p: argparse.ArgumentParser, k_default: str | None = None) -> None:
    g = p.add_argument_group("physical parameters (MODEL.md defaults: m=1 l=1 D=0.1 g=9.81 beta=0.1 k=1)")
    for name, help_ in (("m", "tip mass [kg]"), ("l", "length [m]"), ("D", "diameter [m]"),
                        ("g", "gravity [m/s^2]"), ("beta", "damping, the beta H qdot of eq. (1)"),
                        ("k", "stiffness, the k H q of eq. (1)")):
        g.add_argument(f"--{name}", metavar="X", help=help_, default=k_default if name == "k" else None)


def _controller_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--controller", help="ida-pbc (eq. (21), default), pd, fl (Sec. IV-B) or none")
    _physical(p)
    g = p.add_argument_group("gains (defaults: the paper's)")
    for flag in ("--KB", "--KP", "--KV", "--pd-kp", "--pd-kd", "--fl-kp", "--fl-kd"):
        g.add_argument(flag, metavar="X")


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
    r.add_argument("--seed", metavar="N", default="0")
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
        p.add_argument("--out", metavar="NPZ", help="results (written as they finish for basin/robustness)")
        p.add_argument("--plot", metavar="PNG", help="draw the result")
        p.add_argument("--json", action="store_true", help="print one JSON summary to stdout")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``sipctl`` (imports the runtime for its defaults)."""
    from sipctl.run import DEFAULTS

    parser = _Parser(prog="sipctl", allow_abbrev=False,
                     description="Soft inverted pendulum: simulate the paper's IDA-PBC, PD and FL "
                                 "controllers, analyse equilibria and stability, reproduce its figures. "
                                 "Numbers accept pi expressions (pi/4, -6*pi).")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True

    s = sub.add_parser("simulate", help="simulate one closed-loop run", allow_abbrev=False,
                       description="Simulate eq. (1) in closed loop. Precedence: defaults < --scenario "
                                   "< --config file < flags.")
    s.add_argument("--scenario", help="preset: table1-1..table1-6, fig5-ida, fig5-pd, fig5-fl")
    s.add_argument("--config", metavar="FILE.toml", help="TOML file with the same keys as the flags")
    s.add_argument("--controller", help="ida-pbc (eq. (21)), pd, fl (Sec. IV-B) or none; default ida-pbc")
    _physical(s)
    g = s.add_argument_group("start and target")
    g.add_argument("--q0", metavar="'TH0 TH1'", help="start configuration [rad], e.g. --q0 pi/4 -pi/4")
    g.add_argument("--dq0", metavar="'DTH0 DTH1'", help="start velocity [rad/s] (default 0 0)")
    g.add_argument("--qd", metavar="'TH0 TH1'", help="target q_d [rad] (default 0 0)")
    g = s.add_argument_group("gains (defaults: the paper's; IDA-PBC per Table I: "
                             "10 25 1, or 10 1 0.1 if k >= 2)")
    for flag, help_ in (("--KB", "IDA-PBC K_B (> 0)"), ("--KP", "IDA-PBC K_P"), ("--KV", "IDA-PBC K_V"),
                        ("--pd-kp", "PD K_P (3)"), ("--pd-kd", "PD K_D (0.01)"),
                        ("--fl-kp", "FL phi_P (1)"), ("--fl-kd", "FL phi_D (1)")):
        g.add_argument(flag, metavar="X", help=help_)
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
    g = s.add_argument_group("integration")
    g.add_argument("--dt", metavar="S", help=f"output sampling [s] (default {DEFAULTS['dt']:g})")
    g.add_argument("--rtol", metavar="X", help=f"relative tolerance (default {DEFAULTS['rtol']:g})")
    g.add_argument("--atol", metavar="X", help=f"absolute tolerance (default {DEFAULTS['atol']:g})")
    g.add_argument("--integrator",
                   help="radau (default), radau-fixed, rk4, scipy-radau, scipy-bdf, scipy-lsoda")
    g = s.add_argument_group("outputs")
    g.add_argument("--out", metavar="FILE", help="trajectory .csv or .npz (+ FILE.params.json)")
    g.add_argument("--plot", metavar="PNG", help="theta0, theta1, tau against time (Fig. 4a)")
    g.add_argument("--shape", metavar="PNG", help="the backbone over time (Fig. 4d)")
    g.add_argument("--animate", metavar="GIF", help="animated backbone")
    g.add_argument("--json", action="store_true", help="print one JSON object to stdout")

    c = sub.add_parser("scenarios", help="list the paper's presets", allow_abbrev=False)
    c.add_argument("--json", action="store_true")

    e = sub.add_parser("equilibria", help="equilibria of eq. (2) and their stability (Fig. 2)",
                       allow_abbrev=False)
    _physical(e)
    e.add_argument("--tau", metavar="NM", default="0", help="torque [N m] (default 0)")
    e.add_argument("--box", metavar="'TH0MAX TH1MAX'", help="search box (default 4*pi 8*pi)")
    e.add_argument("--plot", metavar="PNG",
                   help="draw Fig. 2: (a) over tau at this k, (b) over k at this tau")
    e.add_argument("--json", action="store_true")

    t = sub.add_parser("stability", help="open-loop threshold (3) and the closed-loop K_P bound (Fig. 3)",
                       allow_abbrev=False)
    _physical(t)
    t.add_argument("--KB", metavar="X", default="10", help="IDA-PBC K_B (default 10)")
    t.add_argument("--KP", metavar="X", help="also check this K_P")
    t.add_argument("--KV", metavar="X", default="1", help="IDA-PBC K_V (default 1)")
    t.add_argument("--plot", metavar="PNG", help="draw Fig. 3 at this K_B")
    t.add_argument("--json", action="store_true")

    r = sub.add_parser("reproduce", help="run Table I and Fig. 5, draw Figs. 2-5, write report.md",
                       allow_abbrev=False)
    r.add_argument("--out", metavar="DIR", default="results", help="output folder (default results)")
    r.add_argument("--t-final", metavar="S", default=f"{PAPER_HORIZON_S:g}",
                   help=f"horizon [s] (default {PAPER_HORIZON_S:g}: every run of the paper settles by then)")
    r.add_argument("--dt", metavar="S", default="0.01", help="sampling [s] (default 0.01)")
    r.add_argument("--rtol", metavar="X", default=str(DEFAULTS["rtol"]),
                   help=f"rtol = atol (default {DEFAULTS['rtol']:g})")
    r.add_argument("--integrator", default="radau")
    _sweep_parser(sub)
    return parser


def _words(value: str, name: str) -> list[str]:
    """The two words of a pair option such as ``--grid '100 100'``."""
    parts = value.replace(",", " ").split()
    if len(parts) != 2:
        raise ParameterError(f"{name} must be two numbers, got {value!r}")
    return parts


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


def _simulate(args: argparse.Namespace) -> int:
    from sipctl import run

    config = run.load_config(args.config) if args.config else {}
    outputs = {k: getattr(args, k) or config.get(k) for k in run.OUTPUT_KEYS}
    run.check_outputs(outputs)
    settings = {k: getattr(args, k, None) for k in run.RUN_KEYS}
    spec, traj = run.run(settings, config)
    for warning in traj.warnings:
        print(f"sipctl: warning: {warning}", file=sys.stderr)
    written = run.write_outputs(traj, spec, **outputs)
    result = run.summary(traj, spec)
    if args.json:
        _print_json(result)
    else:
        print(repr(traj))
        for path in written:
            print(f"  wrote {path}")
    if not traj.ok:
        print(f"sipctl: simulation {traj.status}: {traj.message}; kept {len(traj.t)} samples up to "
              f"t = {result['t_end']:g} s", file=sys.stderr)
        return EXIT_SIMULATION
    return EXIT_OK


def _scenarios(args: argparse.Namespace) -> int:
    from sipctl.scenarios import list_scenarios

    items = list_scenarios()
    if args.json:
        _print_json({"scenarios": items})
        return EXIT_OK
    for s in items:
        print(f"{s['name']:<9} {s['controller']:<8} k={s['k']:g}  q0={s['q0_text']:<14} = "
              f"[{s['q0'][0]:+.4f}, {s['q0'][1]:+.4f}]  gains={s['gains']}  ({s['figure']})")
    return EXIT_OK


def _equilibria(args: argparse.Namespace) -> int:
    from sipctl import equilibria, generated, io, reproduce
    from sipctl.angles import parse_number, parse_pair
    from sipctl.run import physical_params

    params = physical_params(vars(args))
    tau = parse_number(args.tau, "tau")
    box = parse_pair(args.box, "box") if args.box else equilibria.DEFAULT_BOX
    if args.plot:
        io.check_writable(args.plot, io.IMAGE_SUFFIXES)
    starts = equilibria.start_grid(box)  # refuses a box it cannot cover
    domain = generated.verified_domain()
    if box[0] > domain["theta0"] + 1e-9 or box[1] > domain["theta1"] + 1e-9:
        print(f"sipctl: warning: the box goes beyond the quadrature's verified domain (|th0| <= "
              f"{domain['theta0']:.4g}, |th1| <= {domain['theta1']:.4g}); model error there up to about "
              f"{domain.get('error_outside', 'unknown')}", file=sys.stderr)
    eqs = equilibria.find_equilibria(params, tau, box, starts)
    if args.plot:
        reproduce.figure2(params, args.plot, tau=tau, box=box)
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


def _stability(args: argparse.Namespace) -> int:
    from sipctl import analysis, io, reproduce
    from sipctl.angles import parse_number
    from sipctl.run import physical_params

    params = physical_params(vars(args))
    K_B, K_V = parse_number(args.KB, "KB"), parse_number(args.KV, "KV")
    K_P = parse_number(args.KP, "KP") if args.KP is not None else None
    if args.plot:
        io.check_writable(args.plot, io.IMAGE_SUFFIXES)
    report = analysis.stability_report(params, K_B, K_P, K_V)
    if args.plot:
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
            print(f"  K_P = {K_P:g}: {word[report['closed_loop_stable']]} "
                  f"(eigenvalues of (23): {word[report['closed_loop_stable_eigenvalues']]})")
        print(f"  {report['formula']}")
        if args.plot:
            print(f"wrote {args.plot}")
    return EXIT_OK


def _reproduce(args: argparse.Namespace) -> int:
    from sipctl.angles import parse_number
    from sipctl.reproduce import reproduce
    from sipctl.run import resolve

    t_final, dt, rtol = (parse_number(v, n) for v, n in ((args.t_final, "t-final"), (args.dt, "dt"),
                                                          (args.rtol, "rtol")))
    resolve({"t_final": t_final, "dt": dt, "rtol": rtol, "integrator": args.integrator})  # validate
    rep = reproduce(args.out, t_final=t_final, dt=dt, integrator=args.integrator, rtol=rtol)
    print(rep.out_dir / "report.md")
    if not rep.ok:
        bad = ", ".join(n for n, (_, t) in rep.runs.items() if not t.ok)
        print(f"sipctl: some runs did not complete: {bad} (see the report)", file=sys.stderr)
        return EXIT_SIMULATION
    return EXIT_OK


def _sweep(args: argparse.Namespace) -> int:
    import numpy as np

    from sipctl import io, plots, sweeps
    from sipctl.angles import parse_integer, parse_number, parse_pair
    from sipctl.progress import ProgressBar
    from sipctl.run import physical_params, resolve

    for path, suffix in ((args.out, (".npz",)), (args.plot, io.IMAGE_SUFFIXES)):
        if path:
            io.check_writable(path, suffix)
    if getattr(args, "resume", False) and not args.out:
        raise ParameterError("--resume continues the file of --out: give --out")
    if args.sweep == "gains":
        nk, npp = (parse_integer(v, "grid", minimum=1) for v in _words(args.grid, "grid"))
        (k0, k1), (p0, p1) = parse_pair(args.k_range, "k-range"), parse_pair(args.kp_range, "kp-range")
        result = sweeps.gains(np.linspace(k0, k1, nk), np.linspace(p0, p1, npp),
                              K_B=parse_number(args.KB, "KB"), K_V=parse_number(args.KV, "KV"),
                              params=physical_params(vars(args)))
        if args.out:
            io.atomic_write(args.out, lambda p: np.savez(p, k=result.k, K_P=result.K_P,
                                                         max_real_eig=result.max_real_eig,
                                                         stable_boundary=result.stable_boundary,
                                                         kp_min=result.kp_min))
        figure = plots.gain_map_figure
    else:
        keys = ("controller", "m", "l", "D", "g", "beta", "k", "KB", "KP", "KV", "pd_kp", "pd_kd",
                "fl_kp", "fl_kd", "t_final", "dt", "rtol")
        spec = resolve({k: getattr(args, k) for k in keys if getattr(args, k, None) is not None}
                       | {"atol": args.rtol} | ({"q0": args.q0} if getattr(args, "q0", None) else {}))
        common = dict(t_final=spec.t_final, tol=parse_number(args.settle_tol, "settle-tol"), rtol=spec.rtol,
                      atol=spec.atol, dt_out=spec.dt, out=args.out, resume=args.resume, dask=args.dask,
                      progress=ProgressBar(f"sweep {args.sweep}"))
        if args.sweep == "basin":
            n0, n1 = (parse_integer(v, "grid", minimum=1) for v in _words(args.grid, "grid"))
            result = sweeps.basin(spec.make_controller(), spec.params, grid=(n0, n1),
                                  th0_range=parse_pair(args.th0_range, "th0-range"),
                                  th1_range=parse_pair(args.th1_range, "th1-range"), q_d=spec.q_d, **common)
            figure = plots.basin_figure
        else:
            q0 = spec.q0 if args.q0 else None  # default: the nominal plant's q_sv
            result = sweeps.robustness(spec.make_controller(), spec.params,
                                       spread=parse_number(args.spread, "spread"),
                                       n=parse_integer(args.n, "n", minimum=1),
                                       seed=parse_integer(args.seed, "seed", minimum=0, maximum=2**64 - 1),
                                       q0=q0, q_d=spec.q_d, **common)
            figure = plots.robustness_figure
    if args.plot:
        plots.save(figure(result), args.plot)
    summary = result.to_dict()
    if args.json:
        _print_json(summary)
    else:
        for key, value in summary.items():
            print(f"{key}: {value}")
        for path in (args.out, args.plot):
            if path:
                print(f"wrote {path}")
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
            "stability": _stability, "reproduce": _reproduce}


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``sipctl`` with ``argv`` (default ``sys.argv[1:]``); return the exit code."""
    from sipctl.generated import GeneratedCodeError
    from sipctl.io import OutputError, StdoutError
    argv = list(sys.argv[1:] if argv is None else argv)
    real_stdout, real_showwarning = sys.stdout, warnings.showwarning
    sys.stdout, warnings.showwarning = _Stdout(real_stdout), _one_line_warning
    try:
        args = build_parser().parse_args(join_values(argv))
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
        from sipctl.store import caused_by_interrupt

        if caused_by_interrupt(err):  # a Ctrl-C that CasADi wrapped into a SystemError
            _interrupted(err)
            return EXIT_INTERRUPTED
        if os.environ.get("SIPCTL_DEBUG"):
            raise
        print(f"sipctl: internal error: {type(err).__name__}: {err} (SIPCTL_DEBUG=1 shows the traceback)",
              file=sys.stderr)
        return EXIT_INTERNAL
    finally:
        sys.stdout, warnings.showwarning = real_stdout, real_showwarning
