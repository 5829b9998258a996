"""The paper's simulation presets: Table I (tests 1-6, Fig. 4) and Fig. 5 (the comparison).

Table I: ``k = 1`` with ``K_B, K_P, K_V = 10, 25, 1`` and ``k = 2`` with ``10, 1, 0.1``, each
from ``[pi/4, -pi/4]``, from ``q_sv`` and from ``[2 pi, -6 pi]``; ``q_d = 0`` throughout (Sec.
IV-A). ``q_sv`` is the side equilibrium of eq. (2) at ``tau = 0`` on the branch with
``theta0 < 0``, found numerically for the scenario's ``k``
(:func:`sipctl.model.equilibrium.side_equilibrium`). Fig. 5: ``k = 1``, start at that equilibrium,
IDA-PBC with the Table I gains, PD (``K_P = 3, K_D = 0.01``) and FL (``phi_P = phi_D = 1``),
Sec. IV-B.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field
from functools import cache

from sipctl.errors import ParameterError
from sipctl.metrics import PAPER_HORIZON_S
from sipctl.model import generated
from sipctl.model.catalogue import catalogue
from sipctl.model.equilibrium import side_equilibrium
from sipctl.params import PhysicalParams

Q_SV = "q_sv"  # marker: start at the side equilibrium of eq. (2) for the scenario's k


def paper_gains(controller: str, k: float) -> tuple[float, ...]:
    """The gains the paper runs ``controller`` with at stiffness ``k``: the catalogue's defaults
    (Table I's rows for IDA-PBC, Sec. IV-B's gains for PD and FL)."""
    return catalogue().controller(controller).default_gains(k)


def fig3_K_B() -> float:
    """The ``K_B`` of the paper's Fig. 3: Table I's (the catalogue's first IDA-PBC defaults)."""
    return catalogue().controller("ida-pbc").default_gain("K_B")


@dataclass(frozen=True)
class Scenario:
    """One preset: controller, stiffness, start (angles or :data:`Q_SV`), gains, and its horizon
    (the paper's runs: :data:`sipctl.metrics.PAPER_HORIZON_S`, by which every one settles)."""

    name: str
    description: str
    figure: str
    controller: str
    k: float
    q0: tuple[float, float] | str
    gains: tuple[float, ...]
    q0_text: str = ""
    extra: dict = field(default_factory=dict)
    t_final: float = PAPER_HORIZON_S

    def start(self, params: PhysicalParams | None = None) -> tuple[float, float]:
        """The start configuration; ``q_sv`` is solved for (``params``' other values, this ``k``)."""
        if self.q0 != Q_SV:
            return self.q0  # type: ignore[return-value]
        base = params.to_dict() if params is not None else {}
        return q_sv(PhysicalParams(**{**base, "k": self.k}))

    def named_gains(self) -> dict[str, float]:
        """The preset's gains by name (``{"K_B": 10, "K_P": 25, "K_V": 1}``)."""
        return dict(zip(catalogue().controller(self.controller).gain_names, self.gains, strict=True))

    def settings(self) -> dict:
        """The run settings this preset fixes (keys as in :mod:`sipctl.settings`)."""
        return {"controller": self.controller, "k": self.k, "q0": self.q0, "qd": (0.0, 0.0),
                "gains": self.named_gains(), "t_final": self.t_final}

    def to_dict(self) -> dict:
        q0 = self.start()
        return {"name": self.name, "description": self.description, "figure": self.figure,
                "controller": self.controller, "k": self.k, "q0": list(q0),
                "q0_text": self.q0_text, "q_d": [0.0, 0.0], "gains": self.named_gains(),
                "t_final": self.t_final}


@cache
def q_sv(params: PhysicalParams) -> tuple[float, float]:
    """``q_sv`` for ``params``: :func:`sipctl.model.equilibrium.side_equilibrium`, remembered in this
    process and on disk next to the compiled library (``side_equilibria.json``, keyed by the
    generated code's hash and the parameters), since the multi-start search costs about half a
    second and every ``table1-2``-like run needs it."""
    path = generated.cache_dir() / generated.manifest()["content_hash"][:16] / "side_equilibria.json"
    key = json.dumps(list(params.vector()))
    try:
        known = json.loads(path.read_text())
    except (OSError, ValueError):
        known = {}
    hit = known.get(key) if isinstance(known, dict) else None
    if isinstance(hit, list) and len(hit) == 2 and all(isinstance(v, float) for v in hit):
        return hit[0], hit[1]
    known = known if isinstance(known, dict) else {}
    theta = side_equilibrium(params)
    try:  # best effort, atomic: a read-only or shared cache only costs the search again
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(json.dumps({**known, key: list(theta)}))
        os.replace(tmp, path)
    except OSError:
        pass
    return theta


TABLE1 = tuple(f"table1-{i}" for i in range(1, 7))  # the presets of Table I (Fig. 4), in order
FIG5 = ("fig5-ida", "fig5-pd", "fig5-fl")  # the presets of Fig. 5 and Sec. IV-C
# Table I's starts, each with its text (Sec. IV-A)
TABLE1_STARTS = (((math.pi / 4, -math.pi / 4), "[pi/4, -pi/4]"), (Q_SV, "q_sv"),
                 ((2 * math.pi, -6 * math.pi), "[2*pi, -6*pi]"))


def _table1() -> list[Scenario]:
    out = []
    for row, (k, letters) in enumerate([(1.0, "adbecf"), (2.0, "gjhkil")]):
        gains = paper_gains("ida-pbc", k)
        for i, (q0, text) in enumerate(TABLE1_STARTS):
            test = 3 * row + i + 1
            fig = f"Fig. 4{letters[2 * i]},4{letters[2 * i + 1]}"
            out.append(Scenario(f"table1-{test}", f"Table I test {test}: IDA-PBC, k = {k:g}, start {text}",
                                fig, "ida-pbc", k, q0, gains, text))
    return out


def _fig5() -> list[Scenario]:
    return [
        Scenario("fig5-ida", "Fig. 5 comparison: IDA-PBC (Table I gains), k = 1, start q_sv",
                 "Sec. IV-C", "ida-pbc", 1.0, Q_SV, paper_gains("ida-pbc", 1.0), "q_sv"),
        Scenario("fig5-pd", "Fig. 5a,5b: PD (K_P = 3, K_D = 0.01), k = 1, start q_sv",
                 "Fig. 5a,5b", "pd", 1.0, Q_SV, paper_gains("pd", 1.0), "q_sv"),
        Scenario("fig5-fl", "Fig. 5c,5d: collocated FL (phi_P = phi_D = 1), k = 1, start q_sv",
                 "Fig. 5c,5d", "fl", 1.0, Q_SV, paper_gains("fl", 1.0), "q_sv"),
    ]


@cache
def scenarios() -> dict[str, Scenario]:
    """Every preset by name: Table I's six tests, then Fig. 5's three runs."""
    return {s.name: s for s in [*_table1(), *_fig5()]}


def table1_starts(params: PhysicalParams) -> list[tuple[tuple[float, float], str]]:
    """Table I's three starts for ``params`` as ``(q0, text)``: ``[pi/4, -pi/4]``, ``q_sv`` of
    ``params`` (left out when it has no side equilibrium) and ``[2*pi, -6*pi]``, e.g. to mark
    them on a basin (:func:`sipctl.plots.sweeps.basin_figure`)."""
    out = []
    for q0, text in TABLE1_STARTS:
        if q0 != Q_SV:
            out.append((q0, text))
            continue
        try:
            out.append((q_sv(params), text))
        except ParameterError:  # no side equilibrium at this k
            pass
    return out


def get_scenario(name: str) -> Scenario:
    """The preset ``name``; :class:`ParameterError` naming the choices if there is none."""
    try:
        return scenarios()[name]
    except KeyError:
        raise ParameterError(f"unknown scenario {name!r}; choose from {', '.join(scenarios())}") from None


def list_scenarios() -> list[dict]:
    """Every preset with its resolved parameters (``q_sv`` solved), for ``sipctl scenarios``."""
    return [s.to_dict() for s in scenarios().values()]
