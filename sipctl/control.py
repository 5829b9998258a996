"""The SIP for python-control (optional extra: ``pip install 'sipctl[control]'``).

- :func:`plant`: eq. (1) as a ``control.NonlinearIOSystem`` with input ``tau`` [N m], states
  ``theta0, theta1, dtheta0, dtheta1`` and outputs the states and the tip position
  ``tip_x, tip_y`` [m]; its update function is the generated forward dynamics.
- :func:`closed_loop`: eq. (1) under one of the generated laws (IDA-PBC (21), PD, FL), with
  the target ``q_d`` as input and ``tau`` among the outputs.
- both with ``model_name=``: a member of the family of models (issue 21), ``n`` angles.
- :func:`linearize`: the plant linearised at ``(q, dq, tau)`` as a ``control.StateSpace``
  from the generated Jacobians (exact, no finite differences), signals named;
- :func:`response`: ``control.input_output_response`` with the settings this stiff loop
  needs. With python-control's defaults (RK45, rtol 1e-3) Table I test 2's 10 s end 0.033 rad
  from sipctl's run; with SciPy's Radau at 1e-8, 1e-10.

Everything is evaluated by the generated functions (``make derive``); nothing of the model
is re-implemented here. These systems are for design and analysis in python-control; for
long runs :func:`sipctl.simulate` integrates the same equations in generated C, much faster.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from sipctl.model import linear
from sipctl.model.calls import BufferedCall
from sipctl.model.catalogue import controller as make_controller
from sipctl.model.catalogue import model
from sipctl.params import PhysicalParams

try:
    import control as ct
except ImportError as err:  # pragma: no cover - the extra is installed for the tests
    raise ImportError("sipctl.control needs python-control: pip install 'sipctl[control]'") from err

TIP = ("tip_x", "tip_y")


def _params(params: PhysicalParams | None) -> PhysicalParams:
    return PhysicalParams() if params is None else params


def _states(system: str | None = None) -> list[str]:
    return list(model(system).state)


def plant(params: PhysicalParams | None = None, name: str = "sip", model_name: str | None = None
          ) -> ct.NonlinearIOSystem:
    """Eq. (1) as a nonlinear I/O system: input ``tau``, the states, outputs the states and the
    tip position (the generated forward dynamics and tip, ``sip_forward_dynamics``,
    ``sip_tip``); ``model_name``: a member of the family (issue 21, ``n`` angles)."""
    info = model(model_name)
    pv = _params(params).vector()
    dyn = BufferedCall(info.function("forward_dynamics"))
    tip = BufferedCall(info.function("tip"))
    nq = info.n_q

    def update(_t, x, u, _p):
        return dyn(x, u[0], pv)[1].copy()

    def output(_t, x, _u, _p):
        return np.r_[x, tip(x[:nq], pv)[0]]

    return ct.nlsys(update, output, inputs=list(info.input_names), states=_states(model_name),
                    outputs=[*_states(model_name), *TIP], name=name)


def closed_loop(controller: str = "ida-pbc", gains: Sequence[float] | Mapping[str, float] | None = None,
                params: PhysicalParams | None = None, name: str | None = None,
                model_name: str | None = None) -> ct.NonlinearIOSystem:
    """Eq. (1) under a generated control law (``closed_loop_<c>``), as an I/O system with
    inputs ``q_d0, q_d1, ...`` (the target, rad), the states, and outputs the states, ``tau``
    and the tip position. ``gains`` in the generated order or by name (``{"K_P": 30}``);
    default: the paper's for the plant's stiffness, by the catalogue's rule as for
    ``sipctl.simulate`` (Table I's ``k = 2`` row from ``k = 2`` on). ``model_name``: a member of
    the family (issue 21) under its own controller of that name."""
    info = model(model_name)
    plant_params = _params(params)
    ctrl = make_controller(controller, dict(gains) if isinstance(gains, Mapping) else gains, plant_params,
                           model=info if info.member else None)
    pv, gv = plant_params.vector(), ctrl.gains.vector()
    loop = BufferedCall(ctrl.function("closed_loop"))
    tip = BufferedCall(info.function("tip"))
    nq = info.n_q

    def update(_t, x, u, _p):
        return loop(x, u, pv, gv)[0].copy()

    def output(_t, x, u, _p):
        xdot, tau, _ = loop(x, u, pv, gv)
        return np.r_[x, tau, tip(x[:nq], pv)[0]]

    return ct.nlsys(update, output, inputs=[f"q_d{i}" for i in range(nq)], states=_states(model_name),
                    outputs=[*_states(model_name), *info.input_names, *TIP],
                    name=name or f"sip_{ctrl.name}")


def linearize(params: PhysicalParams | None = None, q: Sequence[float] = (0.0, 0.0),
              tau: float = 0.0, dq: Sequence[float] = (0.0, 0.0), name: str = "sip_linear") -> ct.StateSpace:
    """The plant (eq. (1)) linearised at ``x = (q, dq)`` and torque ``tau``:
    ``A = d xdot / d x`` (generated ``dxdot_dx``), ``B = d xdot / d tau``, outputs as
    :func:`plant` (``C`` holds the generated tip Jacobian).

    ``A, B`` are :func:`sipctl.model.linear.jacobians` (exact; inside the actuator's limit, a
    ``tau`` beyond it refused). At an
    equilibrium (``sipctl.equilibria``) this is Lyapunov's indirect method; at ``q = 0``,
    ``tau = 0`` its eigenvalues are stable exactly when eq. (3) holds.
    """
    params = _params(params)
    A, B = linear.jacobians(params, q, tau, dq)
    nq, nx = model().n_q, model().n_x
    x = np.array([*q, *dq], dtype=float)
    pv = params.vector()
    _, tip_jac = model().function("tip")(x[:nq], pv)
    C = np.vstack([np.eye(nx), np.hstack([np.array(tip_jac), np.zeros((len(TIP), nx - nq))])])
    return ct.ss(A, B, C, np.zeros((nx + len(TIP), 1)), inputs=list(model().input_names), states=_states(),
                 outputs=[*_states(), *TIP], name=name)


def lqr(params: PhysicalParams | None = None, Q=None, R=1.0) -> dict[str, list[float] | float]:
    """An LQR design for the upright configuration (:func:`sipctl.model.linear.lqr`: SciPy's
    Riccati solver on :func:`linearize` at ``q = 0, tau = 0``, the gain ``control.lqr`` gives;
    ``tests/test_control.py`` compares the two) with state weight ``Q`` (4 x 4, default
    ``diag(1, 1, 0.1, 0.1)``) and input weight ``R``. Returns the gains of the generated
    ``state-feedback`` controller, ``{"K": [K0, K1, K2, K3], "tau_ff": 0.0}`` (``tau = -K x``
    about the upright), ready for ``sipctl.simulate(controller="state-feedback", gains=...)``,
    which runs it on the nonlinear plant in generated code."""
    return linear.lqr(params, Q, R)


STIFF = {"solve_ivp_method": "Radau", "solve_ivp_kwargs": {"rtol": 1e-8, "atol": 1e-8}}  # see response()


def response(sys: ct.NonlinearIOSystem, T, X0, U=0.0, **kwargs) -> ct.TimeResponseData:
    """``control.input_output_response(sys, T, U, X0)`` with an integrator for this stiff system
    (:data:`STIFF`: SciPy's Radau at ``rtol = atol = 1e-8``; ``kwargs`` win). The closed loops
    have modes near ``-300 +- 460i`` 1/s beside ``-0.12`` 1/s: python-control's default RK45 at
    rtol 1e-3 ends Table I test 2's 10 s 0.033 rad away from :func:`sipctl.simulate`, Radau at
    1e-8 within 1e-9 (``tests/test_control.py``)."""
    T = np.asarray(T, dtype=float)
    if np.ndim(U) == 0:
        U = np.full((sys.ninputs, len(T)), float(U))
    options = {**STIFF, **kwargs}
    return ct.input_output_response(sys, T, U, X0, **options)
