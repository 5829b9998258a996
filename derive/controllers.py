"""The controllers of the generated library, each with every fact the runtime needs of it.

A controller is its symbolic law ``tau(x, q_d, params, gains)`` (IDA-PBC (21), the paper's two
baselines of Sec. IV-B, no control, and linear state feedback) and what the manifest's catalogue
says of it (``derive/codegen.py`` writes it, :mod:`sipctl.model.catalogue` reads it): its
names, its gains by the paper's names with their meaning and unit, the paper's gains as
defaults (per stiffness ``k`` where Table I gives two rows), its equation and formula. The
runtime keeps none of this: it asks the catalogue.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import sympy as sp

from derive import baselines, idapbc, lagrangian
from derive.symbols import K_B, K_P, K_V, fl_kd, fl_kp, pd_kd, pd_kp, sf_K, tau_ff


@dataclass(frozen=True)
class Gain:
    """One gain: its symbol in the law, its name as the paper writes it, what it does and its
    unit, the command line's flag (``--KB``; ``None``: set only through ``gains=``), other
    spellings ``gains=`` accepts, and whether it must be positive (the law divides by it)."""

    symbol: sp.Symbol
    name: str
    description: str
    unit: str
    flag: str | None = None
    aliases: tuple[str, ...] = ()
    positive: bool = False


@dataclass(frozen=True)
class Defaults:
    """The gains a controller runs with when none are given: from stiffness ``k`` on (up to
    the next row's ``k``), where the paper gives them (``source``)."""

    k: float
    values: tuple[float, ...]
    source: str


@dataclass(frozen=True)
class ControllerSpec:
    """A control law ``tau(x, q_d, params, gains)`` and its facts (module docstring)."""

    name: str  # generated name: ctrl_<name>, closed_loop_<name>, ...
    label: str  # how a user names it: ``--controller ida-pbc``
    title: str  # short, for figures and tables: "IDA-PBC"
    description: str  # one line, with where the paper has it
    equation: str  # the paper's equation or section
    formula: str  # the law in one line of text
    gains: tuple[Gain, ...]
    law: sp.Expr
    defaults: tuple[Defaults, ...]
    groups: dict[str, tuple[str, ...]] = field(default_factory=dict)  # one flag for several gains
    example_gains: tuple[float, ...] | None = None  # where the paper has none: gains that exercise the law
    holds: str | None = None  # the gain that, the others 0, is the law's constant torque (the hold)

    @property
    def gain_symbols(self) -> tuple[sp.Symbol, ...]:
        return tuple(g.symbol for g in self.gains)

    @property
    def gain_names(self) -> tuple[str, ...]:
        return tuple(g.name for g in self.gains)

    def hold_is_constant(self) -> bool:
        """With every gain but :attr:`holds` zero, is the law ``tau = holds`` for every state?
        (Then the runtime's zero-order hold of a sampled law runs this controller.)"""
        held = next(g.symbol for g in self.gains if g.name == self.holds)
        rest = {g.symbol: 0 for g in self.gains if g.name != self.holds}
        return sp.simplify(self.law.subs(rest) - held) == 0

    def quadrature(self) -> bool:
        """Does the law contain backbone integrals (so the quadrature's verified domain applies)?"""
        return self.law.has(sp.Integral)


def controller_specs() -> tuple[ControllerSpec, ...]:
    """IDA-PBC (21), PD (Sec. IV-B-1), collocated FL (Sec. IV-B-2), no control, and linear
    state feedback; the order of the generated library."""
    G = lagrangian.gravity_vector()
    return (
        ControllerSpec(
            "ida_pbc", "ida-pbc", "IDA-PBC", "IDA-PBC (eq. (21), Proposition 2)", "(21)",
            "tau = -K_B K_P A^T (q - q_d) + k/2 A^T q - K_V/K_B A^T qd,  A = [1, 1/2]^T",
            (Gain(K_B, "K_B", "desired inertia B_d = K_B B", "dimensionless", "KB", positive=True),
             Gain(K_P, "K_P", "potential shaping", "K_B K_P in N m/rad", "KP"),
             Gain(K_V, "K_V", "damping injection", "K_V / K_B in N m s/rad", "KV")),
            idapbc.energy_shaping_control(),
            (Defaults(1.0, (10.0, 25.0, 1.0), "Table I, tests 1-3 (k = 1)"),
             Defaults(2.0, (10.0, 1.0, 0.1), "Table I, tests 4-6 (k = 2)"))),
        ControllerSpec(
            "pd", "pd", "PD", "PD with compensation of gravity and elasticity (Sec. IV-B-1)", "Sec. IV-B-1",
            "tau = A^L (k H q + G(q)) + K_P A^T (q_d - q) - K_D A^T qd,  A^L = (A^T A)^-1 A^T",
            (Gain(pd_kp, "K_P", "proportional gain", "N m/rad", "pd_kp"),
             Gain(pd_kd, "K_D", "derivative gain", "N m s/rad", "pd_kd")),
            baselines.pd_control(G), (Defaults(1.0, (3.0, 0.01), "Sec. IV-B-1 (Fig. 5)"),)),
        ControllerSpec(
            "fl", "fl", "FL", "collocated partial feedback linearization (Sec. IV-B-2)", "Sec. IV-B-2",
            "tau = (h_1 - B~_21/B~_22 h_2) + (B~_11 - B~_21^2/B~_22) v,  "
            "v = -phi_P (z_0 - z_d0) - phi_D zd_0,  z = H q",
            (Gain(fl_kp, "phi_P", "outer-loop stiffness", "1/s^2", "fl_kp", aliases=("kp",)),
             Gain(fl_kd, "phi_D", "outer-loop damping", "1/s", "fl_kd", aliases=("kd",))),
            baselines.feedback_linearization_control(baselines.sip_collocated_form()),
            (Defaults(1.0, (1.0, 1.0), "Sec. IV-B-2 (Fig. 5)"),)),
        ControllerSpec("none", "none", "no control", "no control", "tau = 0", "tau = 0", (), sp.Integer(0),
                       (Defaults(1.0, (), "no gains"),)),
        ControllerSpec(
            "state_feedback", "state-feedback", "state feedback",
            "linear state feedback (e.g. an LQR design, sipctl.control.lqr)", "tau = tau_ff - K (x - x_d)",
            "tau = tau_ff - K (x - x_d),  x = [theta0, theta1, dtheta0, dtheta1],  x_d = [q_d, 0, 0]",
            (Gain(sf_K[0], "K0", "gain on theta0", "N m/rad"),
             Gain(sf_K[1], "K1", "gain on theta1", "N m/rad"),
             Gain(sf_K[2], "K2", "gain on dtheta0", "N m s/rad"),
             Gain(sf_K[3], "K3", "gain on dtheta1", "N m s/rad"),
             Gain(tau_ff, "tau_ff", "feed-forward torque", "N m", "tau_ff")),
            baselines.state_feedback_control(),
            (Defaults(1.0, (0.0, 0.0, 0.0, 0.0, 0.0), "no paper gains: K = 0 and tau_ff = 0 (no torque)"),),
            groups={"K": ("K0", "K1", "K2", "K3")},
            # the LQR design of sipctl.control.lqr at k = 1 (rounded), and a feed-forward torque,
            # so that every input of the law is exercised (the export's vectors)
            example_gains=(19.104, 8.0134, 6.0607, 2.2945, 0.1), holds="tau_ff"),
    )


def catalogue_entry(spec: ControllerSpec) -> dict:
    """What the manifest says of ``spec`` (``controllers.<name>``; :mod:`sipctl.model.catalogue`);
    a ``holds`` that is not the law's constant torque is refused."""
    if spec.holds is not None and not spec.hold_is_constant():
        raise ValueError(f"{spec.name}: with its other gains 0 the law is not tau = {spec.holds}")
    return {
        "label": spec.label, "title": spec.title, "description": spec.description,
        "equation": spec.equation, "formula": spec.formula, "gains": list(spec.gain_names),
        "gain_details": {g.name: {"description": g.description, "unit": g.unit, "flag": g.flag,
                                  "aliases": list(g.aliases), "positive": g.positive} for g in spec.gains},
        "defaults": [{"k": d.k, "values": list(d.values), "source": d.source} for d in spec.defaults],
        "groups": {name: list(members) for name, members in spec.groups.items()},
        "example_gains": None if spec.example_gains is None else list(spec.example_gains),
        "quadrature": spec.quadrature(),
        "holds": spec.holds,
    }
