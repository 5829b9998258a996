"""Stability of the vertical equilibrium: open loop, eq. (3), and in closed loop with the
IDA-PBC (21), Sec. III-A; for a member of the family of models (issue 21) the same, with the
member's own threshold, boundary (derive/family_controllers.py) and closed loop (``info=``).

The exact closed-loop boundary was derived symbolically (``derive/stability.py``) and is
evaluated through the generated ``stability_boundary``; its formula is in the manifest.
Independently, the linearisation (23) at ``x = 0`` is the generated Jacobian of the closed
loop ``closed_loop_ida_pbc``: the equilibrium is asymptotically stable iff all its
eigenvalues have negative real part (Lyapunov's indirect method). Fig. 3 samples the latter
on a ``(k, K_P)`` grid and draws the former over it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sipctl.errors import GeneratedCodeError, ParameterError
from sipctl.model import generated
from sipctl.model.catalogue import ControllerInfo, ModelInfo, catalogue, model
from sipctl.params import PhysicalParams, check_gain

EIG_TOL = 1e-9


def _ida_pbc(info: ModelInfo | None = None) -> ControllerInfo:
    """The controller whose closed loop (23) and boundary this module studies (a member's own
    with ``info``)."""
    if info is not None and info.member:
        return info.controller("ida-pbc")
    return catalogue().controller("ida-pbc")


def ida_pbc_gain(value: float | None, gain: str) -> float:
    """``value``, or IDA-PBC's first-row default of ``gain`` (Table I, ``k = 1``)."""
    return _ida_pbc().default_gain(gain) if value is None else value


def _boundary(params: PhysicalParams, gains: np.ndarray, info: ModelInfo | None = None
              ) -> tuple[float, float, float]:
    thr, kp_min, k_min = (info or model()).function("stability_boundary")(params.vector(), gains)
    return float(thr), float(kp_min), float(k_min)


def stability_report(params: PhysicalParams, K_B: float | None = None, K_P: float | None = None,
                     K_V: float | None = None, info: ModelInfo | None = None) -> dict:
    """The open-loop threshold of eq. (3) and the exact closed-loop bound on ``K_P``.

    Keys: ``open_loop_threshold`` (the bound on ``k/(l g m)`` of eq. (3)), ``k_over_lgm``,
    ``open_loop_stable`` (``k > threshold l g m``; ``k_over_lgm`` is ``None`` when
    ``l g m = 0``), ``kp_min`` (``None`` when ``k <= k_min``: then no ``K_P``
    stabilises), ``k_min``, ``formula`` and ``open_loop_formula`` (text), and, if ``K_P`` is
    given, ``closed_loop_stable`` from the formula and from the eigenvalues of (23). ``K_B`` and
    ``K_V`` default to the catalogue's first row of IDA-PBC defaults (Table I, ``k = 1``).
    ``info``: a member of the family (issue 21): its threshold (the analogue of eq. (3)), its
    boundary at ``q_d = 0`` (derive/family_controllers.py) and its closed loop's eigenvalues, and
    the key ``model``.
    """
    K_B, K_V = ida_pbc_gain(K_B, "K_B"), ida_pbc_gain(K_V, "K_V")
    K_B, K_V = check_gain("KB (K_B)", K_B), check_gain("KV (K_V)", K_V)
    K_P = None if K_P is None else check_gain("KP (K_P)", K_P)
    kp = 0.0 if K_P is None else K_P
    member = info is not None and info.member
    _ida_pbc(info).check((K_B, kp, K_V))  # the law's own constraints (K_B > 0)
    thr, kp_min, k_min = _boundary(params, np.array([K_B, kp, K_V]), info if member else None)
    lgm = params.l * params.g * params.m  # 0 without gravity: then k/(l g m) is infinite
    ratio = params.k / lgm if lgm > 0 else None
    man = info.stability if member else generated.manifest()["stability"]
    if "closed_loop" not in man or "open_loop_threshold" not in man:
        raise GeneratedCodeError(f"the manifest of model {info.name if member else model().name} has no "
                                 "stability boundary: run `make derive`")
    out = {**({"model": info.name} if member else {}), "k": params.k, "K_B": K_B, "open_loop_threshold": thr,
           "k_over_lgm": ratio, "open_loop_stable": bool(params.k > thr * lgm),
           "open_loop_formula": f"k/(l*g*m) > {man['open_loop_threshold']}  "
                                f"({'the analogue of eq. (3)' if member else 'eq. (3)'})",
           "k_min": k_min, "kp_min": kp_min if params.k > k_min else None,
           "formula": man["closed_loop"]}
    singular = member and bool(man.get("inertia_singular_at_vertical"))
    if singular:
        out["note"] = (f"model {info.name}'s inertia matrix B is singular at q = 0 (det B(0) = 0, "
                       f"generated/{info.name}/derivation_report.md): the closed loop has no linearisation "
                       "(23) at the vertical; the boundary is that of V_d's strict minimum at q_d = 0")
    if K_P is not None:
        out.update({"K_P": K_P, "K_V": K_V, "closed_loop_stable": bool(params.k > k_min and K_P > kp_min)})
        if singular:  # the bound is V_d's strict minimum only: no stability claim, no eigenvalues
            out.update({"closed_loop_stable": None,
                        "vd_strict_minimum": bool(params.k > k_min and K_P > kp_min),
                        "closed_loop_stable_eigenvalues": None, "eigenvalues": None})
        else:
            stable, eig = linear_stability(params, (K_B, K_P, K_V), info if member else None)
            out.update({"closed_loop_stable_eigenvalues": stable,
                        "eigenvalues": [[float(e.real), float(e.imag)] for e in eig]})
    return out


def linear_stability(params: PhysicalParams, gains: tuple[float, float, float],
                     info: ModelInfo | None = None) -> tuple[bool, np.ndarray]:
    """Eigenvalues of the linearised IDA-PBC closed loop (23) at the vertical (of the member
    ``info``), and whether all have negative real part."""
    ctrl, info = _ida_pbc(info), info or model()
    _, _, jac = ctrl.function("closed_loop")(np.zeros(info.n_x), np.zeros(info.n_q), params.vector(),
                                             np.asarray(gains, dtype=float))
    jac = np.array(jac)
    if not np.all(np.isfinite(jac)):
        raise ParameterError("the linearisation (23) is not finite at these parameters and gains "
                             "(they overflow double precision)")
    eig = np.linalg.eigvals(jac)
    return bool(np.all(eig.real < -EIG_TOL)), eig


@dataclass(frozen=True)
class StabilityMap:
    """Fig. 3's data: sampled ``(k, K_P)`` points with their linearised stability and the
    exact boundary ``kp_min(k)`` on a fine ``k`` grid (NaN where ``k <= k_min``)."""

    K_B: float
    k: np.ndarray  # (n,) sampled points
    K_P: np.ndarray
    stable: np.ndarray  # (n,) bool, from the eigenvalues of (23)
    max_real_eig: np.ndarray  # (n,) largest real part of those eigenvalues
    k_curve: np.ndarray
    kp_curve: np.ndarray
    k_min: float
    k_open_loop: float  # above this k the open loop is already stable, eq. (3)


def stability_map(params: PhysicalParams, K_B: float | None, k_values: np.ndarray, kp_values: np.ndarray,
                  K_V: float | None = None, n_curve: int = 400,
                  k_curve: np.ndarray | None = None) -> StabilityMap:
    """Sample the linearisation (23) on the grid ``k_values x kp_values`` (one batched call;
    points ordered ``K_P``-major, as ``np.meshgrid(k_values, kp_values)``) and evaluate the
    exact boundary at ``k_curve`` (default: ``n_curve`` points over the ``k`` range); the
    data of Fig. 3. ``K_B``, ``K_V``: ``None`` for the catalogue's first row of defaults."""
    K_B, K_V = ida_pbc_gain(K_B, "K_B"), ida_pbc_gain(K_V, "K_V")
    _ida_pbc().check((K_B, 0.0, K_V))  # the law's own constraints (K_B > 0)
    kk, pp = (a.ravel() for a in np.meshgrid(np.asarray(k_values, float), np.asarray(kp_values, float)))
    n, info = kk.size, model()
    pv = np.tile(params.vector()[:, None], (1, n))
    pv[info.parameter_names.index("k")] = kk
    gains = np.vstack([np.full(n, K_B), pp, np.full(n, K_V)])
    closed_loop = _ida_pbc().function("closed_loop").map(n)
    _, _, jac = closed_loop(np.zeros((info.n_x, n)), np.zeros((info.n_q, n)), pv, gains)
    J = np.array(jac).reshape(info.n_x, n, info.n_x).transpose(1, 0, 2)
    if not np.all(np.isfinite(J)):
        raise ParameterError("the linearisation (23) is not finite on this grid "
                             "(the values overflow double precision)")
    max_re = np.max(np.linalg.eigvals(J).real, axis=1)
    stable = max_re < -EIG_TOL
    thr, _, k_min = _boundary(params, np.array([K_B, 0.0, K_V]))
    if k_curve is None:
        k_curve = boundary_k_grid(k_min, min(k_values), max(k_values), n_curve)
    k_curve = np.asarray(k_curve, dtype=float)
    kp_c = kp_min_curve(params, K_B, K_V, k_curve)
    lgm = params.l * params.g * params.m
    return StabilityMap(K_B, kk, pp, stable, max_re, k_curve, kp_c, k_min, thr * lgm)


def kp_min_curve(params: PhysicalParams, K_B: float, K_V: float, k: np.ndarray) -> np.ndarray:
    """The exact closed-loop bound ``kp_min(k)`` (``stability_boundary``, eqs. (22)-(23)) at
    each stiffness in ``k`` (the other parameters from ``params``); NaN where ``k <= k_min``,
    where no ``K_P`` stabilises."""
    k = np.asarray(k, dtype=float).ravel()
    n = k.size
    pc = np.tile(params.vector()[:, None], (1, n))
    pc[model().parameter_names.index("k")] = k
    _, kp, k_min = (np.array(v).ravel() for v in model().function("stability_boundary").map(n)(
        pc, np.tile(np.array([[K_B], [0.0], [K_V]]), (1, n))))
    return np.where(k > k_min, kp, np.nan)


def boundary_k_grid(k_min: float, k_lo: float, k_hi: float, n: int = 400) -> np.ndarray:
    """Stiffnesses at which to draw ``kp_min(k)`` over ``[k_lo, k_hi]``: ``n`` uniform points
    and, when the asymptote ``k = k_min`` (``m g l / 10``, where ``kp_min -> +inf``) is inside,
    ``n`` more crowding geometrically towards it (down to ``1e-7`` of the range), so that the
    drawn curve climbs out of the top of any axes instead of stopping at a grid point."""
    k = np.linspace(k_lo, k_hi, n)
    if k_lo < k_min < k_hi:
        k = np.concatenate([k, k_min + (k_hi - k_min) * np.geomspace(1e-7, 1.0, n)])
    return np.unique(k)


HELD_TOL = 1e-9  # rad/s^2: the acceleration at rest at q_d that counts as zero (an equilibrium)


@dataclass(frozen=True)
class PlantVerdict:
    """Per plant, what the closed loop does at the target: ``acceleration`` (``max |qdd|`` at rest
    at ``q_d``: zero iff ``q_d`` is an equilibrium of the closed loop on that plant), ``held``
    (it is, within :data:`HELD_TOL`), ``max_real_eig`` (the largest real part of the eigenvalues
    of the closed loop linearised at ``(q_d, 0)``, eq. (23) for IDA-PBC) and ``stable`` (held and
    that part below ``-EIG_TOL``: Lyapunov's indirect method)."""

    acceleration: np.ndarray
    held: np.ndarray
    max_real_eig: np.ndarray
    stable: np.ndarray


def plant_verdicts(ctrl, plants: np.ndarray, model_params: np.ndarray, q_d) -> PlantVerdict:
    """The closed loop of ``ctrl`` (its law on the model ``model_params``, e.g. the nominal plant)
    on each plant of ``plants`` (``(n, n_p)`` parameter vectors), at rest at ``q_d``: is ``q_d``
    an equilibrium there (eq. (2) with the law's torque), and is it asymptotically stable?

    One batched call of the generated ``closed_loop_jacobian_<ctrl>`` (plant and model apart;
    ``d qdd / dx`` at ``x = (q_d, 0)``, the linearisation (23)), whatever the controller: for
    IDA-PBC at ``q_d = 0`` with ``plant == model`` the verdict is the exact boundary of
    ``stability_boundary`` (``k > m g l / 10`` and ``K_P > kp_min``)."""
    info = model()
    plants = np.atleast_2d(np.asarray(plants, dtype=float))
    n, nq = len(plants), info.n_q
    if n == 0:
        empty = np.zeros(0)
        return PlantVerdict(empty, empty.astype(bool), empty, empty.astype(bool))
    q_d = np.asarray(q_d, dtype=float).reshape(nq)
    x = np.tile(np.r_[q_d, np.zeros(nq)][:, None], (1, n))
    gains = np.tile(np.asarray(ctrl.gains.values, dtype=float).reshape(-1, 1), (1, n))
    fn = ctrl.function("closed_loop_jacobian").map(n)
    f, jac = fn(x, np.tile(q_d[:, None], (1, n)), plants.T, gains,
                np.tile(np.asarray(model_params, dtype=float).reshape(-1, 1), (1, n)))
    qdd = np.array(f)[nq:].T
    J = np.array(jac).reshape(nq, n, 2 * nq).transpose(1, 0, 2)
    full = np.zeros((n, 2 * nq, 2 * nq))
    full[:, :nq, nq:] = np.eye(nq)
    full[:, nq:, :] = J
    with np.errstate(invalid="ignore"):
        acceleration = np.max(np.abs(qdd), axis=1)
        finite = np.all(np.isfinite(full.reshape(n, -1)), axis=1)
        max_re = np.full(n, np.nan)
        if finite.any():
            max_re[finite] = np.max(np.linalg.eigvals(full[finite]).real, axis=1)
        held = acceleration <= HELD_TOL
        stable = held & (max_re < -EIG_TOL)
    return PlantVerdict(acceleration, held, max_re, stable)
