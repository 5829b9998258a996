"""``sipctl export``: one controller of ``generated/`` as a standalone C99 package.

The package is written from the same CasADi functions as ``generated/`` (their serialised
form, :func:`sipctl.model.generated.load`), lowered to C by :class:`casadi.CodeGenerator`, with no
SymPy and nothing re-derived. A law of one's own (``FILE.py:NAME``, ``module:NAME``:
:func:`user_law`) is exported the same way from its ``ctrl_<name>``
(:func:`sipctl.laws.ctrl_function`, built from the law and the generated model), its vectors'
``tau`` computed by that function and its gains its defaults. What goes into ``DIR``:

- ``sip_<c>.c``/``.h``: the control law ``ctrl_<c>`` (CasADi's array interface
  ``sip_<c>_ctrl``) and a plain wrapper with named arguments ``sip_<c>_tau``; no heap, no
  mutable globals (re-entrant), only ``libm``; in ``double`` or ``float``;
- with ``--with-model``: ``sip_<c>_model.c``/``.h``, the forward dynamics of eq. (1)
  (``sip_forward_dynamics``, always ``double``: it stands for the plant in a
  hardware-in-the-loop rig) and ``closed_loop_<c>.c``, the law at a fixed rate with
  zero-order hold on the plant (:func:`closed_loop` runs it);
- ``vectors_<c>.h``/``.csv``: reference inputs and outputs, states of the paper's runs
  (:func:`reference_vectors`), the outputs evaluated by the generated functions in double;
- ``test_<c>.c`` (exits non-zero on a mismatch), ``bench_<c>.c`` (ns per call), a
  ``Makefile``, ``README.md`` and ``export.json`` (what was exported, from what, measured how).

The package is assembled in a temporary folder next to ``DIR``, built and tested there when
a C compiler and ``make`` are present (a package that fails its own test is not published;
with ``float`` that run measures the loss against double), and moved into place with one
rename, so ``DIR`` is never half-written. The export holds ``DIR``'s lock
(:func:`sipctl.io.exclusive`: a second export into it refuses at once) and checks ``DIR`` again
as it publishes; a symbolic link ``DIR`` is the folder it points to, and stays a link.

Adding a controller is one entry of :data:`LAWS`, provided its generated ``ctrl_<c>``
takes ``(x, q_d, params, gains)`` and returns ``tau`` like the others.
"""

from __future__ import annotations

import functools
import json
import math
import os
import re
import shlex
import shutil
import subprocess
import tempfile
import uuid
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path
from typing import TYPE_CHECKING

import casadi as ca
import numpy as np

from sipctl import checks, io
from sipctl.errors import ExportError, OutputError, ParameterError
from sipctl.model import generated
from sipctl.model.catalogue import ControllerInfo, DefaultGains, GainInfo, catalogue, model
from sipctl.model.catalogue import controller as make_controller
from sipctl.params import PhysicalParams
from sipctl.presets import Q_SV, get_scenario, scenarios
from sipctl.simulation.divergence import DIVERGENCE_BOUND
from sipctl.simulation.trajectory import Trajectory

if TYPE_CHECKING:
    from sipctl.laws import Law

TEMPLATES = Path(__file__).parent / "templates" / "cexport"
PRECISIONS = ("double", "float")
MARKER = "export.json"  # what says that a folder holds an export (and which)
LAW_INPUTS = ("x", "q_d", "params", "gains")  # what every exported ctrl_<c> takes

# The reference states: every run of the paper (Table I, Fig. 5), sampled at these times,
# plus each run's state at its theta1 sign changes with theta1 set to exactly 0, plus rest at
# the target q = q_d = 0 for k = 1 and 2.
VECTOR_RUNS = ("table1-1", "table1-2", "table1-3", "table1-4", "table1-5", "table1-6", "fig5-pd",
               "fig5-fl")
VECTOR_T_FINAL = 10.0
VECTOR_TAU_MAX = 1.0  # N m: the actuator limit of one vector per run (its start): the clip is tested
VECTOR_TIMES = (0.0, 0.01, 0.02, 0.05, 0.1, 0.2, 0.5, 1.0, 2.0, 5.0, 10.0)

# The C test's tolerance, |tau - tau_ref| <= abs + rel |tau_ref|, for any compiler and libm.
# Double: the same operations as generated/ (no difference at all with gcc -O2 on x86-64);
# fusing a*b+c (FMA, -ffp-contract=fast) or -ffast-math moves FL by up to 4e-13 relative.
# Float: the loss against double measured on the vectors is 3e-5 (IDA-PBC) and 4e-6 (PD)
# relative, about what rounding the inputs to float costs, and 2e-4 for FL (30 times that).
TOLERANCE = {"double": (1e-11, 1e-11), "float": (1e-3, 1e-3)}
CLOSED_LOOP_BOUND = DIVERGENCE_BOUND  # |state| beyond this stops the C closed loop, as every integrator


@dataclass(frozen=True)
class ExportedLaw:
    """A controller of the catalogue as the export writes it: every fact is the catalogue's
    (:mod:`sipctl.model.catalogue`, read by :func:`laws`) but one of its own, the preset the
    closed-loop program starts from."""

    info: ControllerInfo  # the catalogue's entry: names, gains, defaults, formula, quadrature
    closed_loop: str  # preset whose start, parameters and gains the closed-loop program defaults to
    law: Law | None = None  # a law of one's own (FILE.py:NAME, module:NAME): its ctrl is built from it
    reference: str | None = None  # how it was named: FILE.py:NAME or module:NAME

    name = property(lambda self: self.info.label, doc="How a user names it (``ida-pbc``).")
    generated = property(lambda self: self.info.name, doc="Its generated name: ``ctrl_<generated>``.")
    c = generated  # the C identifier stem: ``sip_<c>_tau``

    @property
    def title(self) -> str:
        """The law as the header names it."""
        if self.law is None:
            return self.info.description
        return self.law.description or f"{self.c} (a sipctl.Law)"

    @property
    def source(self) -> str:
        """Where its ``ctrl_<c>`` comes from, in words."""
        return "sipctl's generated/" if self.reference is None else f"the sipctl.Law {self.reference}"

    @property
    def formula(self) -> str:
        if self.law is None:
            return self.info.formula
        return f"tau = {self.c}(q, qd, q_ref, params, gains): the sipctl.Law {self.reference}"

    @property
    def quadrature(self) -> bool:
        """Does the law evaluate backbone integrals (a law of one's own: does it call ``B``, ``G``,
        ... of the model, :func:`sipctl.laws.model_functions_used`)?"""
        if self.law is None:
            return self.info.quadrature
        from sipctl.laws import model_functions_used

        return bool(model_functions_used(self.law))

    def ctrl(self) -> ca.Function:
        """``ctrl_<c>``, ``(x, q_d, params, gains) -> tau``: generated/'s (serialised), or, for a law
        of one's own, built from it (:func:`sipctl.laws.ctrl_function`, SX)."""
        if self.law is None:
            return generated.load(f"ctrl_{self.generated}", "serialized")
        from sipctl.laws import ctrl_function

        return ctrl_function(self.law)

    @property
    def gains(self) -> dict[str, str]:
        """Gain -> meaning and unit, in the generated order."""
        return {g.name: g.doc for g in self.info.gains}


@cache
def laws() -> dict[str, ExportedLaw]:
    """The exportable controllers: the built-in ones with gains (``none`` has nothing to export),
    each with the preset its closed-loop program starts from: the first preset that runs it from
    the side equilibrium ``q_sv`` (IDA-PBC: Table I, test 2; PD and FL: their runs of Fig. 5),
    else the first preset (Table I, test 1)."""
    presets = list(scenarios().values())
    out = {}
    for info in catalogue().controllers.values():
        if info.builtin and info.gains:
            runs = [sc.name for sc in presets if sc.controller == info.label and sc.q0 == Q_SV]
            out[info.label] = ExportedLaw(info, runs[0] if runs else presets[0].name)
    return out


def law(name: str) -> ExportedLaw:
    """The exportable controller ``name`` (``ida-pbc`` or ``ida_pbc``, ``pd``, ``fl``,
    ``state-feedback``), or a law of one's own, ``FILE.py:NAME`` or ``module:NAME``
    (:func:`user_law`); :class:`ParameterError` naming the choices otherwise."""
    from sipctl.laws import is_reference

    if is_reference(name):
        return user_law(name)
    found = laws().get(name) or next((lw for lw in laws().values() if lw.generated == name), None)
    if found is None:
        raise ParameterError(f"cannot export controller {name!r}; choose from {', '.join(laws())}, or a law "
                             "of one's own as FILE.py:NAME or module:NAME", "controller")
    return found


def user_law(reference: str) -> ExportedLaw:
    """The law of one's own that ``reference`` names (:func:`sipctl.laws.load_law`) as the export
    writes it: its ``ctrl_<name>`` built from it, its vectors with its default gains (it must
    have them), its closed-loop program starting as IDA-PBC's does (Table I, test 2)."""
    from sipctl.laws import load_law

    lw = load_law(reference).validate()
    if lw.defaults is None:
        raise ParameterError(f"export of {reference}: the law {lw.name} has no default gains, which its "
                             "reference vectors and closed-loop program use: give it defaults "
                             "(sipctl.Law(..., defaults=...))", "controller")
    return ExportedLaw(lw.info(), user_law_scenario(), law=lw, reference=reference)


def user_law_scenario() -> str:
    """The preset a law of one's own starts its closed-loop program from: the first that starts at
    the side equilibrium ``q_sv`` (Table I, test 2), else the first."""
    runs = [sc.name for sc in scenarios().values() if sc.q0 == Q_SV]
    return runs[0] if runs else next(iter(scenarios()))


# --- reference vectors ----------------------------------------------------------------------

@dataclass
class Vectors:
    """Reference inputs and outputs of one law (and the plant), one row per vector."""

    x: np.ndarray  # (n, 4) theta0, theta1 [rad], dtheta0, dtheta1 [rad/s]
    q_d: np.ndarray  # (n, 2) [rad]
    params: np.ndarray  # (n, n_p) [m, l, D, g, beta, k, tau_max]
    gains: np.ndarray  # (n, n_gains)
    tau: np.ndarray  # (n,) ctrl_<c> of generated/ [N m]
    xdot: np.ndarray  # (n, 4) sip_forward_dynamics of generated/ at tau
    source: list[str]  # where each state comes from

    def __len__(self) -> int:
        return len(self.tau)


def _param_doc() -> list[tuple[str, str, str]]:
    """``(name, unit, meaning)`` of each model parameter, in the order of ``params``."""
    return [(p.name, p.unit, p.description) for p in model().parameters]


def _law_gains(lw: ExportedLaw, scenario_controller: str, scenario_gains: tuple, k: float) -> tuple:
    """The run's own gains if it ran this law, else the law's example gains (where the paper has
    none), else its defaults at ``k`` (the paper's)."""
    if scenario_controller == lw.name:
        return tuple(scenario_gains)
    if lw.info.example_gains is not None:
        return lw.info.example_gains
    return lw.info.default_gains(k)


@cache
def _reference_run(name: str, t_final: float) -> Trajectory:
    """``sipctl.simulate(name, t_final=t_final)`` once per process (every law samples them)."""
    from sipctl.api import simulate

    traj = simulate(name, t_final=t_final)
    if not traj.ok:
        raise ExportError(f"reference run {name} did not complete: {traj.message}")
    return traj


def reference_vectors(lw: ExportedLaw, runs: Sequence[str] = VECTOR_RUNS, t_final: float = VECTOR_T_FINAL,
                      times: Sequence[float] = VECTOR_TIMES) -> Vectors:
    """Reference vectors for ``lw``: the states of ``sipctl.simulate(run, t_final=...)`` for
    each of the paper's runs at ``times``, and at each sign change of ``theta1`` with
    ``theta1`` set to exactly 0, each run's start under an actuator limited to
    :data:`VECTOR_TAU_MAX` (the plant's clip), and the target at rest; with each run's parameters and this
    law's gains (the run's own if it ran this law). ``tau`` and ``xdot`` are the generated
    functions' (serialised backend, double; a law of one's own: its SX ``ctrl_<name>`` on
    CasADi's virtual machine): the values the export must reproduce."""
    rows: list[tuple] = []
    for name in runs:
        sc = get_scenario(name)
        traj = _reference_run(name, t_final)
        params, q_d = traj.params.vector(), np.asarray(traj.q_d, dtype=float)
        gains = _law_gains(lw, sc.controller, sc.gains, traj.params.k)
        picks = sorted({int(np.argmin(np.abs(traj.t - t))) for t in times if t <= traj.t[-1] + 1e-12})
        for i in picks:
            rows.append((traj.x[i], q_d, params, gains, f"{name} t={traj.t[i]:g} s"))
        limited = PhysicalParams(**{**traj.params.to_dict(), "tau_max": VECTOR_TAU_MAX}).vector()
        rows.append((traj.x[0], q_d, limited, gains, f"{name} t=0 s, tau_max = {VECTOR_TAU_MAX:g} N m"))
        th1 = traj.x[:, 1]
        for i in np.flatnonzero(np.sign(th1[:-1]) * np.sign(th1[1:]) < 0):
            j = i if abs(th1[i]) <= abs(th1[i + 1]) else i + 1
            x = traj.x[j].copy()
            x[1] = 0.0
            rows.append((x, q_d, params, gains, f"{name} t={traj.t[j]:g} s, theta1 := 0"))
    for k in (1.0, 2.0):
        params = PhysicalParams(k=k).vector()
        rows.append((np.zeros(4), np.zeros(2), params, _law_gains(lw, "", (), k),
                     f"rest at q = q_d = 0, k={k:g}"))
    ctrl = lw.ctrl()
    plant = generated.load("sip_forward_dynamics", "serialized")
    x, q_d, params, gains, source = (list(c) for c in zip(*rows, strict=True))
    X, Qd, P = np.array(x, dtype=float), np.array(q_d, dtype=float), np.array(params, dtype=float)
    G = np.array(gains, dtype=float).reshape(len(rows), -1)
    tau = np.array([float(ctrl(X[i], Qd[i], P[i], G[i])) for i in range(len(rows))])
    xdot = np.array([np.asarray(plant(X[i], tau[i], P[i])[1]).ravel() for i in range(len(rows))])
    return Vectors(X, Qd, P, G, tau, xdot, source)


# --- C code ---------------------------------------------------------------------------------

def _renamed(f: ca.Function, name: str, outputs: Sequence[str] | None = None) -> ca.Function:
    """``f`` under a new C name (optionally only some outputs): the same expression graph,
    evaluated by the same operations."""
    xs = f.sx_in()
    outs = f.call(xs)
    keep = [f.name_out().index(o) for o in outputs] if outputs else range(f.n_out())
    return ca.Function(name, xs, [outs[i] for i in keep], f.name_in(), [f.name_out(i) for i in keep])


_FLOAT_LITERAL = re.compile(r"(?<![\w.])(\d+\.\d*(?:[eE][+-]?\d+)?)(?![\w.])")


def _single_precision(c: str) -> str:
    """CasADi's C with ``casadi_real = float`` kept in float throughout: ``<tgmath.h>`` so
    ``sin``, ``sqrt``, ... take the float versions, and float literals (``2.F*a``, not
    ``2.*a``, which would promote to double) in the generated statements."""
    c = c.replace("#include <math.h>\n", "#include <math.h>\n#include <tgmath.h>\n", 1)
    return "\n".join(_FLOAT_LITERAL.sub(r"\1F", line) if re.match(r"\s+a\w*=", line) else line
                     for line in c.split("\n"))


def _casadi_c(functions: Sequence[ca.Function], stem: str, real: str) -> tuple[str, list[str]]:
    """CasADi's C for ``functions`` in one file, and the declarations of its header with
    ``casadi_real``/``casadi_int`` spelled out (so headers of different precision mix)."""
    opts = {"with_header": True, "casadi_real": real, "casadi_int": "long long int",
            "prefix": f"{stem}_", "indent": 2}
    with tempfile.TemporaryDirectory() as tmp:
        cg = ca.CodeGenerator(f"{stem}.c", opts)
        for f in functions:
            cg.add(f)
        cg.generate(tmp + os.sep)
        c = (Path(tmp) / f"{stem}.c").read_text()
        h = (Path(tmp) / f"{stem}.h").read_text()
    if real == "float":
        c = _single_precision(c)
    decls = []
    for line in h.splitlines():
        if line.endswith(";") or re.match(r"#define \w+_SZ_(ARG|RES|IW|W) ", line):
            line = re.sub(r"\bcasadi_real\b", real, line)
            decls.append(re.sub(r"\bcasadi_int\b", "long long int", line))
    return c, decls


def _fmt(v: float) -> str:
    return repr(float(v)) if math.isfinite(v) else "NAN"


def _c_number(v: float) -> str:
    """A C double literal, 17 significant digits (round-trips every double); ``INFINITY`` (no
    actuator limit) and ``NAN`` from ``<math.h>``."""
    v = float(v)
    if math.isnan(v):
        return "NAN"
    if math.isinf(v):
        return "INFINITY" if v > 0 else "-INFINITY"
    return f"{v:.17g}"


def _c_array(values: np.ndarray) -> str:
    """A C initializer of :func:`_c_number` literals."""
    values = np.asarray(values, dtype=float)
    if values.ndim == 1:
        return "{" + ", ".join(_c_number(v) for v in values) + "}"
    return "{\n" + ",\n".join("  " + _c_array(r) for r in values) + "\n}"


def _dims() -> dict[str, str]:
    """The template placeholders of the model's parameter vector: its length and names, and the
    paper's values as a C initializer (no actuator limit: ``INFINITY``)."""
    names = [n for n, _, _ in _param_doc()]
    return {"NP": str(len(names)), "TAU_MAX_INDEX": str(names.index("tau_max")),
            "PARAM_NAMES": " ".join(names), "PARAM_LIST": ", ".join(names),
            "PARAM_EXAMPLE": ", ".join(_c_number(v) for v in PhysicalParams().vector())}


def _params_doc(indent: str) -> str:
    return "\n".join(f"{indent}params[{i}] = {n:<5} {u:<10} {d}" for i, (n, u, d) in enumerate(_param_doc()))


def _law_files(lw: ExportedLaw, real: str, ctrl: ca.Function) -> dict[str, str]:
    """``sip_<c>.c`` and ``sip_<c>.h``: CasADi's code of the law and the plain wrapper."""
    c, stem = lw.c, f"sip_{lw.c}"
    fn = _renamed(ctrl, f"{stem}_ctrl")
    body, decls = _casadi_c([fn], stem, real)
    gains = list(lw.gains)
    xs = fn.sx_in()
    tau = fn.call(xs)[0]
    reads = ", ".join(n for j, (n, _, _) in enumerate(_param_doc()) if ca.depends_on(tau, xs[2][j])) or "none"
    gain_args = "".join(f", {real} {g}" for g in gains)
    proto = (f"{real} {stem}_tau(const {real} q[2], const {real} qd[2], const {real} q_ref[2],\n"
             f"{' ' * (len(real) + len(stem) + 6)}const {real} params[{_dims()['NP']}]{gain_args})")
    gain_doc = "\n".join(f" *   {g:<6} {doc}" for g, doc in lw.gains.items())
    domain = generated.verified_domain()
    quad = (f"It evaluates the backbone integrals by {quadrature_rule()}, verified to "
            f"{domain['max_abs_error']:g} on |theta0| <= {domain['theta0']:.6g}, "
            f"|theta1| <= {domain['theta1']:.6g} rad (outside: {domain['error_outside']})."
            if lw.quadrature else
            "It contains no backbone integral (eq. (21) is affine in q and qd): no domain limit."
            if lw.law is None else "It calls none of the model's functions (no backbone integral): no "
            "domain limit.")
    man = generated.manifest()
    header = f"""/* {stem}.h: the {lw.title} control law of the soft inverted pendulum as a
 * standalone C99 library ({real} precision).
 *
 * Written by `sipctl export --controller {lw.reference or lw.name}\
{' --precision float' if real == 'float' else ''}`
 * from ctrl_{lw.generated} of {lw.source}
 * (generated/'s content hash {man['content_hash'][:16]}, CasADi {ca.__version__}); see README.md.
 * Re-entrant: no heap allocation, no mutable global state; needs only libm. Stack: about
 * {fn.sz_w()} {real} locals per call.
 *
 *   {lw.formula}
 *
 * {_wrap(quad, ' * ')}
 *
 * Inputs (SI units; angles are the curvature coefficients of kappa(s) = theta0 + theta1 s):
 *   q      = [theta0, theta1]            rad
 *   qd     = [dtheta0, dtheta1]          rad/s (the time derivative of q)
 *   q_ref  = [theta0_d, theta1_d]        rad, the target configuration (the paper's q_d)
 *   params = [{_dims()['PARAM_LIST']}]  the model the law uses (this law reads {reads}):
{_params_doc(' *     ')}
 *   gains, in this order:
{gain_doc}
 * Output: tau, the torque at the tip, N m.
 */
#ifndef SIP_{c.upper()}_H
#define SIP_{c.upper()}_H

#ifdef __cplusplus
extern "C" {{
#endif

/* The control law with named arguments: returns tau [N m]. */
{proto};

/* CasADi's array interface to the same function:
 *   arg[0] = x = [theta0, theta1, dtheta0, dtheta1], arg[1] = q_d (= q_ref), arg[2] = params,
 *   arg[3] = gains = [{', '.join(gains)}];  res[0] = &tau;
 *   iw, w: work arrays of {stem}_ctrl_SZ_IW and {stem}_ctrl_SZ_W entries (may be 0: pass
 *   arrays of one element); mem: 0. Returns 0. The rest is CasADi's metadata. */
{chr(10).join(decls)}

#ifdef __cplusplus
}} /* extern "C" */
#endif

#endif /* SIP_{c.upper()}_H */
"""
    loads = "\n  ".join(f"gains[{i}] = {g};" for i, g in enumerate(gains))
    wrapper = f"""
/* ---- the plain interface (sipctl export) ------------------------------------------------ */
#include "{stem}.h"

{proto}
{{
  {real} x[4], gains[{len(gains)} + 1], tau = 0;
  const {real} *arg[{stem}_ctrl_SZ_ARG];
  {real} *res[{stem}_ctrl_SZ_RES];
  long long int iw[{stem}_ctrl_SZ_IW + 1];
  {real} w[{stem}_ctrl_SZ_W + 1];
  x[0] = q[0];
  x[1] = q[1];
  x[2] = qd[0];
  x[3] = qd[1];
  {loads}
  gains[{len(gains)}] = 0;
  arg[0] = x;
  arg[1] = q_ref;
  arg[2] = params;
  arg[3] = gains;
  res[0] = &tau;
  {stem}_ctrl(arg, res, iw, w, 0);
  return tau;
}}
"""
    return {f"{stem}.h": header, f"{stem}.c": body + wrapper}


def _wrap(text: str, prefix: str, width: int = 92) -> str:
    words, lines, line = text.split(), [], ""
    for w in words:
        if line and len(line) + 1 + len(w) > width:
            lines.append(line)
            line = w
        else:
            line = f"{line} {w}" if line else w
    lines.append(line)
    return f"\n{prefix}".join(lines)


def quadrature_rule() -> str:
    q = generated.manifest().get("quadrature", {})
    return f"{q.get('rule', 'Gauss-Legendre')} quadrature with {q.get('nodes', '?')} nodes"


def _model_files(lw: ExportedLaw) -> dict[str, str]:
    """``sip_<c>_model.c``/``.h``: the forward dynamics of eq. (1), always double."""
    stem = f"sip_{lw.c}_model"
    fd = generated.load("sip_forward_dynamics", "serialized")
    full = _renamed(fd, f"sip_{lw.c}_forward_dynamics")
    rhs = _renamed(fd, f"sip_{lw.c}_rhs", outputs=["xdot"])
    actuator = _renamed(generated.load("sip_actuator", "serialized"), f"sip_{lw.c}_actuator")
    body, decls = _casadi_c([full, rhs, actuator], stem, "double")
    domain = generated.verified_domain()
    n_p = _dims()["NP"]
    proto = (f"void sip_{lw.c}_xdot(const double x[4], double tau, const double params[{n_p}], "
             f"double xdot[4])")
    applied_proto = f"double sip_{lw.c}_applied(double tau, const double params[{n_p}])"
    header = f"""/* {stem}.h: the soft inverted pendulum, eq. (1), for hardware-in-the-loop tests of
 * sip_{lw.c} (always double precision: it stands for the plant, not for the controller).
 *
 * Written by `sipctl export --with-model` from sip_forward_dynamics of sipctl's generated/.
 * Re-entrant: no heap allocation, no mutable global state; needs only libm.
 *   B(q) qdd + C(q, qd) qd + G(q) + k H q + beta H qd = A clip(tau, -tau_max, tau_max),   x = [q, qd]
 * (the actuator applies the commanded tau clipped to its limit params[{int(n_p) - 1}] = tau_max;
 * INFINITY: no limit, where the clip is exactly the identity).
 * The backbone integrals are evaluated by {quadrature_rule()}, verified to
 * {domain['max_abs_error']:g} on |theta0| <= {domain['theta0']:.6g}, |theta1| <= \
{domain['theta1']:.6g} rad (outside: {domain['error_outside']}).
 *
 * Inputs: x = [theta0, theta1, dtheta0, dtheta1] (rad, rad/s), tau (N m, commanded), params
 * as in sip_{lw.c}.h ([{_dims()['PARAM_LIST']}]). Output: xdot = [dtheta0, dtheta1, ddtheta0,
 * ddtheta1].
 */
#ifndef SIP_{lw.c.upper()}_MODEL_H
#define SIP_{lw.c.upper()}_MODEL_H

#ifdef __cplusplus
extern "C" {{
#endif

/* xdot = f(x, tau) (only xdot is computed: {rhs.n_instructions()} operations). */
{proto};

/* The torque the actuator applies for the commanded tau: clip(tau, -tau_max, tau_max). */
{applied_proto};

/* CasADi's array interfaces:
 *   sip_{lw.c}_forward_dynamics: arg = {{x, &tau, params}}, res = {{qdd[2], xdot[4], dxdot_dx[16]
 *   (column-major)}}, the whole of sip_forward_dynamics ({full.n_instructions()} operations);
 *   sip_{lw.c}_rhs: arg = {{x, &tau, params}}, res = {{xdot}}, what sip_{lw.c}_xdot calls;
 *   sip_{lw.c}_actuator: arg = {{&tau, params}}, res = {{&tau_applied}}. */
{chr(10).join(decls)}

#ifdef __cplusplus
}} /* extern "C" */
#endif

#endif /* SIP_{lw.c.upper()}_MODEL_H */
"""
    s = f"sip_{lw.c}_rhs"
    wrapper = f"""
/* ---- the plain interface (sipctl export) ------------------------------------------------ */
#include "{stem}.h"

{proto}
{{
  const double *arg[{s}_SZ_ARG];
  double *res[{s}_SZ_RES];
  long long int iw[{s}_SZ_IW + 1];
  double w[{s}_SZ_W + 1];
  arg[0] = x;
  arg[1] = &tau;
  arg[2] = params;
  res[0] = xdot;
  {s}(arg, res, iw, w, 0);
}}

{applied_proto}
{{
  const double *arg[sip_{lw.c}_actuator_SZ_ARG];
  double *res[sip_{lw.c}_actuator_SZ_RES], out;
  long long int iw[sip_{lw.c}_actuator_SZ_IW + 1];
  double w[sip_{lw.c}_actuator_SZ_W + 1];
  arg[0] = &tau;
  arg[1] = params;
  res[0] = &out;
  sip_{lw.c}_actuator(arg, res, iw, w, 0);
  return out;
}}
"""
    return {f"{stem}.h": header, f"{stem}.c": body + wrapper}


def _vector_files(lw: ExportedLaw, v: Vectors, with_model: bool) -> dict[str, str]:
    n_g = v.gains.shape[1]
    model_doc = "; xdot: sip_forward_dynamics at tau." if with_model else "."
    fallback = "the paper's" if lw.law is None else "its defaults"
    gains = np.hstack([v.gains, np.zeros((len(v), 1))])  # one spare column: never zero-length
    src = ",\n".join(f"  {json.dumps(s)}" for s in v.source)
    h = f"""/* vectors_{lw.c}.h: reference vectors for sip_{lw.c}, written by `sipctl export`.
 * States: the paper's runs (sipctl.simulate(preset, t_final={VECTOR_T_FINAL:g}): {', '.join(VECTOR_RUNS)})
 * at t = {', '.join(f'{t:g}' for t in VECTOR_TIMES)} s, each run's state at its theta1 sign
 * changes with theta1 set to 0, and rest at q = q_d = 0; each run's parameters, and the gains
 * of {lw.name} (the run's own if it ran {lw.name}, else {fallback}).
 * tau: ctrl_{lw.generated} of {lw.source} (double){model_doc}
 */
#include <math.h> /* INFINITY: no actuator limit */

#define VEC_N {len(v)}
#define VEC_N_GAINS {n_g}
#define VEC_WITH_MODEL {int(with_model)}

static const double vec_x[VEC_N][4] = {_c_array(v.x)};
static const double vec_q_ref[VEC_N][2] = {_c_array(v.q_d)};
static const double vec_params[VEC_N][{_dims()['NP']}] = {_c_array(v.params)};
static const double vec_gains[VEC_N][VEC_N_GAINS + 1] = {_c_array(gains)};
static const double vec_tau[VEC_N] = {_c_array(v.tau)};
"""
    if with_model:
        h += f"static const double vec_xdot[VEC_N][4] = {_c_array(v.xdot)};\n"
    h += f"static const char *const vec_source[VEC_N] = {{\n{src}\n}};\n"
    head = ["source", "theta0", "theta1", "dtheta0", "dtheta1", "theta0_d", "theta1_d",
            *(n for n, _, _ in _param_doc()), *lw.gains, "tau"]
    if with_model:
        head += ["xdot0", "xdot1", "xdot2", "xdot3"]
    lines = [",".join(head)]
    for i in range(len(v)):
        vals = [*v.x[i], *v.q_d[i], *v.params[i], *v.gains[i], v.tau[i], *(v.xdot[i] if with_model else ())]
        lines.append(",".join([json.dumps(v.source[i]), *(f"{x:.17g}" for x in vals)]))
    return {f"vectors_{lw.c}.h": h, f"vectors_{lw.c}.csv": "\n".join(lines) + "\n"}


_PLACEHOLDER = re.compile(r"@([A-Z0-9_]+)@")


def render(template: str, values: Mapping[str, object]) -> str:
    """Fill ``@NAME@`` placeholders of a template in :data:`TEMPLATES`; every one must be given."""
    text = (TEMPLATES / template).read_text()
    missing = sorted({m for m in _PLACEHOLDER.findall(text) if m not in values})
    if missing:
        raise KeyError(f"{template}: no value for {', '.join(missing)}")
    return _PLACEHOLDER.sub(lambda m: str(values[m.group(1)]), text)


def _program_files(lw: ExportedLaw, real: str, with_model: bool) -> dict[str, str]:
    c, stem = lw.c, f"sip_{lw.c}"
    n_g = len(lw.gains)
    tol_abs, tol_rel = TOLERANCE[real]
    tol_doc = ("double: the same operations as generated/; the margin allows a compiler that fuses "
               "a*b+c (FMA), -ffast-math or another libm (measured: up to 4e-13 relative for FL)"
               if real == "double" else
               "float: single-precision round-off of the inputs and of every operation; the loss "
               "measured at export is in README.md")
    base = {"C": c, "GEN": lw.generated, "SOURCE": lw.source, "REAL": real, "TAU_FN": f"{stem}_tau",
            "CTRL_FN": f"{stem}_ctrl", "N_GAINS": n_g, "LABEL": lw.title, **_dims()}
    loads = ["  load(x, vec_x[i], 4);", "  load(q_ref, vec_q_ref[i], 2);",
             f"  load(params, vec_params[i], {_dims()['NP']});", f"  load(gains, vec_gains[i], {n_g});"]
    gain_args = "".join(f", gains[{i}]" for i in range(n_g))
    files = {
        f"test_{c}.c": render("test.c.in", {
            **base, "TOL_DOC": tol_doc, "TOL_ABS": f"{tol_abs:g}", "TOL_REL": f"{tol_rel:g}",
            "LAW_LOCALS": f"  real x[4], q_ref[2], params[{_dims()['NP']}], gains[{n_g} + 1];",
            "LAW_LOADS": "\n".join(loads), "PLAIN_ARGS": f"&x[0], &x[2], q_ref, params{gain_args}",
            "ARRAY_ARGS": "\n".join(f"  arg[{i}] = {a};" for i, a in
                                    enumerate(("x", "q_ref", "params", "gains")))}),
        f"bench_{c}.c": render("bench.c.in", {
            **base, "BENCH_PLAIN_ARGS": "&in_x[i][0], &in_x[i][2], in_q_ref[i], in_params[i]"
                                        + "".join(f", in_gains[i][{j}]" for j in range(n_g)),
            "BENCH_ARRAY_ARGS": "      arg[0] = in_x[i];\n      arg[1] = in_q_ref[i];\n"
                                "      arg[2] = in_params[i];\n      arg[3] = in_gains[i];"}),
    }
    objs = f"sip_{c}.o" + (f" sip_{c}_model.o" if with_model else "")
    model_rules = ""
    if with_model:
        model_rules = (f"\nsip_{c}_model.o: sip_{c}_model.c sip_{c}_model.h\n"
                       f"\t$(CC) $(STD) $(CFLAGS) -c sip_{c}_model.c -o $@\n\n"
                       f"closed_loop_{c}: closed_loop_{c}.c $(LIB)\n"
                       f"\t$(CC) $(STD) $(CFLAGS) $(LDFLAGS) closed_loop_{c}.c $(LIB) $(LDLIBS) -o $@\n\n"
                       f"closed-loop: closed_loop_{c}\n"
                       f"\t./closed_loop_{c} > closed_loop_{c}.csv\n")
    files["Makefile"] = render("Makefile.in", {
        "C": c, "OBJS": objs, "MODEL_RULES": model_rules,
        "MODEL_ALL_DOC": f" and closed_loop_{c}\n#   make closed-loop  run closed_loop_{c} "
                         f"(its defaults) into closed_loop_{c}.csv" if with_model else "",
        "MODEL_BINS": f" closed_loop_{c}" if with_model else "",
        "MODEL_PHONY": " closed-loop" if with_model else "",
        "MODEL_CLEAN": f" closed_loop_{c}.csv" if with_model else ""})
    if with_model:
        files[f"closed_loop_{c}.c"] = render("closed_loop.c.in", {
            **base, "BOUND": f"{CLOSED_LOOP_BOUND:g}", **closed_loop_defaults(lw),
            "GAIN_NAMES_USAGE": " ".join(lw.gains) or "(none)",
            "LAW_GAIN_ARGS": "".join(f", g[{i}]" for i in range(n_g))})
    return files


def closed_loop_defaults(lw: ExportedLaw) -> dict[str, str]:
    """The closed-loop program's defaults: the start, parameters and gains of ``lw``'s preset,
    10 s (placeholders of ``closed_loop.c.in``)."""
    sc = get_scenario(lw.closed_loop)
    params = PhysicalParams(k=sc.k)
    q0 = sc.start(params)
    gains = _law_gains(lw, sc.controller, sc.gains, sc.k)
    doc = (f"{sc.name}: k = {sc.k:g}, q0 = {sc.q0_text or list(q0)}, q_ref = 0, "
           f"{', '.join(f'{n} = {g:g}' for n, g in zip(lw.gains, gains, strict=True))}, 10 s at 1000 Hz, "
           f"10 RK4 substeps")
    return {"SCENARIO": sc.name, "SCENARIO_DOC": doc, "T_FINAL": "10.0",
            "Q0": ", ".join(f"{v:.17g}" for v in q0), "DQ0": "0.0, 0.0",
            "PARAMS": ", ".join(_c_number(v) for v in params.vector()),
            "GAINS": ", ".join(f"{v:.17g}" for v in gains) or "0"}


# --- the destination ------------------------------------------------------------------------

def check_destination(out: str | Path, force: bool = False) -> Path:
    """``out`` as an absolute :class:`Path` if an export may be written there: it does not
    exist, or is an empty folder, or (with ``force``) holds a previous export; its parent
    folder must be writable (the package is assembled next to it). :class:`OutputError` with
    the reason otherwise, before any work is done."""
    given = Path(out).expanduser().absolute()
    out = io.target_of(given)  # a symbolic link to a folder is that folder; the link stays
    parent = out.parent
    if out.exists() and not out.is_dir():
        raise OutputError(f"cannot export to {out}: it is a file, not a folder")
    if not parent.is_dir():
        raise OutputError(f"cannot export to {out}: folder {parent} does not exist")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise OutputError(f"cannot export to {out}: {parent} is not writable (the package is assembled "
                          "next to it and moved into place)")
    if out.is_dir() and any(out.iterdir()):
        if not force:
            raise OutputError(f"cannot export to {out}: the folder is not empty (--force replaces a "
                              "previous export)")
        if not (out / MARKER).is_file():
            raise OutputError(f"cannot export to {out}: the folder is not empty and holds no sipctl "
                              f"export ({MARKER}); --force replaces only a previous export")
    return out


def _publish(staging: Path, out: Path, force: bool) -> None:
    """Move ``staging`` onto ``out``, checked again (:func:`check_destination`: what was
    checked before the export started may have changed since): absent, empty, or (with
    ``force``) a previous export. The caller holds ``out``'s lock (:func:`sipctl.io.exclusive`)."""
    check_destination(out, force)
    if out.is_dir() and any(out.iterdir()):
        old = out.with_name(f".{out.name}.old-{uuid.uuid4().hex[:8]}")
        os.rename(out, old)
        try:
            os.rename(staging, out)
        except OSError:
            os.rename(old, out)
            raise
        shutil.rmtree(old, ignore_errors=True)
    else:
        os.rename(staging, out)  # an empty folder is replaced too; one that filled up since is not


# --- building and running the package --------------------------------------------------------

def toolchain() -> tuple[str | None, str | None]:
    """``(cc, make)`` found on the path, or ``None`` each (``CC`` as in :mod:`sipctl.model.generated`;
    ``cc`` as one command line, as ``make CC=...`` takes it)."""
    cc = generated.find_compiler()  # a list of arguments
    return (shlex.join(cc) if cc else None), shutil.which("make")


@functools.cache
def _check_compiler(cc: str) -> None:
    """:class:`OutputError` (an environment problem, the CLI's exit 2, not a failed package)
    when ``cc`` cannot compile and link a trivial C program."""
    with tempfile.TemporaryDirectory(prefix="sipctl-cc-probe-") as tmp:
        src = Path(tmp) / "probe.c"
        src.write_text("int main(void) { return 0; }\n")
        try:
            proc = subprocess.run([*shlex.split(cc), str(src), "-o", str(Path(tmp) / "probe")],
                                  capture_output=True, text=True, timeout=60)
            failed = proc.returncode != 0
            why = (proc.stderr or proc.stdout).strip().splitlines()[-1:] or [f"exit {proc.returncode}"]
        except (OSError, subprocess.TimeoutExpired) as err:
            failed, why = True, [str(err)]
    if failed:
        raise OutputError(f"cannot build the exported package: the C compiler {cc!r} does not compile a "
                          f"trivial program ({why[0][:200]}); set CC to a working one")


def build(package: str | Path, *targets: str) -> Path:
    """``make -C package targets`` with the compiler of :func:`toolchain`; :class:`ExportError`
    with the compiler's message on failure, :class:`OutputError` without a toolchain."""
    cc, make = toolchain()
    if cc is None or make is None:
        raise OutputError("cannot build the exported package: no " + ("C compiler (cc, gcc, clang)"
                                                                        if cc is None else "make"))
    _check_compiler(cc)
    package = Path(package)
    proc = subprocess.run([make, "-C", str(package), f"CC={cc}", *targets], capture_output=True, text=True)
    if proc.returncode != 0:
        raise ExportError(f"make {' '.join(targets)} failed in {package}: "
                          f"{(proc.stderr or proc.stdout).strip()[-2000:]}")
    return package


def _self_test(staging: Path, lw: ExportedLaw, v: Vectors, with_model: bool) -> dict:
    """Build the whole package (``make all``) in a scratch copy, run ``test_<c> --print`` and
    compare its results with ``v``."""
    with tempfile.TemporaryDirectory(prefix="sipctl-export-check-") as tmp:
        work = Path(tmp) / "pkg"
        shutil.copytree(staging, work)
        build(work, "all")
        proc = subprocess.run([str(work / f"test_{lw.c}"), "--print"], capture_output=True, text=True)
    if proc.returncode != 0:
        raise ExportError(f"the exported package failed its own test: {proc.stderr.strip()[-2000:]}")
    rows = np.loadtxt(proc.stdout.splitlines()[1:], delimiter=",", ndmin=2)
    tau = rows[:, 1]
    err = np.abs(tau - v.tau)
    big = np.abs(v.tau) >= 1e-6
    out = {"passed": True, "vectors": len(v), "max_abs_error": float(err.max()),
           "max_rel_error": float((err[big] / np.abs(v.tau[big])).max()) if big.any() else 0.0,
           "worst_vector": v.source[int(np.argmax(err))]}
    if with_model:
        out["model_max_abs_error"] = float(np.abs(rows[:, 4:8] - v.xdot).max())
    return out


# --- the export -----------------------------------------------------------------------------

@dataclass
class ExportResult:
    """What :func:`export` wrote and what its self-test measured."""

    out: Path
    law: ExportedLaw
    precision: str
    with_model: bool
    files: list[str]
    vectors: int
    check: dict | None  # the self-test (None: not run, see ``skipped``)
    skipped: str | None = None
    manifest: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        """The ``--json`` summary."""
        return {"out": str(self.out), **self.manifest}


def export(controller: str, out: str | Path, *, force: bool = False, precision: str = "double",
           with_model: bool = False, check: bool = True) -> ExportResult:
    """Write the C99 package of ``controller`` (``ida-pbc``, ``pd``, ``fl``) into ``out``:
    ``sipctl export`` as a function (see the module docstring for what goes in).

    ``precision`` is the law's (``double`` or ``float``); the plant of ``with_model`` is
    always double. Bad input raises :class:`ParameterError` (unknown controller or
    precision) or :class:`OutputError` (``out`` unusable: see :func:`check_destination`)
    before anything is computed; a package that fails its own test raises
    :class:`ExportError`. Either way nothing is left in ``out``. ``check=False`` skips that
    self-test (and so the measurement of the float loss).
    """
    lw = law(controller)
    if precision not in PRECISIONS:
        raise ParameterError(f"unknown precision {precision!r}; choose from {', '.join(PRECISIONS)}")
    out = check_destination(out, force)
    ctrl = lw.ctrl()
    if tuple(ctrl.name_in()) != LAW_INPUTS or tuple(ctrl.name_out()) != ("tau",):
        raise ExportError(f"ctrl_{lw.generated} takes {ctrl.name_in()} -> {ctrl.name_out()}; the export "
                          f"expects {list(LAW_INPUTS)} -> ['tau']")
    v = reference_vectors(lw)
    files = {**_law_files(lw, precision, ctrl), **_vector_files(lw, v, with_model),
             **_program_files(lw, precision, with_model)}
    if with_model:
        files |= _model_files(lw)
    with io.exclusive(out, what="exporting to"):  # a second export into ``out`` refuses at once
        return _assemble(lw, out, force, precision, with_model, check, v, files)


def _assemble(lw: ExportedLaw, out: Path, force: bool, precision: str, with_model: bool, check: bool,
              v: Vectors, files: dict[str, str]) -> ExportResult:
    """Write ``files`` into a staging folder next to ``out``, build and test it there, publish it."""
    try:
        staging = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}.tmp-"))
    except OSError as err:
        raise OutputError(f"cannot export to {out}: {err.strerror or err}") from None
    try:
        for name, text in files.items():
            (staging / name).write_text(text)
        cc, make = toolchain()
        tested, skipped = None, None
        if not check:
            skipped = "not asked for (check=False)"
        elif cc is None or make is None:
            skipped = "no C compiler (cc, gcc, clang) found" if cc is None else "no make found"
        else:
            tested = _self_test(staging, lw, v, with_model)
        manifest = _manifest(lw, precision, with_model, v, tested, skipped, cc,
                             [*sorted(files), "README.md", MARKER])
        (staging / "README.md").write_text(package_readme(lw, precision, with_model, v, manifest))
        (staging / MARKER).write_text(json.dumps(manifest, indent=2, allow_nan=False) + "\n")
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(staging, 0o777 & ~umask)
        _publish(staging, out, force)
    except OutputError:
        raise
    except OSError as err:
        raise OutputError(f"cannot export to {out}: {err.strerror or err}") from None
    finally:
        if staging.exists():
            shutil.rmtree(staging, ignore_errors=True)
    return ExportResult(out, lw, precision, with_model, manifest["files"], len(v), tested, skipped, manifest)


def _manifest(lw: ExportedLaw, real: str, with_model: bool, v: Vectors, check: dict | None,
              skipped: str | None,
              cc: str | None, files: list[str]) -> dict:
    from sipctl import __version__

    man = generated.manifest()
    tol_abs, tol_rel = TOLERANCE[real]
    checked = None
    if check is not None:
        checked = {k: check[k] for k in ("passed", "max_abs_error", "max_rel_error", "worst_vector")}
        checked["compiler"] = cc
        if with_model:
            checked["model_max_abs_error"] = check["model_max_abs_error"]
    return {
        "generator": "sipctl export", "sipctl": __version__, "casadi": ca.__version__,
        "command": (f"sipctl export --controller {lw.reference or lw.name} --out DIR"
                    + (" --precision float" if real == "float" else "")
                    + (" --with-model" if with_model else "")),
        "controller": lw.name, "function": f"ctrl_{lw.generated}", "law": lw.title,
        "generated_content_hash": man["content_hash"], "precision": real, "with_model": with_model,
        "plain_interface": f"sip_{lw.c}_tau", "array_interface": f"sip_{lw.c}_ctrl",
        "gains": list(lw.gains), "params": [n for n, _, _ in _param_doc()],
        "vectors": len(v), "vector_runs": list(VECTOR_RUNS), "vector_t_final": VECTOR_T_FINAL,
        "vectors_outside_verified_domain": outside_domain(v.x),
        "tolerance": {"abs": tol_abs, "rel": tol_rel},
        "check": checked, "check_skipped": skipped,
        "float_vs_double": ({k: checked[k] for k in ("max_abs_error", "max_rel_error", "worst_vector")}
                            if real == "float" and checked else None),
        "quadrature": quadrature_rule() if lw.quadrature else None,
        "verified_domain": generated.verified_domain(),
        "closed_loop": {"program": f"closed_loop_{lw.c}", "scenario": lw.closed_loop} if with_model else None,
        "files": files,
        **({} if lw.law is None else {"user_law": {"reference": lw.reference, "digest": _digest(lw.law),
                                              "defaults": list(lw.law.defaults or ())}}),
    }


def _digest(law: Law) -> str:
    from sipctl.laws import digest

    return digest(law)


def _package_law(man: dict) -> ExportedLaw:
    """The law of an export (its ``export.json``): a built-in controller, or a law of one's own as
    the manifest describes it (its name, gains, defaults; its file is not needed: the package
    holds its C)."""
    own = man.get("user_law")
    if own is None:
        return law(man["controller"])
    defaults = (DefaultGains(float("-inf"), tuple(own["defaults"]), "the law's defaults"),)
    info = ControllerInfo(name=man["controller"], label=man["controller"], title=man["controller"],
                          description=man["law"], equation="", formula="",
                          gains=tuple(GainInfo(g) for g in man["gains"]), defaults=defaults, functions={},
                          builtin=False)
    scenario = (man.get("closed_loop") or {}).get("scenario") or user_law_scenario()
    return ExportedLaw(info, scenario, reference=own["reference"])


def outside_domain(x: np.ndarray) -> int:
    """How many states ``x`` (n, 4) lie outside :func:`sipctl.model.generated.verified_domain`."""
    d = generated.verified_domain()
    return int(np.sum((np.abs(x[:, 0]) > d["theta0"]) | (np.abs(x[:, 1]) > d["theta1"])))


def _outside_note(v: Vectors) -> str:
    d = generated.verified_domain()
    out = [i for i in range(len(v)) if abs(v.x[i, 0]) > d["theta0"] or abs(v.x[i, 1]) > d["theta1"]]
    if not out:
        return ""
    where = "; ".join(f"{v.source[i]}: q = [{v.x[i, 0]:.4g}, {v.x[i, 1]:.4g}]" for i in out)
    return (f"{len(out)} of the vectors lie outside the verified domain below ({where}): there the "
            "reference is the same quadrature, so the test still checks this C against generated/, "
            "but not the quadrature's accuracy.")


def package_readme(lw: ExportedLaw, real: str, with_model: bool, v: Vectors, man: dict) -> str:
    """The package's ``README.md``."""
    c, stem = lw.c, f"sip_{lw.c}"
    domain = man["verified_domain"]
    gains = ", ".join(lw.gains)
    check = man["check"]
    if check is None:
        measured = (f"Not measured at export ({man['check_skipped']}); `make test` prints it.")
    elif real == "float":
        measured = (f"Measured at export on the {len(v)} vectors (float law against the double "
                    f"reference): max |tau - tau_ref| = {check['max_abs_error']:.3g} N m, max relative "
                    f"error {check['max_rel_error']:.3g} (worst: {check['worst_vector']}). The test's "
                    f"tolerance is {man['tolerance']['abs']:g} N m + {man['tolerance']['rel']:g} |tau_ref|.")
    else:
        measured = (f"Measured at export on the {len(v)} vectors: max |tau - tau_ref| = "
                    f"{check['max_abs_error']:.3g} N m (tolerance {man['tolerance']['abs']:g} N m + "
                    f"{man['tolerance']['rel']:g} |tau_ref|).")
    quad = (f"The law evaluates backbone integrals by {man['quadrature']}; it is verified to "
            f"{domain['max_abs_error']:g} (moments) on |theta0| <= {domain['theta0']:.6g} rad, "
            f"|theta1| <= {domain['theta1']:.6g} rad; outside that box the error grows "
            f"({domain['error_outside']}). Keep the robot inside it, or check there."
            if lw.quadrature else
            "This law contains no backbone integral (eq. (21) is affine in q and qd), so it has no "
            f"domain limit; the plant model of `--with-model` does ({man['verified_domain']['theta0']:.6g}, "
            f"{man['verified_domain']['theta1']:.6g} rad, see `{stem}_model.h`).")
    values = {
        **_dims(), "TITLE": lw.title, "C": c, "STEM": stem, "REAL": real, "COMMAND": man["command"],
        "FORMULA": lw.formula, "GAINS": gains,
        "GAIN_ROWS": "\n".join(f"| `{g}` | {doc} |" for g, doc in lw.gains.items()),
        "PARAM_ROWS": "\n".join(f"| `params[{i}]` = `{n}` | {u} | {d} |"
                                for i, (n, u, d) in enumerate(_param_doc())),
        "GAIN_VARS": ", ".join(f"{g} = {_fmt(x)}" for g, x in zip(lw.gains, v.gains[-2], strict=True)),
        "GAIN_ARGS": ", ".join(lw.gains),
        "N": len(v), "RUNS": ", ".join(VECTOR_RUNS), "T_FINAL": f"{VECTOR_T_FINAL:g}",
        "TIMES": ", ".join(f"{t:g}" for t in VECTOR_TIMES), "MEASURED": measured, "QUADRATURE": quad,
        "OUTSIDE": _outside_note(v),
        "HASH": man["generated_content_hash"][:16], "CASADI": man["casadi"], "SIPCTL": man["sipctl"],
        "FUNCTION": man["function"], "SOURCE": lw.source,
        "FALLBACK": "the paper's" if lw.law is None else "its defaults",
        "PRECISION_NOTE": ("The law computes in single precision throughout (`<tgmath.h>`, float "
                           "literals): no double arithmetic on an MCU without a double FPU."
                           if real == "float" else
                           "The law computes in double precision; `--precision float` exports it "
                           "for MCUs without a double FPU."),
        "MODEL": _model_readme(lw, real) if with_model else "",
        "MODEL_FILES": (f"| `{stem}_model.c`, `{stem}_model.h` | the plant, eq. (1), always double "
                        f"(`sip_{c}_xdot`, and CasADi's `sip_{c}_forward_dynamics` with `dxdot_dx`) |\n"
                        f"| `closed_loop_{c}.c` | the law at a fixed rate with zero-order hold on the "
                        f"plant, CSV out (below) |\n" if with_model else ""),
    }
    return render("README.md.in", values)


def _model_readme(lw: ExportedLaw, real: str) -> str:
    c = lw.c
    d = closed_loop_defaults(lw)
    return f"""
## The closed loop from this package alone (`--with-model`)

```sh
make closed_loop_{c}
./closed_loop_{c} > run.csv                 # defaults: {d['SCENARIO_DOC']}
./closed_loop_{c} --rate 200 --t-final 20 --q0 0.785 -0.785 > slow.csv
./closed_loop_{c} --help
```

Exactly what it computes: control instants `t_k = k / rate`, `k = 0..K`, `K = round(t_final
rate)`; at each `t_k` the law is evaluated once on the state `x(t_k)` ({real}) and its `tau_k`
held on `[t_k, t_(k+1))` (zero-order hold); on each period the plant `sip_{c}_xdot` (double) is
integrated by `--substeps` classical RK4 steps of `h = 1 / (rate substeps)` (default 10, so
100 µs at 1 kHz). Output: CSV `t,theta0,theta1,dtheta0,dtheta1,tau`, one row per control
instant (`--every N`: every N-th, and the last), `tau` being `tau_k`. `--params` is the model
the law uses, `--plant` the simulated plant (default: the same). A state beyond
{CLOSED_LOOP_BOUND:g} or not finite stops the run with exit status 3 (rows so far kept); bad
arguments exit 2. From Python: `sipctl.export.closed_loop(DIR, rate=..., ...)` builds it, runs
it and returns a `sipctl.Trajectory`.
"""


# --- running the exported programs ----------------------------------------------------------

def _read_marker(package: str | Path) -> dict:
    path = Path(package) / MARKER
    if not path.is_file():
        raise OutputError(f"{package} holds no sipctl export ({MARKER})")
    return json.loads(path.read_text())


def _vector(value, n: int, what: str) -> list[float]:
    """``n`` finite numbers within the divergence bound (the program's, as a run's:
    :func:`sipctl.checks.vector`)."""
    return checks.vector(what, value, n, DIVERGENCE_BOUND).tolist()


CLOSED_LOOP_ROW_BYTES = 400  # one output row of the closed-loop program: its text and the parsed row


def closed_loop(package: str | Path, *, t_final: float = 10.0, rate: float = 1000.0, substeps: int = 10,
                q0: Sequence[float] | None = None, dq0: Sequence[float] = (0.0, 0.0),
                q_d: Sequence[float] = (0.0, 0.0), params: PhysicalParams | None = None,
                plant: PhysicalParams | None = None,
                gains: Mapping[str, float] | Sequence[float] | None = None, every: int = 1) -> Trajectory:
    """Build (``make`` in ``package``) and run the exported ``closed_loop_<c>`` of ``package``
    (``--with-model``) and return its run as a :class:`~sipctl.simulation.trajectory.Trajectory`.

    Semantics, exactly (the program's, see its source):

    - control instants ``t_k = k / rate``, ``k = 0 .. K``, ``K = round(t_final * rate)``
      (``t_final`` is rounded to whole periods);
    - at ``t_k`` the exported law is evaluated once at ``x(t_k)`` (in the package's
      precision), with ``params`` as its model, and ``tau_k`` is held on ``[t_k, t_{k+1})``
      (zero-order hold);
    - each period integrates the exported plant (``sip_<c>_xdot``, double, parameters
      ``plant``, default ``params``) by ``substeps`` classical RK4 steps of
      ``h = 1 / (rate * substeps)``; no error control (at 1 kHz and 10 substeps, h = 100 µs
      against the open-loop plant's fastest mode of about 470 1/s);
    - the samples are ``t_k``, ``x(t_k)`` and ``tau = tau_k`` at every ``every``-th instant and
      the last (whose ``tau`` is the torque the law would apply next);
    - a state beyond ``1e6`` or non-finite stops the run: ``status = "diverged"``, the
      samples so far kept.

    Defaults (``None``): the start, parameters and gains of the controller's preset
    (``table1-2``, ``fig5-pd``, ``fig5-fl``). ``gains`` by name (partial) or in order.

    To compare with the toolkit's own sampled control, put both on the same grid, e.g.
    ``c = closed_loop(pkg, t_final=10, rate=1000, every=10)`` against a simulation of the
    preset with the same hold at 1000 Hz and ``dt = 0.01``: then ``c.t`` equals its ``t``
    and ``np.abs(c.x - s.x).max()`` is the difference of the two integrators alone.
    """
    from sipctl import limits
    from sipctl.angles import parse_integer

    man = _read_marker(package)
    if not man.get("with_model"):
        raise OutputError(f"{package}: exported without --with-model, so it has no closed-loop program")
    lw = _package_law(man)
    sc = get_scenario(lw.closed_loop)
    params = params if params is not None else PhysicalParams(k=sc.k)
    plant = plant if plant is not None else params
    ctrl = make_controller(lw.info, gains if gains is not None else
                           _law_gains(lw, sc.controller, sc.gains, sc.k))
    q0 = _vector(q0 if q0 is not None else sc.start(params), 2, "q0")
    dq0, q_d = _vector(dq0, 2, "dq0"), _vector(q_d, 2, "q_d")
    t_final = checks.number("t_final", t_final)
    if t_final < 0:
        raise ParameterError(f"t_final must be >= 0 s, got {t_final:g}", "t_final")
    rate = checks.positive("rate", rate, "Hz")
    substeps = parse_integer(substeps, "substeps", minimum=1)
    every = parse_integer(every, "every", minimum=1)

    steps = min(float(t_final) * float(rate), 1e300) * int(substeps)
    if steps > limits.MAX_STEP_ATTEMPTS:  # t_final = 1e9: still running after a minute, before
        raise ParameterError(f"closed_loop: {t_final:g} s at {rate:g} Hz with {int(substeps)} substeps is "
                             f"{steps:.3g} RK4 steps, more than the limit of {limits.MAX_STEP_ATTEMPTS:,.0f} "
                             "of a run", "t_final", "rate")
    limits.check_points(min(float(t_final) * float(rate), 1e300) / int(every) + 1, CLOSED_LOOP_ROW_BYTES,
                        "the closed-loop program's output rows")
    prog = build(package, f"closed_loop_{lw.c}") / f"closed_loop_{lw.c}"
    args = [str(prog), "--t-final", repr(float(t_final)), "--rate", repr(float(rate)),
            "--substeps", str(int(substeps)), "--every", str(int(every)),
            "--q0", *map(repr, q0), "--dq0", *map(repr, dq0), "--q-ref", *map(repr, q_d),
            "--params", *map(repr, params.vector().tolist()), "--plant", *map(repr, plant.vector().tolist())]
    if len(ctrl.gains.values):
        args += ["--gains", *map(repr, ctrl.gains.values)]
    proc = subprocess.run(args, capture_output=True, text=True)
    if proc.returncode not in (0, 3):
        raise ExportError(f"{prog.name} failed (exit {proc.returncode}): {proc.stderr.strip()}")
    table = np.loadtxt(proc.stdout.splitlines()[1:], delimiter=",", ndmin=2) \
        if len(proc.stdout.splitlines()) > 1 else np.zeros((0, 6))
    status, message = ("ok", "") if proc.returncode == 0 else ("diverged", proc.stderr.strip())
    integrator = (f"exported C ({man['precision']} law): zero-order hold at {rate:g} Hz, "
                  f"RK4 with {int(substeps)} steps per period")
    return Trajectory(t=table[:, 0], x=table[:, 1:5], tau=table[:, 5], controller=ctrl, params=plant,
                      q_d=np.asarray(q_d, dtype=float), integrator=integrator, status=status,
                      message=message, stats={"rate_hz": float(rate), "substeps": int(substeps),
                                              "h": 1.0 / (rate * substeps), "precision": man["precision"]},
                      model=params if params != plant else None)


def bench(package: str | Path, calls: int = 200000) -> dict[str, float]:
    """Build and run ``bench_<c>`` of ``package``: ns per call of each function it times (the
    best of its 7 runs of ``calls`` calls)."""
    man = _read_marker(package)
    c = _package_law(man).c
    prog = build(package, f"bench_{c}") / f"bench_{c}"
    proc = subprocess.run([str(prog), str(int(calls))], capture_output=True, text=True, check=True)
    found = re.findall(r"^bench_\w+: (\w+) ([\d.]+) ns/call", proc.stdout, flags=re.M)
    return {name: float(ns) for name, ns in found}
