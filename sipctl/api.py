"""The Python API: one call per study, with the CLI's settings and the CLI's defaults.

Each function takes the same settings as its ``sipctl`` command, as keywords (flags with
``-`` written ``_``), and goes through the same resolver (:mod:`sipctl.run`), so
``sipctl.simulate("table1-2", t_final=20)`` is the run of
``sipctl simulate --scenario table1-2 --t-final 20``. Bad settings raise
:class:`sipctl.ParameterError` with the CLI's message. The deeper modules
(:mod:`sipctl.simulation`, :mod:`sipctl.sweeps`, ...) stay available for finer control.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from sipctl.trajectory import Trajectory


def simulate(scenario: str | None = None, *, config: str | Path | None = None,
             progress: Callable[[float], None] | None = None, **settings) -> Trajectory:
    """Simulate one closed-loop run of eq. (1): ``sipctl simulate`` as a function.

    ``scenario`` is a preset (``sipctl.scenarios()``: ``table1-1`` ... ``table1-6``,
    ``fig5-ida``, ``fig5-pd``, ``fig5-fl``); ``settings`` are the CLI's, as keywords:
    ``controller="pd"``, ``k=2``, ``q0=(pi/4, -pi/4)``, ``q_d=(0, 0)``,
    ``gains={"K_P": 30}`` (by name, missing ones from the defaults), ``t_final=20`` or
    ``"auto"``, ``dt``, ``integrator``, ``rtol``, ``atol``, ``settle_tol``, ... (see
    :mod:`sipctl.run`). ``config`` is a TOML file as for ``--config``; keywords win over it,
    and it wins over the scenario. ``progress(t)`` is called as the run advances.

    Returns the :class:`~sipctl.trajectory.Trajectory`: ``t``, ``q``, ``dq``, ``tau``, and
    ``reached``, ``settle_time``, ``rmse``, ``control_cost``, ``peak_torque``.
    """
    from sipctl import run

    if scenario is not None:
        settings = {**settings, "scenario": scenario}
    file = run.load_config(config) if config is not None else {}
    spec = run.resolve(settings, file)
    return run.execute(spec, progress)


def scenarios() -> list[dict]:
    """The paper's presets with their resolved parameters (``q_sv`` solved): what
    ``sipctl scenarios --json`` lists."""
    from sipctl.presets import list_scenarios

    return list_scenarios()
