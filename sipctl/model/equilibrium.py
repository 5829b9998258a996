"""Equilibria of the SIP, eq. (2), and their stability.

An equilibrium solves the static residual ``G(q) + k H q - A tau = 0`` (eq. (2), with
``A = H [1, 0]^T = [1, 1/2]^T``). The generated ``sip_static`` returns that residual and its
Jacobian ``dG/dq + k H``, which is the Hessian of the potential ``V(q) = m g h(q) + k/2 q^T H q
- tau A^T q`` (the torque term is linear in ``q``): an equilibrium is stable exactly when that
Hessian is positive definite (a strict minimum of ``V``; the damping ``beta H`` then makes it
asymptotically stable).

All equilibria in a box are found by a vectorised, step-limited Newton iteration from a grid
of starts (one batched call of the generated function per iteration), then deduplicated. The
box, the grid of starts and the Newton step are over the configuration coordinates of the model
(``model_info``, default the paper's ``theta0, theta1``, whose step is a 2 x 2 solve in closed
form); a member of the family of models (issue 21) with ``n`` angles searches an ``n``-dimensional
box (:func:`default_box`) with its own generated ``sip_static``. The targets that can be held
(the end of this module) are the paper's model's.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from sipctl.errors import ParameterError, setting
from sipctl.model.calls import mapped
from sipctl.model.catalogue import ModelInfo, model
from sipctl.params import MAX_TORQUE, PhysicalParams

DEFAULT_BOX = (4 * math.pi, 8 * math.pi)  # |theta0| <= 4 pi, |theta1| <= 8 pi
DEFAULT_STARTS = (41, 81)  # Newton starts over DEFAULT_BOX: one every pi/5 rad
START_SPACING = 2 * DEFAULT_BOX[0] / (DEFAULT_STARTS[0] - 1)  # pi/5: kept for larger boxes
# Three angles (a member of the family, issue 21): |theta2| <= 4 pi, and a start every pi/2 rad,
# 17 x 33 x 17 = 9,537 starts in the default box (at pi/5, 41 x 81 x 41 would be 136,161).
BOX_3 = (*DEFAULT_BOX, 4 * math.pi)
SPACING_3 = math.pi / 2
MAX_STARTS = 20_000  # about 10 s of Newton iterations on 2 cores
RESIDUAL_TOL = 1e-9
NEWTON_ITERATIONS = 60
MAX_STEP = 1.0  # rad: Newton steps are clipped to this (max-norm) length


@dataclass(frozen=True)
class Equilibrium:
    """A solution ``theta`` of eq. (2) at torque ``tau``; ``stable`` iff the potential's Hessian
    (``hessian_eigenvalues``) is positive definite."""

    theta: tuple[float, ...]  # one angle per configuration coordinate (two for the paper's model)
    tau: float
    stable: bool
    hessian_eigenvalues: tuple[float, ...]

    def to_dict(self) -> dict:
        return {"theta": list(self.theta), "stable": self.stable, "tau": self.tau,
                "hessian_eigenvalues": list(self.hessian_eigenvalues)}


STATIC_CHUNK = 4096  # columns per call of the mapped sip_static (one map, reused)


def default_box(info: ModelInfo | None = None) -> tuple[float, ...]:
    """The search box of ``info`` (default: the paper's model, :data:`DEFAULT_BOX`): per angle
    ``4 pi, 8 pi`` (and ``4 pi`` for a third, :data:`BOX_3`); one angle: ``4 pi``."""
    n = (info or model()).n_q
    if n > len(BOX_3):
        raise ParameterError(f"no default search box for {n} angles: give {setting('box')}")
    return DEFAULT_BOX if n == 2 else BOX_3[:n]


def _static_batch(q: np.ndarray, tau: np.ndarray, pvec: np.ndarray,
                  info: ModelInfo | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Residual ``(n_q, n)`` and Jacobian ``(n, n_q, n_q)`` of eq. (2) at the columns of ``q``
    (``pvec`` (6, n), or (6, 1) for all), in chunks of :data:`STATIC_CHUNK` columns of one
    mapped call (building a map per size cost more than the evaluations); of ``info``'s
    generated ``sip_static`` (default: the paper's model)."""
    (nq, n), m = q.shape, STATIC_CHUNK
    if n == 0:
        return np.zeros((nq, 0)), np.zeros((0, nq, nq))
    pvec = np.broadcast_to(pvec, (pvec.shape[0], n))
    call = mapped((info or model()).function_name("static"), STATIC_CHUNK)
    res, jac = np.empty((nq, n)), np.empty((n, nq, nq))
    for a in range(0, n, m):
        b = min(n, a + m)
        pad = m - (b - a)  # the last chunk repeats its first column
        cols = np.r_[np.arange(a, b), np.full(pad, a)]
        r, J = call(q[:, cols].ravel(order="F"), tau[cols], pvec[:, cols].ravel(order="F"))
        res[:, a:b] = r.reshape(m, nq).T[:, :b - a]
        jac[a:b] = J.reshape(m, nq, nq).transpose(0, 2, 1)[:b - a]
    return res, jac


def newton(q: np.ndarray, tau: np.ndarray, pvec: np.ndarray, iterations: int = NEWTON_ITERATIONS,
           progress: Callable[[int, int], None] | None = None,
           info: ModelInfo | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Step-limited Newton on eq. (2) for every column of ``q`` (n_q, n) at once.

    ``tau`` (n,) and ``pvec`` (6, n) give each column its own torque and parameters, so a
    whole parameter sweep is one batch. Returns the iterates and a mask of converged columns.
    ``progress(i, iterations)`` is called after each iteration (and once at the end). ``info``:
    the model (default the paper's).
    """
    q = np.array(q, dtype=float)
    active = np.arange(q.shape[1])  # columns still moving
    with np.errstate(all="ignore"):  # columns that overflow are reset and never converge
        return _newton(q, active, tau, pvec, iterations, progress, info or model())


def _newton_step(r: np.ndarray, J: np.ndarray) -> np.ndarray:
    """``J^-1 r`` per column: for two angles in closed form (the paper's model), otherwise by the
    pseudo-inverse (a singular Jacobian gives a finite step)."""
    if r.shape[0] == 2:
        det = J[:, 0, 0] * J[:, 1, 1] - J[:, 0, 1] * J[:, 1, 0]
        det = np.where(np.abs(det) < 1e-300, 1e-300, det)
        return np.vstack([(J[:, 1, 1] * r[0] - J[:, 0, 1] * r[1]) / det,
                          (-J[:, 1, 0] * r[0] + J[:, 0, 0] * r[1]) / det])
    finite = np.all(np.isfinite(J.reshape(len(J), -1)), axis=1) & np.all(np.isfinite(r), axis=0)
    step = np.full(r.shape, np.nan)
    if finite.any():
        step[:, finite] = np.einsum("nij,jn->in", np.linalg.pinv(J[finite]), r[:, finite])
    return step


def _newton(q, active, tau, pvec, iterations, progress, info: ModelInfo):
    for i in range(iterations):
        if progress and i:
            progress(i, iterations)
        if active.size == 0:
            break
        qa = q[:, active]
        r, J = _static_batch(qa, tau[active], pvec[:, active], info)
        step = _newton_step(r, J)
        size = np.max(np.abs(step), axis=0)
        qa = qa - step * np.minimum(1.0, MAX_STEP / np.maximum(size, 1e-300))
        q[:, active] = np.where(np.isfinite(qa), qa, 0.0)
        active = active[size >= 1e-12 * (1.0 + np.max(np.abs(qa), axis=0))]
    r, _ = _static_batch(q, tau, pvec, info)
    if progress:
        progress(iterations, iterations)
    p = dict(zip(info.parameter_names, pvec, strict=True))  # the residual's scale: torques of the model
    scale = 1.0 + np.abs(tau) + np.abs(p["k"]) * np.max(np.abs(q), axis=0) + p["m"] * p["g"] * p["l"]
    return q, np.all(np.isfinite(r), axis=0) & (np.max(np.abs(r), axis=0) < RESIDUAL_TOL * scale)


def _grid(box: tuple[float, ...], *starts: int) -> np.ndarray:
    """The grid of Newton starts, ``starts[i]`` per axis over ``[-box[i], box[i]]``, one column each."""
    axes = np.meshgrid(*(np.linspace(-b, b, n) for b, n in zip(box, starts, strict=True)))
    return np.vstack([a.ravel() for a in axes])


def _classify(params: PhysicalParams, tau: float, q: np.ndarray,
              info: ModelInfo | None = None) -> list[Equilibrium]:
    out = []
    if q.shape[1] == 0:
        return out
    taus = np.full(q.shape[1], tau)
    _, J = _static_batch(q, taus, params.vector()[:, None], info)
    for x, Jx in zip(q.T, J, strict=True):
        if not np.all(np.isfinite(Jx)):
            continue
        ev = np.linalg.eigvalsh(0.5 * (Jx + Jx.T))
        out.append(Equilibrium(tuple(float(v) for v in x), float(tau), bool(ev[0] > 1e-9),
                               tuple(float(e) for e in ev)))
    return out


def _dedupe(points: np.ndarray, box: tuple[float, ...]) -> np.ndarray:
    """The distinct points (within ``1e-6`` relative) inside ``box``, sorted, in the order of
    first occurrence before sorting. Thousands of Newton starts converge onto a few points:
    those equal to 1e-7 are collapsed first (their first occurrence stands for them), and
    the few that remain are compared pairwise."""
    nq = points.shape[0]
    inside = np.all(np.abs(points) <= np.asarray(box, dtype=float)[:, None] + 1e-9, axis=0)
    points = points[:, inside]
    points = np.where(np.abs(points) < 1e-12, 0.0, points)
    _, first = np.unique(np.round(points, 7), axis=1, return_index=True)
    kept: list[np.ndarray] = []
    for x in points[:, np.sort(first)].T:
        if not any(np.max(np.abs(x - y)) < 1e-6 * (1 + np.max(np.abs(y))) for y in kept):
            kept.append(x)
    kept.sort(key=tuple)
    return np.array(kept).T.reshape(nq, -1)


def start_grid(box: tuple[float, ...]) -> tuple[int, ...]:
    """Newton starts per axis for ``box``: :data:`DEFAULT_STARTS`, or, for a box larger than
    :data:`DEFAULT_BOX`, as many as keep the spacing at :data:`START_SPACING` (``pi/5``); for
    one angle the same spacing, for three :data:`SPACING_3` (``pi/2``).
    A box that needs more than :data:`MAX_STARTS` is refused (:class:`ParameterError`):
    a coarser grid would miss equilibria, and would not say so."""
    if not (0 < len(box) <= len(BOX_3) and all(math.isfinite(b) and b > 0 for b in box)):
        raise ParameterError(f"the box must be one positive number per angle (at most {len(BOX_3)}), "
                             f"got {box}", "box")
    spacing = SPACING_3 if len(box) == 3 else START_SPACING
    floor = DEFAULT_STARTS if len(box) == 2 else (1,) * len(box)
    capped = [min(b, MAX_STARTS * spacing) for b in box]  # 1e308: too many, counted finitely
    n = tuple(max(d, math.ceil(2 * b / spacing - 1e-9) + 1) for b, d in zip(capped, floor, strict=True))
    if math.prod(n) > MAX_STARTS:
        bounds = ", ".join(f"|th{i}| <= {b:.4g}" for i, b in enumerate(box))
        default = " ".join(f"{round(b / math.pi):d}*pi"
                           for b in (DEFAULT_BOX if len(box) == 2 else BOX_3[:len(box)]))
        raise ParameterError(f"a search box of {bounds} needs "
                             f"{'more than ' if capped != list(box) else ''}{math.prod(n):.3g} Newton starts "
                             f"at the spacing of {'pi/2' if len(box) == 3 else 'pi/5'} rad, more than "
                             f"the limit of {MAX_STARTS}: choose a smaller {setting('box')} "
                             f"(the default is {default})")
    return n


def find_equilibria(params: PhysicalParams, tau: float = 0.0, box: tuple[float, ...] = DEFAULT_BOX,
                    starts: tuple[int, ...] | None = None,
                    info: ModelInfo | None = None) -> list[Equilibrium]:
    """Every equilibrium of eq. (2) with ``|theta0| <= box[0]``, ``|theta1| <= box[1]`` (one bound
    per angle of ``info``, default the paper's model), sorted by ``theta0``, each with its
    stability. Newton starts from a ``starts[0] x starts[1]`` grid (default :func:`start_grid`: a
    start every ``pi/5`` rad at least)."""
    info = info or model()
    if len(box) != info.n_q:
        raise ParameterError(f"box must be {info.n_q} numbers for model {info.name} "
                             f"({' '.join(info.configuration)}), got {len(box)}", "box")
    starts = start_grid(box) if starts is None else starts
    tau = float(tau)
    if not (math.isfinite(tau) and abs(tau) <= MAX_TORQUE):
        raise ParameterError(f"tau must be at most {MAX_TORQUE:g} N m in magnitude, got {tau:g}", "tau")
    if params.tau_max is not None and abs(tau) > params.tau_max:
        raise ParameterError(f"tau = {tau:g} N m is beyond the actuator's limit tau_max = "
                             f"{params.tau_max:g} N m: it cannot be applied", "tau", "tau_max")
    q0 = _grid(box, *starts)
    n = q0.shape[1]
    q, ok = newton(q0, np.full(n, tau), np.tile(params.vector()[:, None], (1, n)), info=info)
    return _classify(params, tau, _dedupe(q[:, ok], box), info)


def side_equilibrium(params: PhysicalParams) -> tuple[float, float]:
    """``q_sv`` of Table I: the side equilibrium of eq. (2) at ``tau = 0`` on the branch with
    ``theta0 < 0`` (for ``k = 1`` about ``[-6.1875, 6.8720]``, docs/model.md), found numerically.

    Of the stable equilibria with ``theta0 < 0`` it is the one nearest the vertical.
    """
    eqs = [e for e in find_equilibria(params, 0.0, starts=(25, 49)) if e.stable and e.theta[0] < 0]
    if not eqs:
        raise ParameterError(f"no side equilibrium with theta0 < 0 for k = {params.k:g} "
                             "(the vertical is the only stable equilibrium)")
    return min(eqs, key=lambda e: math.hypot(*e.theta)).theta


def sweep(params: PhysicalParams, variable: str, values: np.ndarray, tau: float = 0.0,
          box: tuple[float, float] = DEFAULT_BOX, starts: tuple[int, int] = (15, 29)) -> list[Equilibrium]:
    """Equilibria of eq. (2) for each of ``values`` of ``variable`` (``"tau"`` at the given
    ``params``, or ``"k"`` at torque ``tau``): the data of Fig. 2 (a) and (b).

    The whole sweep is one batch of Newton iterations. Each returned equilibrium carries its
    torque; for a ``k`` sweep, pair them with ``values`` through :func:`sweep_by_value`.
    """
    return [e for _, eqs in sweep_by_value(params, variable, values, tau, box, starts) for e in eqs]


def sweep_by_value(params: PhysicalParams, variable: str, values: np.ndarray, tau: float = 0.0,
                   box: tuple[float, float] = DEFAULT_BOX, starts: tuple[int, int] = (15, 29),
                   progress: Callable[[int, int], None] | None = None
                   ) -> list[tuple[float, list[Equilibrium]]]:
    """Like :func:`sweep`, grouped as ``[(value, equilibria), ...]``; ``progress`` as in
    :func:`newton`."""
    if variable not in ("tau", "k"):
        raise ParameterError(f"sweep variable must be 'tau' or 'k', got {variable!r}")
    values = np.asarray(values, dtype=float)
    grid = _grid(box, *starts)
    m = grid.shape[1]
    q0 = np.tile(grid, (1, len(values)))
    taus = np.repeat(values, m) if variable == "tau" else np.full(m * len(values), float(tau))
    pvecs = []
    for v in values:
        p = (params if variable == "tau" else PhysicalParams(**{**params.to_dict(), "k": float(v)})).vector()
        pvecs.append(np.tile(p[:, None], (1, m)))
    q, ok = newton(q0, taus, np.hstack(pvecs), progress=progress)
    out = []
    for i, v in enumerate(values):
        sl = slice(i * m, (i + 1) * m)
        pi = params if variable == "tau" else PhysicalParams(**{**params.to_dict(), "k": float(v)})
        t = float(v) if variable == "tau" else float(tau)
        out.append((float(v), _classify(pi, t, _dedupe(q[:, sl][:, ok[sl]], box))))
    return out


# --- targets that can be held ---------------------------------------------------------------

TARGET_TOL = 1e-9  # N m: the unactuated component of k H q_d + G(q_d) that counts as zero


def _actuated(info: ModelInfo | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``A`` and an orthonormal basis of the directions orthogonal to it (the unactuated ones,
    ``(n_q - 1, n_q)``; for ``n_q = 2`` the one row ``[A_1, -A_0] / |A|``)."""
    A = np.asarray((info or model()).A, dtype=float).ravel()
    if A.size == 2:
        return A, (np.array([A[1], -A[0]]) / np.hypot(*A))[None, :]
    _, _, vt = np.linalg.svd(A[None, :])
    return A, vt[1:]


def holding(params: PhysicalParams, q: np.ndarray, info: ModelInfo | None = None
            ) -> tuple[float, float, np.ndarray]:
    """At rest at ``q``: the torque that holds it best, ``tau = A^T r / |A|^2`` with ``r = k H q
    + G(q)`` (eq. (2) at ``tau = 0``), the part of ``r`` no torque can balance (N m: signed for
    two angles, its norm for more, 0 for one), and that part's gradient in ``q`` (a row
    ``(n_q,)`` for two angles, else ``(n_q - 1, n_q)``). ``info``: a member of the family."""
    tau, off, grad = _unactuated(params, q, info)
    if off.size == 1:
        return tau, float(off[0]), grad[0]
    return tau, float(np.linalg.norm(off)), grad


def _unactuated(params: PhysicalParams, q, info: ModelInfo | None) -> tuple[float, np.ndarray, np.ndarray]:
    """At rest at ``q``: ``A^T r / |A|^2``, the components of ``r = k H q + G(q)`` along the
    unactuated directions (``(n_q - 1,)``) and their Jacobian (``(n_q - 1, n_q)``)."""
    A, perp = _actuated(info)
    column = np.asarray(q, dtype=float).reshape(-1, 1)
    r, J = _static_batch(column, np.zeros(1), params.vector()[:, None], info)
    r, J = r[:, 0], J[0]
    return float(A @ r / (A @ A)), perp @ r, perp @ J


def admissible_target(params: PhysicalParams, q_d, iterations: int = 50,
                      info: ModelInfo | None = None) -> np.ndarray | None:
    """A target near ``q_d`` that can be held at rest (its unactuated residual zero): Newton's
    minimum-norm steps onto that set from ``q_d`` (``None`` if they do not get there)."""
    q = np.asarray(q_d, dtype=float).copy()
    for _ in range(iterations):
        _, residual, grad = _unactuated(params, q, info)
        if np.linalg.norm(residual) <= TARGET_TOL:
            return q
        if not (np.all(np.isfinite(grad)) and np.any(grad)):
            return None
        step = np.linalg.lstsq(grad, residual, rcond=None)[0]  # minimum norm
        if not np.all(np.isfinite(step)):
            return None
        q = q - np.clip(step, -0.5, 0.5)  # step-limited, as the equilibria's Newton
    return None


def check_target(params: PhysicalParams, q_d, info: ModelInfo | None = None) -> None:
    """Refuse a target the SIP cannot be held at (eq. (1) at rest: ``k H q_d + G(q_d)`` must be
    along ``A``, the one actuated direction), naming a nearby one that can; of the member
    ``info`` of the family if given (one angle: every target is held)."""
    _, perp = _actuated(info)
    if perp.shape[0] == 0:
        return
    tau, off, _ = holding(params, q_d, info)
    if abs(off) <= TARGET_TOL * max(1.0, abs(tau)):
        return
    near = admissible_target(params, q_d, info=info)
    hint = "" if near is None else (f"; a nearby target that can: [{', '.join(f'{v:.10g}' for v in near)}] "
                                    f"(held by tau = {holding(params, near, info)[0]:.4g} N m)")
    raise ParameterError(f"q_d = [{', '.join(f'{v:g}' for v in np.ravel(q_d))}] cannot be held at rest: "
                         f"k H q_d + G(q_d) has {abs(off):.3g} N m off the actuated direction A{hint}; "
                         "force runs it anyway", "qd", "force")
