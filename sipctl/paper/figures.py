"""Figs. 2 and 3 as the paper draws them: the data (equilibria of eq. (2) over the torque and
the stiffness; stability of the vertical over ``k x K_P``) and the figure, for ``sipctl
equilibria --plot``, ``sipctl stability --plot`` and ``sipctl reproduce``."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from sipctl.model import equilibrium
from sipctl.model import stability as analysis
from sipctl.model.catalogue import catalogue
from sipctl.params import PhysicalParams
from sipctl.plots.analysis import equilibria_figure, stability_figure
from sipctl.plots.common import save
from sipctl.presets import fig3_K_B

TAU_RANGE = (-12.0, 12.0, 97)  # Fig. 2a sweep, N m
K_RANGE = (0.2, 5.0, 73)  # Fig. 2b sweep, N m
FIG3_K = np.linspace(0.25, 4.5, 18)
FIG3_KP = np.linspace(0.0, 40.0, 21)


def equilibria_data(params: PhysicalParams, tau: float = 0.0, tau_range=TAU_RANGE, k_range=K_RANGE,
                    box: tuple[float, float] = equilibrium.DEFAULT_BOX,
                    progress: Callable[[int, int], None] | None = None):
    """The two sweeps of Fig. 2: over ``tau`` at ``params.k``, over ``k`` at ``tau``;
    ``progress(done, total)`` counts the Newton iterations of both."""
    first = (lambda d, n: progress(d, 2 * n)) if progress else None
    second = (lambda d, n: progress(n + d, 2 * n)) if progress else None
    by_tau = equilibrium.sweep_by_value(params, "tau", np.linspace(*tau_range), box=box, progress=first)
    by_k = equilibrium.sweep_by_value(params, "k", np.linspace(*k_range), tau=tau, box=box, progress=second)
    return by_tau, by_k


def figure2(params: PhysicalParams, path: str | Path, tau: float = 0.0,
            box: tuple[float, float] = equilibrium.DEFAULT_BOX,
            progress: Callable[[int, int], None] | None = None, data: tuple | None = None) -> Path:
    """Fig. 2 for ``params`` (panel a at ``params.k``, panel b at torque ``tau``); ``data``:
    :func:`equilibria_data`'s sweeps if already computed."""
    by_tau, by_k = equilibria_data(params, tau, box=box, progress=progress) if data is None else data
    return save(equilibria_figure(by_tau, params.k, by_k, tau, box), path)


def table1_gains(K_B: float) -> list[tuple[float, float, str]]:
    """Table I's ``(k, K_P)`` at this ``K_B`` (the catalogue's IDA-PBC defaults), as Fig. 3 marks them."""
    info = catalogue().controller("ida-pbc")
    i_b, i_p = info.gain_names.index("K_B"), info.gain_names.index("K_P")
    return [(row.k, row.values[i_p], f"Table I, k = {row.k:g}") for row in info.defaults
            if row.values[i_b] == K_B]


def figure3(params: PhysicalParams, K_B: float | None, path: str | Path, K_V: float | None = None) -> Path:
    """Fig. 3 at ``K_B`` (``None``: :func:`fig3_K_B`), with Table I's gains marked where they
    have this ``K_B``."""
    K_B = fig3_K_B() if K_B is None else K_B
    smap = analysis.stability_map(params, K_B, FIG3_K, FIG3_KP, K_V=K_V)
    return save(stability_figure(smap, table1_gains(K_B)), path)
