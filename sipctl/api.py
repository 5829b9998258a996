"""The Python API: one call per study, with the CLI's settings and the CLI's defaults.

Each function takes the same settings as its ``sipctl`` command, as keywords (flags with
``-`` written ``_``), and goes through the same resolver (:mod:`sipctl.settings`), so
``sipctl.simulate("table1-2", t_final=20)`` is the run of
``sipctl simulate --scenario table1-2 --t-final 20``. Bad settings raise
:class:`sipctl.ParameterError` naming the Python setting (``t_final``; the CLI says
``t-final``). The deeper modules (:mod:`sipctl.simulation`, :mod:`sipctl.sweeps`, ...) stay
available for finer control.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

from sipctl.angles import (
    parse_angles,
    parse_grid,
    parse_integer,
    parse_limit,
    parse_number,
    parse_pair,
    split_values,
)
from sipctl.errors import DomainWarning, ParameterError
from sipctl.metrics import PAPER_HORIZON_S, SETTLE_TOL
from sipctl.sweeps import STUDY_CONTROLLERS, TORQUE_BUDGETS

if TYPE_CHECKING:
    from sipctl.comparison import Comparison
    from sipctl.model.equilibrium import Equilibrium
    from sipctl.simulation.trajectory import Trajectory
    from sipctl.sweeps.basin_of_attraction import BasinResult
    from sipctl.sweeps.gain_map import GainMap
    from sipctl.sweeps.plant_mismatch import RobustnessResult
    from sipctl.sweeps.sampled import DelayMarginResult, NoiseResult
    from sipctl.sweeps.torque_budget import BudgetResult


def simulate(scenario: str | None = None, *, config: str | Path | None = None,
             progress: Callable[[float], None] | None = None, **settings) -> Trajectory:
    """Simulate one closed-loop run of eq. (1): ``sipctl simulate`` as a function.

    ``scenario`` is a preset (``sipctl.scenarios()``: ``table1-1`` ... ``table1-6``,
    ``fig5-ida``, ``fig5-pd``, ``fig5-fl``); ``settings`` are the CLI's, as keywords:
    ``controller="pd"`` (or a :class:`sipctl.Law`, or a callable ``tau(t, x)``), ``k=2``,
    ``q0=(pi/4, -pi/4)``, ``q_d=(0, 0)``, ``gains={"K_P": 30}`` (by name, missing ones from the
    defaults), ``t_final=20`` or ``"auto"``, ``dt``, ``integrator``, ``rtol``, ``atol``,
    ``settle_tol``, ... (see :mod:`sipctl.settings`); ``model="pcc-tip"`` (a member of the family of
    models, issue 21) runs that member's open loop (``controller="none"``, ``q0`` with its ``n``
    angles, on SciPy's Radau). ``config`` is a TOML file as for
    ``--config``; keywords win over it, and it wins over the scenario. ``progress(t)`` is called
    as the run advances.

    Returns the :class:`~sipctl.simulation.trajectory.Trajectory`: ``t``, ``q``, ``dq``, ``tau``,
    and ``reached``, ``settle_time``, ``rmse``, ``control_cost``, ``peak_torque``.
    """
    from sipctl import settings as run

    if scenario is not None:
        settings = {**settings, "scenario": scenario}
    file = run.load_config(config) if config is not None else {}
    spec = run.resolve(settings, file)
    return run.execute(spec, progress)


def compare(runs, *, t_final: float | str | None = None) -> Comparison:
    """Several runs side by side (Fig. 5 compares three controllers): ``sipctl compare RUN ...``.
    Each run is a :class:`~sipctl.simulation.trajectory.Trajectory`, a run file (``.csv`` or
    ``.npz`` with its ``.params.json``, from ``sipctl simulate --out`` or ``Trajectory.save``) or
    a spec ``SCENARIO[:CONTROLLER]`` (``fig5-pd``, ``table1-2:pd``), simulated to ``t_final``
    (default: the preset's horizon). Returns the :class:`~sipctl.comparison.Comparison`:
    ``rows()`` (the figures of merit), ``to_dict()``, ``plot()``."""
    from sipctl.comparison import compare as gather

    return gather(runs, t_final)


def scenarios() -> list[dict]:
    """The paper's presets with their resolved parameters (``q_sv`` solved): what
    ``sipctl scenarios --json`` lists."""
    from sipctl.presets import list_scenarios

    return list_scenarios()


def _physical(settings: dict, command: str):
    """:class:`PhysicalParams` from the ``m l D g beta k`` of ``settings``; any other key is
    refused with ``command``'s name."""
    from sipctl import settings as run

    unknown = sorted(set(settings) - set(run.PHYSICAL))
    if unknown:
        raise ParameterError(f"{command}: unknown setting {unknown[0]!r}", unknown[0])
    return run.physical_params(settings)


def equilibria(*, tau: float | str = 0.0, box: tuple | str | None = None, model: str | None = None,
               **physical) -> list[Equilibrium]:
    """Every equilibrium of eq. (2) at torque ``tau`` in the box ``|theta0| <= box[0]``,
    ``|theta1| <= box[1]`` (default 4 pi, 8 pi), with its stability: ``sipctl equilibria``.
    ``physical``: ``m l D g beta k``. ``model``: a member of the family of models (issue 21,
    ``"pcc-tip"``, ...; default the paper's), its box one bound per angle (default
    :func:`sipctl.model.equilibrium.default_box`). The Newton start grid scales with the box (a
    box it cannot cover is refused); a box beyond the quadrature's verified domain gets a
    :class:`~sipctl.errors.DomainWarning`."""
    from sipctl.model import equilibrium, generated
    from sipctl.model.catalogue import model as find_model

    info = find_model(model)
    params = _physical(physical, "equilibria")
    if box is None:
        box = equilibrium.default_box(info)
    elif info.member:  # one bound per angle
        box = parse_angles(box, "box", info.configuration, info.name)
    else:  # the paper's model: two numbers, as ever
        box = parse_pair(box, "box")
    starts = equilibrium.start_grid(box)  # refuses a box it cannot cover
    domain = dict(info.domain) if info.member else generated.verified_domain()
    bounds = [domain.get(name, math.inf) for name in info.configuration]
    if any(b > d + 1e-9 for b, d in zip(box, bounds, strict=True)):
        shown = ", ".join(f"|{name}| <= {d:.4g}" for name, d in zip(info.configuration, bounds, strict=True))
        warnings.warn(f"the box goes beyond the quadrature's verified domain ({shown}); model error there up "
                      f"to about {domain.get('error_outside', 'unknown')}", DomainWarning, stacklevel=2)
    return equilibrium.find_equilibria(params, parse_number(tau, "tau"), box, starts, info)


def stability(*, KB: float | str | None = None, KP: float | str | None = None, KV: float | str | None = None,
              model: str | None = None, **physical) -> dict:
    """Eq. (3)'s open-loop threshold and the exact closed-loop bound on ``K_P`` of IDA-PBC (21)
    at ``K_B`` (Sec. III-A, Fig. 3); with ``KP``, whether that gain stabilises, by the bound
    and by the eigenvalues of (23): ``sipctl stability``. ``KB``, ``KV`` default to Table I's
    ``k = 1`` row (the catalogue's first IDA-PBC defaults). ``model``: a member of the family of
    models (issue 21): its threshold, its IDA-PBC's boundary at ``q_d = 0`` and eigenvalues."""
    from sipctl.model.catalogue import model as find_model
    from sipctl.model.stability import stability_report

    info = find_model(model)
    params = _physical(physical, "stability")
    return stability_report(params, _optional(KB, "KB"), _optional(KP, "KP"), _optional(KV, "KV"),
                            info=info)


def sweep_gains(*, k_range=(0.5, 5.0), kp_range=(0.0, 40.0), grid=(60, 60), KB: float | str | None = None,
                KV: float | str | None = None, **physical) -> GainMap:
    """Fig. 3 as a map: stability of the upright closed loop over ``k x K_P`` from the
    eigenvalues of (23), beside the exact boundary: ``sipctl sweep gains``."""
    import numpy as np

    from sipctl import limits
    from sipctl.sweeps.gain_map import GAIN_MAP_BYTES_PER_POINT, gains

    params = _physical(physical, "sweep gains")
    nk, npp = parse_grid(grid)
    limits.check_points(float(nk) * float(npp), GAIN_MAP_BYTES_PER_POINT, "a gain map")  # before the grid
    (k0, k1), (p0, p1) = parse_pair(k_range, "k_range"), parse_pair(kp_range, "kp_range")
    return gains(np.linspace(k0, k1, nk), np.linspace(p0, p1, npp), K_B=_optional(KB, "KB"),
                 K_V=_optional(KV, "KV"), params=params)


def _optional(value, name: str) -> float | None:
    return None if value is None else parse_number(value, name)


def _check_resume(out, resume: bool) -> None:
    """``resume`` continues the file of ``out``: it needs one."""
    if resume and out is None:
        raise ParameterError("resume continues the file of out: give out", "resume", "out")


def _sweep_spec(settings: dict, t_final, settle_tol, out, resume: bool, dask: str | None = None):
    from sipctl import settings as run
    from sipctl.laws import Law, PythonLaw, shipment

    _check_resume(out, resume)
    spec = run.resolve({**settings, "t_final": t_final})
    if isinstance(spec.law, PythonLaw):
        raise ParameterError("sweeps run their batches in generated code: write the controller as a "
                             "sipctl.laws.Law, not a Python callable", "controller")
    if dask and isinstance(spec.law, Law):
        shipment(spec.law)  # the workers load it from its file or module: one made in Python is refused
    elif dask and spec.law is not None:
        raise ParameterError(f"dask workers run generated laws, not {spec.controller}", "dask")
    if spec.t_final == "auto":
        raise ParameterError("sweeps need a number for t_final, not 'auto'", "t_final")
    return spec, parse_number(settle_tol, "settle_tol")


def sweep_basin(*, grid=(100, 100), th0_range=("-2*pi", "2*pi"), th1_range=("-6*pi", "6*pi"),
                t_final: float | str = PAPER_HORIZON_S, settle_tol: float | str = SETTLE_TOL,
                out: str | Path | None = None, resume: bool = False, force: bool = False,
                progress: Callable[[int, int], None] | None = None, dask: str | None = None,
                **settings) -> BasinResult:
    """Basin of attraction of ``q_d``: a ``grid`` of starts at rest over ``th0_range x
    th1_range``, each a success when it settles within ``settle_tol`` by ``t_final``:
    ``sipctl sweep basin``. ``settings``: the controller, its gains, the physical parameters,
    ``q_d``, ``dt``, ``rtol``, ``atol``, as for :func:`simulate`, and ``early_stop`` (default
    True; ``--no-early-stop``): stop the runs certified to stay settled
    (:mod:`sipctl.simulation.certificate`), with the same reached, settling time and status."""
    from sipctl.sweeps.basin_of_attraction import basin

    if "q0" in settings:
        raise ParameterError("sweep basin: the starts come from grid and the ranges, not q0", "q0")
    spec, tol = _sweep_spec({**settings, "force": force}, t_final, settle_tol, out, resume, dask)
    from sipctl.angles import warn_if_degrees

    for name, r in (("th0_range", th0_range), ("th1_range", th1_range)):
        warn_if_degrees(name, parse_pair(r, name))
    return basin(spec.make_controller(), spec.params, grid=parse_grid(grid),
                 th0_range=parse_pair(th0_range, "th0_range"), th1_range=parse_pair(th1_range, "th1_range"),
                 q_d=spec.q_d, t_final=spec.t_final, tol=tol, rtol=spec.rtol, atol=spec.atol,
                 dt_out=spec.dt, out=out, resume=resume, force=force, progress=progress, dask=dask,
                 early_stop=spec.early_stop)


def sweep_robustness(*, spread: float | str = 0.1, n: int | str = 200, seed: int | str = 0,
                     t_final: float | str = PAPER_HORIZON_S, settle_tol: float | str = SETTLE_TOL,
                     out: str | Path | None = None, resume: bool = False, force: bool = False,
                     progress: Callable[[int, int], None] | None = None, dask: str | None = None,
                     **settings) -> RobustnessResult:
    """Monte-Carlo over ``n`` plants with ``m, D, k, beta`` perturbed by up to ``spread``
    (relative) while the controller keeps the nominal model; each run a success when it
    settles within ``settle_tol`` by ``t_final``: ``sipctl sweep robustness``. ``q0``
    defaults to the nominal plant's left equilibrium (Fig. 5); other settings as for
    :func:`simulate`."""
    from sipctl.sweeps.plant_mismatch import robustness

    given_q0 = settings.get("q0") is not None
    spec, tol = _sweep_spec({**settings, "force": force}, t_final, settle_tol, out, resume, dask)
    count = parse_integer(n, "n", minimum=1)
    rng_seed = parse_integer(seed, "seed", minimum=0, maximum=2**64 - 1)
    return robustness(spec.make_controller(), spec.params, spread=parse_number(spread, "spread"),
                      n=count, seed=rng_seed, q0=spec.q0 if given_q0 else None, q_d=spec.q_d,
                      t_final=spec.t_final, tol=tol, rtol=spec.rtol, atol=spec.atol, dt_out=spec.dt,
                      out=out, resume=resume, force=force, progress=progress, dask=dask)


def _study_settings(settings: dict, command: str, extra: tuple[str, ...] = ()) -> tuple:
    """``(params, q_d, dt, rtol, atol)`` of a study over several controllers: the physical
    parameters, ``q_d``, ``dt``, ``rtol``, ``atol`` (and the keys ``extra``, read by the
    caller); anything else (a gain, a controller) refused with ``command``'s name."""
    from sipctl import settings as run

    settings = {k: v for k, v in settings.items() if k not in extra}
    unknown = sorted(set(settings) - {*run.PHYSICAL, "q_d", "qd", "dt", "rtol", "atol", "force"})
    if unknown:
        raise ParameterError(f"{command}: unknown setting {unknown[0]!r} (each controller runs with its "
                             "paper gains; for others give sipctl.model.catalogue.controller(name, gains))",
                             unknown[0])
    spec = run.resolve(settings)
    return spec.params, spec.q_d, spec.dt, spec.rtol, spec.atol


def sweep_budget(*, controllers=STUDY_CONTROLLERS, tau_max=TORQUE_BUDGETS,
                 grid=(11, 11), th0_range=("-2*pi", "2*pi"), th1_range=("-6*pi", "6*pi"),
                 t_final: float | str = PAPER_HORIZON_S, settle_tol: float | str = SETTLE_TOL,
                 out: str | Path | None = None, resume: bool = False, force: bool = False,
                 progress: Callable[[int, int], None] | None = None, dask: str | None = None,
                 **settings) -> BudgetResult:
    """How much torque each controller needs: the basin of attraction of ``q_d`` on a ``grid``
    of starts at rest, per controller and actuator limit in ``tau_max`` [N m] (``inf``: none):
    ``sipctl sweep budget``. ``controllers``: names (``ida-pbc``, ``pd``, ``fl``, ``lqr``),
    :class:`sipctl.Law` objects, or controllers with gains of one's own
    (``sipctl.model.catalogue.controller("pd", {"K_P": 5})``). ``settings``: the physical
    parameters, ``q_d``, ``dt``, ``rtol``, ``atol``."""
    from sipctl.sweeps.torque_budget import budget

    _check_resume(out, resume)
    params, q_d, dt, rtol, atol = _study_settings({**settings, "force": force}, "sweep budget")
    return budget(controllers, params, tau_max=tau_max, grid=parse_grid(grid),
                  th0_range=parse_pair(th0_range, "th0_range"), th1_range=parse_pair(th1_range, "th1_range"),
                  q_d=q_d, t_final=parse_number(t_final, "t_final"),
                  tol=parse_number(settle_tol, "settle_tol"), rtol=rtol, atol=atol, dt_out=dt, out=out,
                  resume=resume, force=force, progress=progress, dask=dask)


def _study_sensor(settings: dict, rate, allowed: tuple[str, ...]):
    """The :class:`~sipctl.simulation.sensors.Sensor` of a sampled study from its sensor
    settings (``allowed`` of them), the ideal one when none are given."""
    from sipctl import settings as run
    from sipctl.simulation.sensors import Sensor

    given = {k: settings[k] for k in allowed if settings.get(k) is not None}
    return run._sensor(given, rate) or Sensor()


def sweep_delay(*, controllers=STUDY_CONTROLLERS, q0=None, control_rate: float | str = 200.0,
                d_max: float | str = 0.2, resolution: float | str = 1e-3,
                t_final: float | str = PAPER_HORIZON_S, settle_tol: float | str = SETTLE_TOL,
                out: str | Path | None = None, resume: bool = False, force: bool = False,
                progress: Callable[[int, int], None] | None = None, workers: int | str = 1,
                dask: str | None = None, **settings) -> DelayMarginResult:
    """The delay margin of each controller from each start ``q0`` (one pair, or a list of them;
    default: Table I's three starts): the largest sensor delay at which the run, its law at
    ``control_rate`` Hz, still settles, by bisection on ``[0, d_max]`` to ``resolution``:
    ``sipctl sweep delay``. ``settings``: the physical parameters (``tau_max`` included),
    ``q_d``, ``dt``, ``rtol``, ``atol``, and the sensor's other settings (``noise_std``,
    ``seed``, ``quantize``, ``velocity_filter``, ``velocity_cutoff``)."""
    from sipctl.sweeps.sampled import delay_margin

    _check_resume(out, resume)
    if "delay" in settings:
        raise ParameterError("sweep delay: the delay is what it varies (up to d_max)", "delay", "d_max")
    from sipctl.settings import SENSOR_KEYS

    sensor_keys = tuple(k for k in SENSOR_KEYS if k != "delay")
    params, q_d, dt, rtol, atol = _study_settings({**settings, "force": force}, "sweep delay", sensor_keys)
    rate = parse_number(control_rate, "control_rate")
    starts = None
    if q0 is not None:
        def is_pair(p) -> bool:  # "a b" or (a, b): one start, not a number of one
            return (isinstance(p, str) and len(p.replace(",", " ").split()) > 1) or (
                not isinstance(p, str) and hasattr(p, "__len__"))

        from sipctl.model.equilibrium import side_equilibrium
        from sipctl.presets import Q_SV

        def is_start(p) -> bool:
            return is_pair(p) or (isinstance(p, str) and p.strip().lower() == Q_SV)

        pairs = list(q0) if not isinstance(q0, str) and all(is_start(p) for p in q0) and len(q0) else [q0]

        starts = []
        for p in pairs:
            if isinstance(p, str) and p.strip().lower() == Q_SV:
                starts.append((tuple(side_equilibrium(params)), Q_SV))
            else:
                q = parse_pair(p, "q0")
                starts.append((q, f"[{q[0]:.6g}, {q[1]:.6g}]"))
        if len({t for _, t in starts}) < len(starts):  # labels that round alike: the numbers in full
            starts = [(q, t if t == Q_SV else f"[{q[0]!r}, {q[1]!r}]") for q, t in starts]
    return delay_margin(controllers, params, starts=starts, control_rate=rate,
                        sensor=_study_sensor(settings, rate, sensor_keys),
                        d_max=parse_number(d_max, "d_max"), resolution=parse_number(resolution, "resolution"),
                        q_d=q_d, t_final=parse_number(t_final, "t_final"),
                        tol=parse_number(settle_tol, "settle_tol"), rtol=rtol, atol=atol, dt_out=dt,
                        out=out, resume=resume, force=force, progress=progress,
                        workers=parse_integer(workers, "workers", minimum=1), dask=dask)


def sweep_noise(*, controllers=STUDY_CONTROLLERS, q0=None, n: int | str = 20,
                control_rate: float | str = 200.0, t_final: float | str = PAPER_HORIZON_S,
                settle_tol: float | str = SETTLE_TOL, out: str | Path | None = None, resume: bool = False,
                force: bool = False,
                progress: Callable[[int, int], None] | None = None, workers: int | str = 1,
                dask: str | None = None, **settings) -> NoiseResult:
    """Success rate and final error of each controller over ``n`` noise draws from ``q0``
    (default: the left equilibrium, Fig. 5), the law at ``control_rate`` Hz behind a sensor
    with noise ``noise_std`` (default 0.01 rad on the angles) seeded ``seed``, ``seed + 1``,
    ...: ``sipctl sweep noise``. ``settings``: the physical parameters, ``q_d``, ``dt``,
    ``rtol``, ``atol``, and the sensor's (``noise_std``, ``seed``, ``quantize``, ``delay``,
    ``velocity_filter``, ``velocity_cutoff``)."""
    from sipctl.settings import SENSOR_KEYS
    from sipctl.sweeps.sampled import noise

    _check_resume(out, resume)
    params, q_d, dt, rtol, atol = _study_settings({**settings, "force": force}, "sweep noise", SENSOR_KEYS)
    rate = parse_number(control_rate, "control_rate")
    given = {"noise_std": (0.01, 0.01), **{k: v for k, v in settings.items() if v is not None}}
    sensor = _study_sensor(given, rate, SENSOR_KEYS)
    return noise(controllers, params, q0=None if q0 is None else parse_pair(q0, "q0"), sensor=sensor,
                 n=parse_integer(n, "n", minimum=1), seed=sensor.seed, control_rate=rate, q_d=q_d,
                 t_final=parse_number(t_final, "t_final"), tol=parse_number(settle_tol, "settle_tol"),
                 rtol=rtol, atol=atol, dt_out=dt, out=out, resume=resume, force=force, progress=progress,
                 workers=parse_integer(workers, "workers", minimum=1), dask=dask)


def optimal(scenario: str | None = None, *, t_final: float | str = 10.0, intervals: int | str = 50,
            objective: str = "effort", warm="line", q_max=None, refine: bool = True,
            shooting: bool = True, substeps: int | str = 1, progress: Callable[[str], None] | None = None,
            **settings):
    """The open-loop optimal swing-up from the start of ``scenario`` (or ``q0``, ``dq0``) to
    ``q_d`` at rest in ``t_final`` seconds, with ``|tau| <= tau_max``: ``sipctl optimal``
    (:func:`sipctl.ocp.collocation.optimal`). ``settings``: the physical parameters,
    ``q0``, ``dq0``, ``q_d``."""
    from sipctl import settings as run
    from sipctl.ocp.collocation import optimal as solve

    allowed = {*run.PHYSICAL, "q0", "dq0", "q_d", "qd", "force"}
    unknown = sorted(set(settings) - allowed)
    if unknown:
        raise ParameterError(f"optimal: unknown setting {unknown[0]!r}", unknown[0])
    given = {k: v for k, v in settings.items() if v is not None}
    if scenario is not None:
        given["scenario"] = scenario
    spec = run.resolve(given)
    return solve(spec.params, q0=spec.q0, dq0=spec.dq0, q_d=spec.q_d,
                 t_final=parse_number(t_final, "t_final"),
                 intervals=parse_integer(intervals, "intervals", minimum=1), objective=objective, warm=warm,
                 q_max=None if q_max is None else parse_pair(q_max, "q_max"), refine=refine,
                 shooting=shooting, substeps=parse_integer(substeps, "substeps", minimum=1),
                 progress=progress)


def yardstick(*, k: float | str = 1.0, t_final: float | str | None = None, tau_grid=None, controllers=None,
              intervals: int | str | None = None, substeps: int | str | None = None, pareto: bool = True,
              pareto_horizons=None, pareto_tau=None, workers: int | str = 1,
              out: str | Path | None = None, progress: Callable[[str], None] | None = None):
    """The optimum beside the controllers over Table I's starts and a grid of actuator limits,
    and the Pareto front of the optimal effort against the horizon: ``sipctl yardstick``
    (:func:`sipctl.ocp.yardstick.yardstick`, whose defaults the ``None`` here stand for)."""
    from sipctl.ocp import yardstick as ys

    t_final = ys.T_FINAL if t_final is None else t_final
    tau_grid = ys.TAU_GRID if tau_grid is None else tau_grid
    intervals = ys.INTERVALS if intervals is None else intervals
    substeps = ys.SUBSTEPS if substeps is None else substeps
    pareto_horizons = ys.PARETO_HORIZONS if pareto_horizons is None else pareto_horizons
    pareto_tau = ys.PARETO_TAU if pareto_tau is None else pareto_tau

    def numbers(values, name: str) -> tuple:
        return tuple(parse_limit(v, name) for v in split_values(values))

    return ys.yardstick(k=parse_number(k, "k"), t_final=parse_number(t_final, "t_final"),
                        tau_grid=numbers(tau_grid, "tau_grid"),
                        controllers=ys.CONTROLLERS if controllers is None else tuple(controllers),
                        intervals=parse_integer(intervals, "intervals", minimum=4),
                        substeps=parse_integer(substeps, "substeps", minimum=1, maximum=64), pareto=pareto,
                        pareto_horizons=tuple(v for v in numbers(pareto_horizons, "pareto_horizons")),
                        pareto_tau=numbers(pareto_tau, "pareto_tau"),
                        workers=parse_integer(workers, "workers", minimum=1), out_dir=out, progress=progress)


def reproduce(out: str | Path = "results", *, t_final: float | str = PAPER_HORIZON_S, dt: float | str = 0.01,
              rtol: float | str | None = None, integrator: str | None = None, study: str = "standard",
              yardstick: bool = False, workers: int | str | None = None,
              progress: Callable[[str], None] | None = None):
    """Table I and Fig. 5 to the horizon, Figs. 2-5 and ``out/report.md`` with the Sec. IV-C
    study: ``sipctl reproduce`` (:func:`sipctl.paper.reproduce.reproduce`); ``rtol`` is also
    ``atol``, ``workers`` (default: every core) runs the yardstick's solves."""
    from sipctl import settings as run
    from sipctl.paper.reproduce import reproduce as run_all
    from sipctl.sweeps.sampled import default_workers

    rtol = run.DEFAULTS["rtol"] if rtol is None else rtol
    integrator = run.DEFAULTS["integrator"] if integrator is None else integrator
    t_final, dt, rtol = (parse_number(v, n) for v, n in ((t_final, "t_final"), (dt, "dt"), (rtol, "rtol")))
    run.resolve({"t_final": t_final, "dt": dt, "rtol": rtol, "integrator": integrator})  # checked as a run's
    workers = default_workers() if workers is None else parse_integer(workers, "workers", minimum=1)
    return run_all(out, t_final=t_final, dt=dt, integrator=integrator, rtol=rtol, study=study,
                   yardstick=yardstick, workers=workers, progress=progress)


def assess(out: str | Path | None = "assessment", *, k: float | str = 1.0, tau_max=None, control_rate=None,
           delay=None, noise_std=None, seed=None, quantize=None, t_final: float | str = PAPER_HORIZON_S,
           controllers=STUDY_CONTROLLERS, budget_grid=(7, 7), studies: bool = True, workers: int | str = 1,
           progress: Callable[[str], None] | None = None):
    """The four controllers under ideal and realistic conditions, with the budget and delay
    studies: ``sipctl assess`` (:func:`sipctl.paper.assessment.assess`). The realistic set's
    ``tau_max``, ``control_rate``, ``delay``, ``noise_std``, ``seed``, ``quantize`` default
    (``None``) to :data:`sipctl.paper.assessment.REALISTIC`'s, as on the command line."""
    from sipctl.paper.assessment import REALISTIC, check_conditions
    from sipctl.paper.assessment import assess as run_all

    real = REALISTIC.settings()
    given = {"tau_max": tau_max, "control_rate": control_rate, "noise_std": noise_std, "seed": seed,
             "quantize": quantize, "delay": delay}
    realistic = check_conditions(**{n: real.get(n) if v is None else v for n, v in given.items()})
    return run_all(out, k=parse_number(k, "k"), realistic=realistic, t_final=parse_number(t_final, "t_final"),
                   controllers=tuple(controllers), studies=studies,
                   budget_grid=parse_grid(budget_grid, "budget_grid"),
                   workers=parse_integer(workers, "workers", minimum=1), progress=progress)
