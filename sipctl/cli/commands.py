"""The ``sipctl`` command line: parse, call one library function, write or print.

Exit codes: 0 success; 2 bad input or environment (one line on stderr, no traceback); 3 a
simulation that diverged or whose integrator failed (what was computed is still written);
130 interrupted (Ctrl-C; a sweep says what it saved and how to resume); 1 only for an
unexpected internal error, a bug (set ``SIPCTL_DEBUG=1`` for the traceback).

The library speaks Python (errors name ``t_final``, diagnostics go to :mod:`warnings` and the
``sipctl`` logger); this module is where that becomes the command line's: errors spelt with
its options, warnings and log records as one ``sipctl: ...`` line each on stderr, the
verbosity of ``-q``/``-v``, and the Agg backend of matplotlib for the files it draws.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import os
import signal
import sys
import threading
import warnings
from collections.abc import Iterator, Sequence
from pathlib import Path

from sipctl.cli import progress
from sipctl.cli.parser import UsageError, build_parser, join_values, options_of
from sipctl.cli.text import (
    aligned,
    by_controller_tables,
    cell,
    eigenvalues_text,
    in_cli_terms,
    math_text,
    named_gains,
    number,
    summary_value,
    table,
)
from sipctl.errors import (
    ClusterLost,
    GeneratedCodeError,
    OutputError,
    ParameterError,
    SipctlWarning,
    StdoutError,
    Terminated,
)
from sipctl.log import logger

EXIT_OK, EXIT_INTERNAL, EXIT_USAGE, EXIT_SIMULATION, EXIT_INTERRUPTED = 0, 1, 2, 3, 130
EXIT_TERMINATED = 128 + signal.SIGTERM  # 143, as a shell reports a process SIGTERM ended


def _print_json(obj) -> None:
    sys.stdout.write(json.dumps(obj, indent=2, allow_nan=False) + "\n")


def _simulate(args: argparse.Namespace) -> int:
    from sipctl import outputs as files
    from sipctl import settings as run

    config = run.load_config(args.config) if args.config else {}
    outputs = {k: getattr(args, k) or config.get(k) for k in files.OUTPUT_KEYS}
    files.check_outputs(outputs)
    size = args.size or config.get("size")
    if size is not None and not outputs["animate"]:
        raise ParameterError("--size is the width of --animate's frames: give --animate FILE.gif", "size")
    if outputs["animate"]:  # the format and the size, before anything runs
        from sipctl.io import animation_width
        from sipctl.plots.animation import check_animation_path

        check_animation_path(outputs["animate"])
        animation_width(size)
    settings = {k: getattr(args, k, None) for k in run.run_keys()}
    spec, traj = run.run(settings, config)
    progress.detail(f"sipctl simulate: settings {json.dumps(spec.to_dict())}")
    progress.detail(f"sipctl simulate: {traj.integrator}: {json.dumps(traj.stats)}, "
                    f"wall time {traj.wall_time_s:.3f} s")
    for warning in traj.warnings:
        print(f"sipctl: warning: {warning}", file=sys.stderr)
    written = files.write_outputs(traj, spec, **outputs, size=size)
    result = run.summary(traj, spec)
    if args.json:
        _print_json(result)
    else:
        head, *rest = repr(traj).split("\n")
        given = spec.to_dict()
        start = (f"  gains {named_gains(spec.controller, given['gains'])}; q0 = "
                 f"[{', '.join(number(v) for v in given['q0'])}] rad")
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


def _compare(args: argparse.Namespace) -> int:
    from sipctl import api, io

    if args.plot:
        io.check_writable(args.plot, io.IMAGE_SUFFIXES)
    result = api.compare(args.runs, t_final=args.t_final)
    written = []
    if args.plot:
        from sipctl import plots  # matplotlib: only for a figure

        written.append(plots.save(result.plot(), args.plot))
    if args.json:
        _print_json(result.to_dict())
    else:
        from sipctl.plots.comparison import HEADER, table_rows

        print(table(table_rows(result), HEADER))
        print("cost = |int tau dt| (Sec. IV-C), effort = int tau^2 dt; settled: within "
              f"{number(result.runs[0].settle_tol)} rad of q_d to the end")
        for label, source in zip(result.labels, result.sources, strict=True):
            if source != "simulated":
                print(f"  {label}: {source}")
        for path in written:
            print(f"  wrote {path}")
    failed = [label for label, traj in zip(result.labels, result.runs, strict=True) if not traj.ok]
    if failed:
        print(f"sipctl: runs that did not complete: {', '.join(failed)}", file=sys.stderr)
        return EXIT_SIMULATION
    return EXIT_OK


def _scenarios(args: argparse.Namespace) -> int:
    from sipctl.presets import list_scenarios

    items = list_scenarios()
    if args.json:
        _print_json({"scenarios": items})
        return EXIT_OK
    rows = [(s["name"], s["controller"], number(s["k"]), s["q0_text"],
             f"[{s['q0'][0]:+.4f}, {s['q0'][1]:+.4f}]", named_gains(s["controller"], s["gains"]),
             f"{number(s['t_final'])} s", s["figure"])
            for s in items]
    print(table(rows, ("scenario", "controller", "k", "start", "q0 [rad]", "gains", "horizon", "paper")))
    print("every preset targets q_d = [0, 0] and runs to its horizon (--t-final overrides it); q_sv is the "
          "left equilibrium of eq. (2) for its k")
    return EXIT_OK


def _equilibria(args: argparse.Namespace) -> int:
    from sipctl import api, io
    from sipctl.angles import parse_angles, parse_number, parse_pair
    from sipctl.model import equilibrium
    from sipctl.model.catalogue import model
    from sipctl.settings import PHYSICAL, physical_params

    info = model(args.model)
    if args.plot and info.member:
        raise ParameterError(f"--plot draws Fig. 2, of the paper's model; not for model {info.name} yet",
                             "plot", "model")
    if args.plot:
        io.check_writable(args.plot, io.IMAGE_SUFFIXES)
    physical = {k: getattr(args, k) for k in PHYSICAL if getattr(args, k) is not None}
    eqs = api.equilibria(tau=args.tau, box=args.box, model=args.model, **physical)
    params, tau = physical_params(physical), parse_number(args.tau, "tau")
    box = equilibrium.default_box(info) if not args.box else (
        parse_angles(args.box, "box", info.configuration) if info.member else parse_pair(args.box, "box"))
    starts = equilibrium.start_grid(box)
    names = info.configuration
    if args.plot:
        from sipctl.paper.figures import figure2  # matplotlib: only for a figure (0.5-1 s of start-up)

        figure2(params, args.plot, tau=tau, box=box,
                progress=progress.ProgressBar("equilibria for Fig. 2", unit="Newton iterations"))
    if args.json:
        _print_json({"equilibria": [e.to_dict() for e in eqs], "k": params.k, "tau": tau,
                     "box": {name: [-b, b] for name, b in zip(names, box, strict=True)},
                     "starts": list(starts), "params": params.to_dict(),
                     **({"model": info.name} if info.member else {})})
    else:
        bounds = ", ".join(f"|th{i}| <= {b:.4g}" for i, b in enumerate(box))
        of = f" of model {info.name}" if info.member else ""
        print(f"equilibria of eq. (2){of} at k = {params.k:g}, tau = {tau:g} in {bounds} (Newton from a "
              f"{' x '.join(str(n) for n in starts)} grid of starts):")
        for e in eqs:
            angles = ", ".join(f"{v:+.6f}" for v in e.theta)
            print(f"  theta = [{angles}]  {'stable' if e.stable else 'unstable'}")
        if args.plot:
            print(f"wrote {args.plot}")
    return EXIT_OK


def _stability(args: argparse.Namespace) -> int:
    from sipctl import api, io
    from sipctl.settings import PHYSICAL

    if args.plot:
        io.check_writable(args.plot, io.IMAGE_SUFFIXES)
    physical = {k: getattr(args, k) for k in PHYSICAL if getattr(args, k) is not None}
    report = api.stability(KB=args.KB, KP=args.KP, KV=args.KV, model=args.model, **physical)
    if args.plot and "model" in report:
        raise ParameterError(f"--plot draws Fig. 3, the paper's model's; model {report['model']}: its "
                             "boundary is the formula this command prints", "plot", "model")
    K_B, K_P = report.get("K_B"), report.get("K_P")
    if args.plot:
        from sipctl.angles import parse_number
        from sipctl.paper.figures import figure3  # matplotlib: only for a figure
        from sipctl.settings import physical_params

        K_V = None if args.KV is None else parse_number(args.KV, "KV")
        figure3(physical_params(physical), K_B, args.plot, K_V=K_V)
    if args.json:
        _print_json(report)
    else:
        word = {True: "stable", False: "unstable"}
        ratio = "undefined (l g m = 0)" if report["k_over_lgm"] is None else f"{report['k_over_lgm']:.6g}"
        of = f"model {report['model']}, " if "model" in report else ""
        print(f"open loop ({of}{'the analogue of ' if of else ''}eq. (3)): k/(l g m) = {ratio} vs threshold "
              f"{report['open_loop_threshold']:.6g}: {word[report['open_loop_stable']]}")
        if report["kp_min"] is None:
            print(f"closed loop: k = {report['k']:g} <= k_min = {report['k_min']:.6g}: no K_P stabilises")
        else:
            print(f"closed loop at K_B = {K_B:g}: stable iff K_P > kp_min = {report['kp_min']:.6g}")
        if K_P is not None and report["eigenvalues"] is None:
            minimum = "a strict minimum" if report["vd_strict_minimum"] else "no strict minimum"
            print(f"  K_P = {K_P:g}, K_V = {report['K_V']:g}: V_d has {minimum} at q_d = 0 "
                  "(no stability claim, no eigenvalues: see the note)")
        elif K_P is not None:
            print(f"  K_P = {K_P:g}, K_V = {report['K_V']:g}: {word[report['closed_loop_stable']]} "
                  f"(eigenvalues of (23): {word[report['closed_loop_stable_eigenvalues']]})")
            print(f"  eigenvalues of (23) at q = q_d = 0 [1/s]: {eigenvalues_text(report['eigenvalues'])}")
        if "formula" in report:
            print(f"  {math_text(report['formula'])}")
        if "note" in report:
            print(f"  note: {report['note']}")
        if args.plot:
            print(f"wrote {args.plot}")
    return EXIT_OK


def _reproduce(args: argparse.Namespace) -> int:
    from sipctl import api

    rep = api.reproduce(args.out, t_final=args.t_final, dt=args.dt, integrator=args.integrator,
                        rtol=args.rtol, study=args.study, yardstick=args.yardstick,
                        progress=lambda text: progress.status(f"sipctl reproduce: {text}"))
    print(rep.out_dir / "report.md")
    if not rep.ok:
        bad = ", ".join(n for n, (_, t) in rep.runs.items() if not t.ok)
        print(f"sipctl: some runs did not complete: {bad} (see the report)", file=sys.stderr)
        return EXIT_SIMULATION
    return EXIT_OK


def _optimal(args: argparse.Namespace) -> int:
    from sipctl import api, io
    from sipctl.settings import PHYSICAL

    for path, suffix in ((args.out, io.TRAJECTORY_SUFFIXES), (args.plot, io.IMAGE_SUFFIXES)):
        if path:
            io.check_writable(path, suffix)
    physical = {k: getattr(args, k) for k in PHYSICAL if getattr(args, k) is not None}
    res = api.optimal(args.scenario, t_final=args.t_final, intervals=args.intervals,
                      objective=args.objective, warm=args.warm, q_max=args.q_max,
                      refine=not args.no_refine, shooting=not args.no_shooting, substeps=args.substeps,
                      q0=args.q0, dq0=args.dq0, qd=args.qd,
                      progress=lambda text: progress.status(f"sipctl optimal: {text}"), **physical)
    written = []
    if args.out:
        written += io.write_trajectory(args.out, res, {"optimal": {k: v for k, v in res.to_dict().items()
                                                                   if k != "settings"}, **res.settings})
    if args.plot:
        from sipctl import plots

        written.append(plots.save(res.plot(), args.plot))
    summary = res.to_dict()
    if args.json:
        _print_json(summary)
    else:
        v = res.verify
        print(f"optimal swing-up ({res.settings['objective']}): {res.status} after {res.iterations} "
              f"iterations, {res.wall_time_s:.1f} s")
        kind = res.settings["objective"]
        minimised = {"effort": "", "l1": f"int |tau| dt = {res.objective:.6g} N m s (minimised), ",
                     "time": f"T = {res.objective:.6g} s (minimised), "}[kind]
        print(f"  {minimised}int tau^2 dt = {res.effort:.6g} N^2 m^2 s, peak |tau| "
              f"{summary['peak_torque']:.4g} N m, T = {res.t[-1]:g} s, {res.settings['intervals']} held "
              "torques")
        end = "no end (a run did not complete)" if v["end_error"] is None else f"{v['end_error']:.2g}"
        print(f"  verified open loop: end {end} from q_d at rest ("
              + ("within" if v["reaches"] else "NOT within") + f" {v['tolerance']:g})")
        if res.mesh:
            m = res.mesh
            print(f"  mesh check: objective {m['objective'][0]:.6g} on {m['intervals'][0]} intervals, "
                  f"{m['objective'][1]:.6g} on {m['intervals'][1]} ({100 * m['relative_change']:.2f} %)")
        for path in written:
            print(f"  wrote {path}")
    if not res.success or not res.verify["reaches"]:
        print(f"sipctl: {res.message}", file=sys.stderr)
        return EXIT_SIMULATION
    return EXIT_OK


def _yardstick(args: argparse.Namespace) -> int:
    from sipctl import api

    workers = _workers(args)
    res = api.yardstick(k=args.k, t_final=args.t_final, tau_grid=args.tau_grid, controllers=args.controllers,
                        intervals=args.intervals, substeps=args.substeps, pareto=not args.no_pareto,
                        pareto_horizons=args.pareto_horizons, pareto_tau=args.pareto_tau, workers=workers,
                        out=args.out, progress=lambda text: progress.status(f"sipctl yardstick: {text}"))
    if args.json:
        _print_json(res.to_dict())
    else:
        print(Path(args.out) / "yardstick.md")
    return EXIT_OK


def _assess(args: argparse.Namespace) -> int:
    from sipctl import api

    res = api.assess(args.out, k=args.k, tau_max=args.tau_max, control_rate=args.control_rate,
                     delay=args.delay, noise_std=args.noise_std, seed=args.seed, quantize=args.quantize,
                     t_final=args.t_final, controllers=args.controllers, budget_grid=args.budget_grid,
                     studies=not args.no_studies, workers=_workers(args),
                     progress=lambda text: progress.status(f"sipctl assess: {text}"))
    if args.json:
        _print_json(res.to_dict())
    else:
        print(Path(args.out) / "report.md")
    return EXIT_OK


def _sweep_settings(args: argparse.Namespace) -> dict:
    """The run settings a sweep command was given: the controller, the parameters, the gain
    flags (the catalogue's), ``dt``, ``rtol``, ``q0``, ``qd``."""
    from sipctl.settings import PHYSICAL, gain_flags

    # force: the sweep's own
    keys = ("controller", *PHYSICAL, *gain_flags(), "dt", "rtol", "q0", "qd", "early_stop")
    return {k: getattr(args, k) for k in keys if getattr(args, k, None) is not None}


BY_CONTROLLER = {"budget": {"success_rate": "starts that settle at q_d",
                            "median_time_to_reach_s": "their median settling time [s]"},
                 "delay": {"margin_ms": "delay margin [ms] (largest delay tried that settled; - : none)",
                           "failing_ms": "smallest delay tried above it that did not [ms] (- : none)"}}
NOISE_FIELDS = {"success_rate": "settled", "final_error_median": "final error median [rad]",
                "final_error_p95": "p95 [rad]", "median_time_to_reach_s": "median settling time [s]"}
COLUMNS = {"budget": "tau_max [N m]", "delay": "start"}


def _workers(args: argparse.Namespace) -> int:
    """``--workers``, or every core this process may use."""
    from sipctl.angles import parse_integer

    return default_workers() if args.workers is None else parse_integer(args.workers, "workers", minimum=1)


def default_workers() -> int:
    from sipctl.sweeps.sampled import default_workers as cores

    return cores()


def _study_settings(args: argparse.Namespace, varied: tuple[str, ...] = ()) -> dict:
    """The run settings of a study over several controllers: the parameters but those it
    ``varied``, ``dt``, ``rtol``, ``qd``."""
    from sipctl.settings import PHYSICAL

    keys = [k for k in (*PHYSICAL, "dt", "rtol", "qd") if k not in varied]
    return {k: getattr(args, k) for k in keys if getattr(args, k, None) is not None}


def _sweep(args: argparse.Namespace) -> int:
    from sipctl import api, io
    from sipctl.settings import PHYSICAL
    from sipctl.sweeps import store

    for path, suffix in ((args.out, store.SUFFIXES), (args.plot, io.IMAGE_SUFFIXES)):
        if path:
            io.check_writable(path, suffix)
    if args.sweep == "gains":
        physical = {k: getattr(args, k) for k in PHYSICAL if getattr(args, k) is not None}
        result = api.sweep_gains(k_range=args.k_range, kp_range=args.kp_range, grid=args.grid, KB=args.KB,
                                 KV=args.KV, **physical)
        if args.out:
            store.save(args.out, result.meta, result.arrays())
    else:
        common = dict(t_final=args.t_final, settle_tol=args.settle_tol, atol=args.rtol, out=args.out,
                      resume=args.resume, force=args.force, dask=args.dask,
                      progress=progress.ProgressBar(f"sweep {args.sweep}",
                                                     unit="bisections" if args.sweep == "delay" else "runs"))
        if args.sweep == "basin":
            result = api.sweep_basin(grid=args.grid, th0_range=args.th0_range, th1_range=args.th1_range,
                                     **common, **_sweep_settings(args))
        elif args.sweep in ("delay", "noise"):
            from sipctl.settings import SENSOR_KEYS

            sensor = {k: getattr(args, k) for k in SENSOR_KEYS if getattr(args, k, None) is not None}
            workers = args.workers if args.workers is not None else default_workers()
            sampled = dict(controllers=args.controllers, q0=args.q0, control_rate=args.control_rate,
                           workers=workers, **common, **_study_settings(args), **sensor)
            if args.sweep == "delay":
                result = api.sweep_delay(d_max=args.d_max, resolution=args.resolution, **sampled)
            else:
                result = api.sweep_noise(n=args.n, **sampled)
        elif args.sweep == "budget":
            result = api.sweep_budget(controllers=args.controllers, tau_max=args.tau_max, grid=args.grid,
                                      th0_range=args.th0_range, th1_range=args.th1_range, **common,
                                      **_study_settings(args, varied=("tau_max",)))
        else:
            result = api.sweep_robustness(spread=args.spread, n=args.n, seed=args.seed, **common,
                                          **_sweep_settings(args))
    if args.plot:
        from sipctl import plots  # matplotlib: only for a figure

        figure = result.plot()  # every sweep's result draws its own figure
        plots.save(figure, args.plot)
    summary = result.to_dict()
    if args.json:
        _print_json(summary)
    else:
        settings = set(result.meta) - {"sweep"}
        print(f"sweep {args.sweep}, settings:")
        print(aligned([(k, summary_value(k, v, summary)) for k, v in summary.items() if k in settings]))
        print("results:")
        print(aligned([(k, summary_value(k, v, summary)) for k, v in summary.items()
                       if k not in settings and k not in ("sweep", "by_controller")]))
        if "by_controller" in summary:
            per = summary["by_controller"]
            if args.sweep == "noise":  # one row per controller
                rows = [[c, *(cell(k, row[k]) for k in NOISE_FIELDS)] for c, row in per.items()]
                text = table(rows, ["", *NOISE_FIELDS.values()])
                print("\n".join("  " + line for line in text.splitlines()))
            else:
                print(by_controller_tables(per, BY_CONTROLLER[args.sweep], COLUMNS[args.sweep]))
        for path in (args.out, args.plot):
            if path:
                print(f"wrote {path}")
    return EXIT_OK


def _export(args: argparse.Namespace) -> int:
    from sipctl.errors import ExportError
    from sipctl.export import cexport

    try:
        result = cexport.export(args.controller, args.out, force=args.force, precision=args.precision,
                                with_model=args.with_model)
    except ExportError as err:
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


def _interrupted(err: BaseException, how: str = "interrupted") -> None:
    """One line for Ctrl-C (or SIGTERM, ``how="terminated"``): for a sweep
    (:class:`sipctl.sweeps.store.Interrupted`), what is saved and how to continue."""
    if getattr(err, "total", None) is None:
        print(f"sipctl: {how}", file=sys.stderr)
    else:
        print(f"sipctl: {how}{_kept(err)}", file=sys.stderr)


def _kept(err: BaseException) -> str:
    """What a sweep that stopped early kept (``err``: :class:`sipctl.sweeps.store.Interrupted` or
    :class:`~sipctl.errors.ClusterLost`), as the end of its one line."""
    if err.path is None:
        return "; nothing was saved (the sweep had no --out)"
    return (f": {err.saved} of {err.total} runs are saved in {err.path}; run the same command with --resume "
            "to continue")


@contextlib.contextmanager
def _sigterm_as_interrupt(received: list[int]) -> Iterator[None]:
    """While inside, SIGTERM raises :class:`~sipctl.errors.Terminated` (a ``KeyboardInterrupt``)
    where the program is, so that it ends as after Ctrl-C (``finally`` blocks run: staging
    folders and temporary files are removed); ``received`` records it. Only where SIGTERM
    has its default action, in the main thread; the previous handler is restored."""
    if threading.current_thread() is not threading.main_thread() or \
            signal.getsignal(signal.SIGTERM) is not signal.SIG_DFL:
        yield
        return

    def handler(signum, _frame) -> None:
        received.append(signum)
        raise Terminated

    signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, signal.SIG_DFL)


COMMANDS = {"sweep": _sweep, "simulate": _simulate, "compare": _compare, "scenarios": _scenarios,
            "equilibria": _equilibria,
            "stability": _stability, "reproduce": _reproduce, "export": _export, "assess": _assess,
            "optimal": _optimal, "yardstick": _yardstick}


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
    """Warnings as one line on stderr: sipctl's own (:class:`~sipctl.errors.SipctlWarning`) as
    ``sipctl: warning: ...``, others (NumPy's RuntimeWarnings, say) with their category and place."""
    if issubclass(category, SipctlWarning):
        print(f"sipctl: warning: {message}", file=sys.stderr)
        return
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


@contextlib.contextmanager
def _quiet_dask(quiet: bool) -> Iterator[None]:
    """Dask's loggers silent inside (unless ``-v``): its client logs on stderr what it sees of a
    lost cluster (a scheduler it cannot reach again), which sipctl says in its one line."""
    if not quiet:
        yield
        return
    try:
        import distributed  # noqa: F401 - it sets its loggers' levels as it is imported
    except ImportError:  # the command says so in its own line
        yield
        return
    manager = logging.Logger.manager
    names = ["distributed", *(n for n in manager.loggerDict if n.startswith("distributed."))]
    levels = {n: logging.getLogger(n).level for n in names}
    for n in names:
        logging.getLogger(n).setLevel(logging.CRITICAL + 1)
    try:
        yield
    finally:
        for n, level in levels.items():
            logging.getLogger(n).setLevel(level)


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``sipctl`` with ``argv`` (default ``sys.argv[1:]``); return the exit code."""
    argv = list(sys.argv[1:] if argv is None else argv)
    real_stdout, real_showwarning, level = sys.stdout, warnings.showwarning, progress.verbosity()
    sys.stdout, warnings.showwarning = _Stdout(real_stdout), _one_line_warning
    logger_level = logger.level
    parser, terminated = None, []
    try:
        with warnings.catch_warnings(), _sigterm_as_interrupt(terminated):
            warnings.simplefilter("always", SipctlWarning)
            parser = build_parser()
            args = parser.parse_args(join_values(argv))
            progress.set_verbosity(args.verbosity)
            logger.setLevel(logging.WARNING if args.verbosity < progress.NORMAL else logging.INFO)
            with _quiet_dask(bool(getattr(args, "dask", None)) and args.verbosity <= progress.NORMAL):
                code = COMMANDS[args.command](args)
            sys.stdout.flush()  # a failing stdout is reported here, not at exit
            return code
    except (UsageError, ParameterError, OutputError, GeneratedCodeError) as err:
        if isinstance(err, StdoutError):
            _silence_stdout()
        text = str(err)
        if isinstance(err, ParameterError) and parser is not None:
            options = _options(parser, argv)
            marked = err.render(lambda name: options.get(name, name))
            text = marked if marked is not None else in_cli_terms(text, err.parameters, options)
        if isinstance(err, ClusterLost) and err.total is not None:
            text += _kept(err)
        print(f"sipctl: error: {text}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt as err:  # Ctrl-C, or SIGTERM (Terminated)
        if terminated or isinstance(err, Terminated):
            _interrupted(err, "terminated")
            return EXIT_TERMINATED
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
            _interrupted(err, "terminated" if terminated else "interrupted")
            return EXIT_TERMINATED if terminated else EXIT_INTERRUPTED
        if os.environ.get("SIPCTL_DEBUG"):
            raise
        print(f"sipctl: internal error: {type(err).__name__}: {err} (SIPCTL_DEBUG=1 shows the traceback)",
              file=sys.stderr)
        return EXIT_INTERNAL
    finally:  # a caller in the same process (the API, a test) gets its settings back
        sys.stdout, warnings.showwarning = real_stdout, real_showwarning
        progress.set_verbosity(level)
        logger.setLevel(logger_level)


def entry() -> int:
    """The ``sipctl`` program (its console script and ``python -m sipctl``): :func:`main` in a
    process of its own. No matplotlib backend is chosen: every figure draws on its own Agg canvas
    and is written to a file (:mod:`sipctl.plots.common`), so none is needed."""
    return main()


def _options(parser: argparse.ArgumentParser, argv: Sequence[str]) -> dict[str, str]:
    """The options of the command ``argv`` runs (its leaf parser), by Python setting."""
    node = parser
    for word in argv:
        sub = next((a for a in node._actions if isinstance(a, argparse._SubParsersAction)), None)
        if sub is None:
            break
        if word in sub.choices:
            node = sub.choices[word]
    return options_of(node)
