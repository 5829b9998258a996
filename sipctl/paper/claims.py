"""What the paper says about its Figs. 2-5, measured on ours.

The paper's figures are drawings without data, so a curve cannot be compared with a curve.
What can be compared is each statement its text makes about a figure: this module states each
one, how we measure it on our runs and analyses, the numbers, and whether it holds. The report
(:mod:`sipctl.paper.report`) prints them as a table; the figures themselves can only be set
beside the paper's by eye (``fig2.png`` ... ``fig5.png``).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from sipctl.model.equilibrium import Equilibrium
    from sipctl.params import PhysicalParams
    from sipctl.settings import RunSpec
    from sipctl.simulation.trajectory import Trajectory

VERTICAL_TOL = 1e-8  # rad: an equilibrium this close to theta = 0 is the vertical
REVERSAL_DEADBAND = 1e-3  # rad/s: a velocity reversal counts once the velocity passes this either way


@dataclass(frozen=True)
class FigureClaim:
    """One statement of the paper about a figure: ``holds`` is ``None`` when our runs cannot
    decide it (a run missing or not settled)."""

    figure: str
    statement: str
    measure: str
    evidence: str
    holds: bool | None

    def to_dict(self) -> dict:
        return {"figure": self.figure, "statement": self.statement, "measure": self.measure,
                "evidence": self.evidence, "holds": self.holds}


def velocity_reversals(traj: Trajectory, i: int = 0, until: float | None = None) -> int:
    """How often ``d theta_i / dt`` changes sign (with a dead band of
    :data:`REVERSAL_DEADBAND`) on the samples up to ``until`` (default: the settling time, or
    the whole run): the oscillations of Fig. 4's traces, counted."""
    end = traj.settle_time if until is None and traj.reached else until
    keep = traj.t <= (traj.t[-1] if end is None else end)
    v = traj.x[keep, len(traj.q_d) + i]
    sign, count = 0, 0
    for value in v:
        s = 1 if value > REVERSAL_DEADBAND else -1 if value < -REVERSAL_DEADBAND else 0
        if s and sign and s != sign:
            count += 1
        sign = s or sign
    return count


def wiggle(traj: Trajectory, i: int) -> float:
    """The total variation of ``theta_i`` over the run divided by its net change: 1 for a
    monotone trend, larger the more it swings back and forth (the "smoother trends" of
    Sec. IV-C, as a number)."""
    q = traj.x[:, i]
    net = abs(q[-1] - q[0])
    return float(np.sum(np.abs(np.diff(q))) / net) if net > 0 else float("inf")


def _peak(traj: Trajectory) -> float:
    return float(np.max(np.abs(traj.tau))) if traj.tau.size else float("nan")


def _fig2(params: PhysicalParams, by_k: Sequence[tuple[float, list[Equilibrium]]]) -> FigureClaim:
    from sipctl.model.stability import stability_report

    threshold = stability_report(params)["open_loop_threshold"]
    lgm = params.l * params.g * params.m
    found, wrong = 0, []
    for k, eqs in by_k:
        vertical = [e for e in eqs if max(abs(v) for v in e.theta) < VERTICAL_TOL]
        if not vertical:
            wrong.append(f"k = {k:g}: not found")
            continue
        found += 1
        if vertical[0].stable != (k > threshold * lgm):
            wrong.append(f"k = {k:g}: {'stable' if vertical[0].stable else 'unstable'}")
    ks = [k for k, _ in by_k]
    evidence = (f"the vertical found at {found} of {len(ks)} stiffnesses in [{min(ks):g}, {max(ks):g}] "
                "N m/rad; "
                f"its stability changes at k = {threshold * lgm:.4f} (k/(m g l) = {threshold:.4f}), "
                + ("as eq. (3) says at every one" if not wrong else "except at " + "; ".join(wrong[:5])))
    return FigureClaim("Fig. 2(b), eq. (3)",
                       "theta = [0, 0] is an equilibrium at tau = 0, stable if k satisfies (3)",
                       "in Fig. 2(b)'s sweep over k at tau = 0: the vertical among the equilibria of "
                       "eq. (2), "
                       "its potential's Hessian positive definite against k/(m g l) > the threshold of (3)",
                       evidence, not wrong)


def _fig3(params: PhysicalParams, K_B: float, K_V: float, marks: Sequence[tuple[float, float, str]],
          k_values: np.ndarray) -> FigureClaim:
    from sipctl.model.stability import kp_min_curve, stability_report

    kp = kp_min_curve(params, K_B, K_V, k_values)
    ok = np.isfinite(kp)
    ks, kps = np.asarray(k_values)[ok], kp[ok]
    falling = bool(ks.size >= 2 and np.all(np.diff(kps) < 0))
    inside = []
    for k, K_P, _ in marks:
        rep = stability_report(dataclasses.replace(params, k=k), K_B=K_B, K_P=K_P, K_V=K_V)
        inside.append(f"Table I k = {k:g}: K_P = {K_P:g} against K_P,min = "
                      + ("none (k <= k_min)" if rep["kp_min"] is None else f"{rep['kp_min']:.4g}")
                      + (", stable" if rep["closed_loop_stable"] else ", NOT stable"))
    evidence = (f"K_P,min(k) at K_B = {K_B:g} falls from {kps[0]:.4g} at k = {ks[0]:.3g} to {kps[-1]:.4g} at "
                f"k = {ks[-1]:.3g}, " + ("at every one of" if falling else "not at all of")
                + f" {ks.size} stiffnesses; " + "; ".join(inside)) if ks.size else \
        "no stiffness with a bound"
    return FigureClaim("Fig. 3", "a softer robot requires a larger gain K_P to be asymptotically stable",
                       "the exact boundary K_P,min(k) of the linearisation (23) (the derivation's closed "
                       "form), "
                       "decreasing over Fig. 3's stiffnesses", evidence, falling)


def _table1(runs: Mapping[str, tuple[RunSpec, Trajectory]]) -> list[FigureClaim]:
    from sipctl.presets import TABLE1, scenarios

    have = [n for n in TABLE1 if n in runs]
    if len(have) < len(TABLE1):
        return []
    by_k: dict[float, list[tuple[float, str, Trajectory]]] = {}
    for name in TABLE1:
        spec, traj = runs[name]
        dev = float(np.linalg.norm(np.asarray(spec.q0) - np.asarray(traj.q_d)))
        by_k.setdefault(spec.params.k, []).append((dev, name, traj))
    out = []
    rising = True
    parts = []
    for k, rows in sorted(by_k.items()):
        rows.sort()
        peaks = [_peak(t) for _, _, t in rows]
        rising &= all(b > a for a, b in zip(peaks, peaks[1:], strict=False))
        parts.append(f"k = {k:g}: " + ", ".join(f"{_peak(t):.3g} N m ({n[-1]}, |q0 - q_d| = {d:.3g})"
                                                for d, n, t in rows))
    out.append(FigureClaim("Fig. 4", "the input torque increases with the deviation of the initial "
                           "configuration from the desired one", "peak |tau| of Table I's runs at each k, "
                           "ordered by |q0 - q_d|", "; ".join(parts), rising))
    ks = sorted(by_k)
    start = {name: scenarios()[name].q0_text for name in TABLE1}  # Table I's own words: q_sv is each k's
    stiff = {start[n]: (d, n, t) for d, n, t in by_k[ks[-1]]}
    pairs = [(row, stiff[start[row[1]]]) for row in sorted(by_k[ks[0]], key=lambda r: TABLE1.index(r[1]))
             if start[row[1]] in stiff]
    softer = bool(pairs) and all(_peak(a[2]) > _peak(b[2]) for a, b in pairs)
    out.append(FigureClaim("Fig. 4", "... and with the softness of the robot",
                           f"peak |tau| at k = {ks[0]:g} against k = {ks[-1]:g} from the start of the same "
                           "name in Table I (q_sv is each k's own side equilibrium; Table I's gains differ "
                           "between the two)",
                           "; ".join(f"test {a[1][-1]} {_peak(a[2]):.3g} against test {b[1][-1]} "
                                     f"{_peak(b[2]):.3g} N m" for a, b in pairs), softer))
    settled = all(t.reached for rows in by_k.values() for _, _, t in rows)
    rev = [(velocity_reversals(a[2]), velocity_reversals(b[2])) for a, b in pairs]
    more = all(s > w for w, s in rev)
    out.append(FigureClaim("Fig. 4", "the robot's behaviour becomes significantly more oscillatory as k "
                           "increases",
                           f"reversals of d theta0/dt (dead band {REVERSAL_DEADBAND:g} rad/s) until "
                           "the run settles, the start of the same name",
                           "; ".join(f"test {a[1][-1]} {w} against test {b[1][-1]} {s}"
                                     for (a, b), (w, s) in zip(pairs, rev, strict=True)),
                           more if settled else None))
    return out


def _fig5(runs: Mapping[str, tuple[RunSpec, Trajectory]]) -> list[FigureClaim]:
    names = ("fig5-ida", "fig5-pd", "fig5-fl")
    if not all(n in runs for n in names):
        return []
    ida, pd, fl = (runs[n][1] for n in names)
    w = {n: (wiggle(runs[n][1], 0), wiggle(runs[n][1], 1)) for n in names}
    smoother = all(w["fig5-ida"][i] < w[n][i] for n in names[1:] for i in (0, 1))
    text = "; ".join(f"{lab} {w[n][0]:.3g} / {w[n][1]:.3g}" for lab, n in zip(("IDA-PBC", "PD", "FL"), names,
                                                                               strict=True))
    out = [FigureClaim("Fig. 5", "IDA-PBC gives smoother trends of theta0 and theta1 than PD and FL",
                       "total variation of theta0 / theta1 over the run divided by its net change "
                       "(1: monotone)", text, smoother)]
    if ida.reached and pd.reached:
        slower = ida.settle_time > pd.settle_time
        out.append(FigureClaim("Fig. 5", "... although with slower response times compared to PD",
                               "settling time within the tolerance of q_d",
                               f"IDA-PBC {ida.settle_time:.2f} s, PD {pd.settle_time:.2f} s, FL "
                               + (f"{fl.settle_time:.2f} s" if fl.reached else "not settled"), slower))
    return out


def figure_claims(runs: Mapping[str, tuple[RunSpec, Trajectory]], params: PhysicalParams,
                  by_k: Sequence[tuple[float, list[Equilibrium]]] | None = None,
                  fig3: tuple[float, float, Sequence[tuple[float, float, str]], np.ndarray] | None = None
                  ) -> list[FigureClaim]:
    """The paper's statements about Figs. 2-5 with our measurement of each: ``by_k`` is
    Fig. 2(b)'s sweep (:func:`sipctl.paper.figures.equilibria_data`), ``fig3`` Fig. 3's
    ``(K_B, K_V, Table I's marks, stiffnesses)``, ``runs`` the reproduction's."""
    out = []
    if by_k is not None:
        out.append(_fig2(params, by_k))
    if fig3 is not None:
        out.append(_fig3(params, *fig3))
    return out + _table1(runs) + _fig5(runs)
