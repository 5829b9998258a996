"""Control laws of one's own, written as CasADi expressions and run like the built-in ones.

A :class:`Law` is a Python function that *builds* the torque as a CasADi SX expression of the
configuration ``q``, the velocity ``dq``, the target ``q_d``, the gains (by name) and the
model (:class:`Model`: the generated ``B``, ``C``, ``G``, the Hamiltonian, the tip, and the
parameters, all CasADi functions of ``generated/``). :func:`compile_law` closes the loop with
the generated forward dynamics of eq. (1), builds every integrator function with the same
builder as ``generated/`` (:func:`sipctl.simulation.radau.build_drivers`: the error-controlled Radau IIA
driver, its batch version, the fixed steps), emits them as C, compiles them once into the
compile cache (keyed by the hash of that C), and registers them in the catalogue
(:mod:`sipctl.model.catalogue`); from then on the law is a controller like ``ida-pbc``:
``sipctl.simulate(controller=law)``, the sweeps, ``control_rate``.
Without a C compiler the same functions run on CasADi's virtual machine (slower).

The runtime stays free of SymPy: the law is CasADi from the start.

Example, IDA-PBC's law (21) written by hand::

    def ida_pbc(q, dq, q_d, g, model):
        e = (q[0] - q_d[0]) + (q[1] - q_d[1]) / 2
        return (-g["K_B"] * g["K_P"] * e + model.k * (q[0] / 2 + q[1] / 4)
                - g["K_V"] / g["K_B"] * (dq[0] + dq[1] / 2))

    law = Law("my_ida_pbc", ("K_B", "K_P", "K_V"), ida_pbc, defaults=(10, 25, 1))
    traj = sipctl.simulate("table1-2", controller=law)
"""

from __future__ import annotations

import re
import threading
from collections.abc import Callable
from dataclasses import dataclass
from functools import cache

import casadi as ca

from sipctl import checks
from sipctl.errors import ParameterError
from sipctl.model import generated
from sipctl.model.catalogue import ControllerInfo, DefaultGains, GainInfo, catalogue, model
from sipctl.params import Gains
from sipctl.simulation import radau

_NAME = re.compile(r"[a-z][a-z0-9_]{0,40}\Z")


class Model:
    """What a law may use of the SIP, as CasADi expressions of the controller's model
    parameters ``params = [m, l, D, g, beta, k]`` (symbols while the law is built):

    - ``m, l, D, g, beta, k``: the parameters themselves;
    - ``B(q)`` (eq. (1), ``sip_inertia``), ``C(q, dq)`` and ``Cqd(q, dq)`` (``sip_coriolis``),
      ``G(q)`` (``sip_gravity``), ``hamiltonian(q, p)`` and its gradients (eq. (4),
      ``sip_hamiltonian``), ``energy(q, dq)`` (``sip_energy``), ``tip(q)`` (``sip_tip``);
    - ``A`` (the input vector of eq. (5), ``[1, 1/2]^T``) and ``H`` (the Hankel matrix of
      eq. (1)), as the catalogue has them.
    """

    def __init__(self, params):
        info = model()
        self.params = params
        self.used: set[str] = set()  # the roles of the generated functions the law called
        self.A = ca.DM(list(info.A))
        self.H = ca.DM([list(row) for row in info.H])
        for i, name in enumerate(info.parameter_names):
            setattr(self, name, params[i])

    def _f(self, role: str) -> ca.Function:
        # CasADi graphs: they code-generate with the law
        self.used.add(role)
        return generated.load(model().function_name(role), "serialized")

    def B(self, q):
        return self._f("inertia")(q, self.params)

    def C(self, q, dq):
        return self._f("coriolis")(ca.vertcat(q, dq), self.params)[0]

    def Cqd(self, q, dq):
        return self._f("coriolis")(ca.vertcat(q, dq), self.params)[1]

    def G(self, q):
        return self._f("gravity")(q, self.params)

    def hamiltonian(self, q, p):
        """``(H, dH/dq, dH/dp)`` of eq. (4) at ``(q, p)``, ``p = B(q) dq``."""
        return self._f("hamiltonian")(q, p, self.params)

    def energy(self, q, dq):
        return self._f("energy")(ca.vertcat(q, dq), self.params)

    def tip(self, q):
        return self._f("tip")(q, self.params)[0]


PYTHON = "python"  # the controller name of a Python callable


@dataclass(frozen=True)
class Law:
    """A control law ``tau = build(q, dq, q_d, gains, model)``: ``build`` returns a scalar
    CasADi SX expression of its arguments (SX symbols: ``q``, ``dq``, ``q_d`` n_q x 1);
    ``gains`` maps the names in ``gains`` to symbols; ``model`` is a :class:`Model`. ``name``
    (lower case, digits, ``_``) names the controller and its generated functions
    (``ctrl_<name>``, ``integrate_radau_<name>``, ..., in the law's own namespace
    :attr:`namespace`); ``defaults`` are its gains when none
    are given. Building and compiling wait until the law first runs (:func:`compile_law`)."""

    name: str
    gains: tuple[str, ...]
    build: Callable
    defaults: tuple[float, ...] | None = None
    description: str = ""

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not _NAME.match(self.name):
            raise ParameterError(f"a law's name must be lower case letters, digits and _, got {self.name!r}")
        known = catalogue().controllers.get(self.name)
        if self.name in (PYTHON, "nmpc") or (known is not None and known.builtin) or any(
                c.label == self.name for c in catalogue().controllers.values() if c.builtin):
            raise ParameterError(f"{self.name!r} names a built-in controller; give the law another name")
        if not callable(self.build):
            raise ParameterError(f"law {self.name}: build must be a function (q, dq, q_d, gains, model) -> "
                                 f"tau, got {self.build!r}", "build")
        gains = checks.items("gains", self.gains, "a list or tuple of gain names (('K_P', 'K_D'))")
        if not all(isinstance(g, str) and g for g in gains):
            raise ParameterError(f"law {self.name}: gains must be names (text), got {self.gains!r}", "gains")
        object.__setattr__(self, "gains", gains)
        if len(set(self.gains)) != len(self.gains):
            raise ParameterError(f"law {self.name}: gain names repeat: {self.gains}", "gains")
        if self.defaults is not None:
            defaults = checks.items("defaults", self.defaults, "a list or tuple of numbers, one per gain")
            object.__setattr__(self, "defaults", tuple(checks.number("defaults", v) for v in defaults))
            if len(self.defaults) != len(self.gains):
                raise ParameterError(f"law {self.name}: {len(self.defaults)} defaults for "
                                     f"{len(self.gains)} gains", "defaults")

    @property
    def label(self) -> str:
        return self.name

    @property
    def namespace(self) -> str:
        """The namespace of the law's functions in :func:`sipctl.model.generated.function`
        (``law_<name>``): its own, so no name of another law, nor of ``generated/``, can stand
        for one of its functions (``radau_`` + ``adaptive_y`` is ``radau_adaptive_`` + ``y``)."""
        return f"law_{self.name}"

    def validate(self) -> Law:
        """What can be said of the law before it is compiled, said now: ``build`` gives one SX
        torque (built once, symbolically: under a second), and no other law of this process has
        its name. The resolver calls it; compiling waits for the run (:func:`compile_law`)."""
        _claimed(self)  # every time: another law may have taken the name since
        _validated(self)
        return self

    def info(self) -> ControllerInfo:
        """What the catalogue says of the law once it is compiled (its names, gains, defaults,
        functions): the resolver reads it before anything is compiled."""
        values = None if self.defaults is None else tuple(float(v) for v in self.defaults)
        defaults = () if values is None else (DefaultGains(float("-inf"), values, "the law's defaults"),)
        return ControllerInfo(name=self.name, label=self.name, title=self.name,
                              description=self.description or f"user law {self.name}", equation="",
                              formula="", gains=tuple(GainInfo(g) for g in self.gains), defaults=defaults,
                              functions={role: generated.qualified(self.namespace, fn) for role, fn
                                         in radau.function_names(self.name).items()},
                              builtin=False)


class _GainSymbols(dict):
    """A law's gains by name, as its ``build`` sees them: a name it does not have is a
    :class:`ParameterError` naming the ones it has."""

    def __init__(self, law: Law, symbols: ca.SX) -> None:
        super().__init__({g: symbols[i] for i, g in enumerate(law.gains)})
        self.law = law

    def __missing__(self, key):
        names = ", ".join(self.law.gains) or "none"
        raise ParameterError(f"law {self.law.name}: build asked for gain {key!r}; its gains: {names} "
                             "(Law(..., gains=...) names them)", "gains")


def _torque(law: Law, x: ca.SX, q_d: ca.SX, gains: ca.SX, believed: ca.SX, used: set | None = None) -> ca.SX:
    """``law``'s torque as one SX expression of the state ``x``, the target, its ``gains`` and
    the parameters it ``believed``; :class:`ParameterError` for anything else (whatever ``build``
    raises, a CasADi dimension mismatch included, is said in one line, the error its cause).
    ``used`` receives the roles of the model's functions that ``build`` called (``inertia``, ...)."""
    nq = model().n_q
    try:
        seen = Model(believed)
        tau = law.build(x[:nq], x[nq:], q_d, _GainSymbols(law, gains), seen)
        if used is not None:
            used |= seen.used
    except ParameterError:
        raise
    except Exception as err:  # noqa: BLE001 - the user's code: any error is the law's
        first = (str(err).strip().splitlines() or [""])[-1].strip()
        raise ParameterError(f"law {law.name}: building its torque failed ({type(err).__name__}"
                             f"{': ' + first[:200] if first else ''})") from err
    try:
        tau = ca.SX(tau)
    except (NotImplementedError, TypeError, RuntimeError):
        raise ParameterError(f"law {law.name} must return a CasADi SX expression (or a number), "
                             f"got {type(tau).__name__}") from None
    if tau.numel() != 1:
        raise ParameterError(f"law {law.name} must return one torque, got shape {tau.shape}")
    return tau


@cache
def _validated(law: Law) -> None:
    info = model()
    inputs = [ca.SX.sym("x", info.n_x), ca.SX.sym("q_d", info.n_q), ca.SX.sym("gains", len(law.gains)),
              ca.SX.sym("params", len(info.parameters))]
    tau = _torque(law, *inputs)
    try:
        ca.Function(f"probe_{law.name}", inputs, [tau])
    except RuntimeError:  # CasADi: "variables [z] are free"
        known = {str(v) for v in ca.symvar(ca.vertcat(*inputs))}
        free = ", ".join(str(v) for v in ca.symvar(tau) if str(v) not in known)
        raise ParameterError(f"law {law.name}: its torque depends on symbols other than q, dq, q_d, the "
                             f"gains and the model ({free or 'free symbols'}); make them gains") from None


def _quadrature_rules() -> tuple[list[tuple[int, ca.Function]], tuple[float, float]]:
    """The generated forward dynamics of eq. (1) per quadrature rule, ``(x, tau, params) ->
    (qdd, xdot, dxdot_dx)`` as SX functions, inner rule first, and the box of the inner rule
    (``manifest.json``: ``quadrature``), as ``derive/codegen.py`` switches between them."""
    name = model().function_name("forward_dynamics")
    forward = generated.load(name, "serialized")
    quad = generated.manifest()["quadrature"]
    inner = quad["integrators_inner_rule"]
    nodes = (inner["nodes"], quad["nodes"])
    box = tuple(inner[q] for q in model().configuration)
    return [(n, forward.find_function(f"{name}_{n}_nodes")) for n in nodes], box


def closed_loop_functions(law: Law) -> list[ca.Function]:
    """Every function a controller has in ``generated/``, for ``law``, built as
    ``derive/codegen.py`` builds the built-in ones: SX expressions per quadrature rule (each
    with its own CSE and AD), switched to the inner rule inside its box. ``ctrl_<name>``
    ``(x, q_d, params, gains) -> tau`` (commanded); ``closed_loop_<name>`` ``-> (xdot, tau,
    dxdot_dx)`` (``tau`` applied: the generated forward dynamics clip it to ``tau_max``);
    ``xdot_<name>`` and ``closed_loop_jacobian_<name>`` with the plant's ``params`` and the
    controller's ``model`` apart; and the integrators of
    :func:`sipctl.simulation.radau.build_drivers`."""
    info = model()
    nq, n_p = info.n_q, len(info.parameters)
    names_of = radau.function_names(law.name)
    x, q_d = ca.SX.sym("x", info.n_x), ca.SX.sym("q_d", nq)
    params, model_params = ca.SX.sym("params", n_p), ca.SX.sym("model", n_p)
    gains = ca.SX.sym("gains", len(law.gains))

    tau_model, tau_plant = (_torque(law, x, q_d, gains, p) for p in (model_params, params))
    loop_in, names = [x, q_d, params, gains], list(CTRL_INPUTS)
    drive_in, drive_names = [x, q_d, params, gains, model_params], list(radau.XDOT_INPUTS)
    actuator = generated.load(info.function_name("actuator"), "serialized")
    tau_applied = actuator(tau_plant, params)  # clip(tau, -tau_max, tau_max), as the plant applies it
    rules, box = _quadrature_rules()
    built: dict[str, list[ca.Function]] = {"closed_loop": [], "xdot": [], "closed_loop_jacobian": []}
    for nodes, forward in rules:
        xdot_plant = forward(x, tau_plant, params)[1]
        built["closed_loop"].append(ca.Function(
            f"{names_of['closed_loop']}_{nodes}_nodes", loop_in,
            [ca.cse(xdot_plant), tau_applied, ca.cse(ca.densify(ca.jacobian(xdot_plant, x)))],
            names, ["xdot", "tau", "dxdot_dx"]))
        xdot = forward(x, tau_model, params)[1]  # the controller sees its model
        built["xdot"].append(ca.Function(f"{names_of['xdot']}_{nodes}_nodes", drive_in, [ca.cse(xdot)],
                                         drive_names, ["xdot"]))
        built["closed_loop_jacobian"].append(ca.Function(
            f"{names_of['closed_loop_jacobian']}_{nodes}_nodes", drive_in,
            [ca.cse(xdot), ca.cse(ca.densify(ca.jacobian(xdot[nq:], x)))], drive_names, ["f", "jac"]))
    loop, xdot_fn, jac_fn = (radau.switched(names_of[role], fns, box) for role, fns in built.items())
    ctrl = ca.Function(names_of["ctrl"], loop_in, [tau_plant], names, ["tau"])
    return [ctrl, loop, *radau.build_drivers(xdot_fn, law.name, jac_fn).values()]


CTRL_INPUTS = ("x", "q_d", "params", "gains")  # the inputs of every ctrl_<name>, generated or a law's


@cache
def ctrl_function(law: Law) -> ca.Function:
    """``ctrl_<name>`` of ``law`` alone, ``(x, q_d, params, gains) -> tau`` (the commanded
    torque, SX), as :func:`closed_loop_functions` builds it, without the closed loop and its
    integrators (a second, not ten): what ``sipctl export`` writes as C, and what says whether
    two loads of a law are the same law (:func:`digest`)."""
    info = model()
    inputs = [ca.SX.sym("x", info.n_x), ca.SX.sym("q_d", info.n_q), ca.SX.sym("params", len(info.parameters)),
              ca.SX.sym("gains", len(law.gains))]
    tau = _torque(law, inputs[0], inputs[1], inputs[3], inputs[2])
    return ca.Function(radau.function_names(law.name)["ctrl"], inputs, [tau], list(CTRL_INPUTS), ["tau"])


@cache
def model_functions_used(law: Law) -> tuple[str, ...]:
    """The roles of the generated model functions (:class:`Model`: ``inertia``, ``gravity``,
    ...) that ``law``'s torque calls, sorted: none means it evaluates no backbone integral."""
    info = model()
    used: set[str] = set()
    _torque(law, ca.SX.sym("x", info.n_x), ca.SX.sym("q_d", info.n_q), ca.SX.sym("gains", len(law.gains)),
            ca.SX.sym("params", len(info.parameters)), used)
    return tuple(sorted(used))


def digest(law: Law) -> str:
    """The SHA-256 of ``law``'s definition: its name, gains, defaults and its torque as CasADi
    serialises ``ctrl_<name>`` (:func:`ctrl_function`): equal for two loads of the same code,
    in any process."""
    import hashlib

    text = repr((law.name, law.gains, law.defaults)) + ctrl_function(law).serialize()
    return hashlib.sha256(text.encode()).hexdigest()


# --- registry: compiled laws are controllers ------------------------------------------------

_REGISTRY: dict[str, Law] = {}
_LOCK = threading.RLock()  # one compile and registration at a time: threads may run laws at once


@cache
def _compiled(law: Law) -> dict[str, ca.Function]:
    fns = closed_loop_functions(law)
    return generated.runtime_library(law.namespace, fns)


def _claimed(law: Law) -> None:
    """Refuse ``law`` if a different law of this process has its name."""
    known = _REGISTRY.get(law.name)
    if known is not None and known != law:
        raise ParameterError(f"a different law named {law.name!r} is already in use; name this one "
                             "otherwise", "controller")


def compile_law(law: Law) -> Law:
    """Build, compile (once per content: the compile cache is keyed by the C's hash) and
    register ``law`` in the catalogue; returns it. A second law under a name in use is refused.
    Safe from several threads: one compiles, the others wait for it."""
    with _LOCK:
        _claimed(law)
        if _REGISTRY.get(law.name) == law:
            return law
        generated.register(law.namespace, _compiled(law))
        catalogue().register(law.info())
        _REGISTRY[law.name] = law
    return law


# --- the slow, general path: any Python callable -----------------------------------------------


@dataclass(frozen=True)
class PythonLaw:
    """A control law given as a Python callable ``tau = fn(t, x)`` (``x = [theta0, theta1,
    dtheta0, dtheta1]``, ``tau`` in N m): integrated on the generated plant of eq. (1) by
    SciPy's solvers (``scipy-radau``, ``scipy-bdf``, ``scipy-lsoda``), one Python call per
    right-hand side: the slow, general path (:mod:`sipctl.simulation.scipy_solvers`)."""

    fn: Callable
    name: str = PYTHON

    @property
    def label(self) -> str:
        return PYTHON

    title = PYTHON

    @property
    def gains(self) -> Gains:
        return Gains(PYTHON, (), ())

    def torque(self, t: float, x) -> float:
        """``fn(t, x)`` as a float; anything else raises :class:`ParameterError`."""
        try:
            tau = float(self.fn(t, x))
        except (TypeError, ValueError) as err:
            raise ParameterError("the controller callable must return one number tau(t, x), "
                                 f"got: {err}") from None
        return tau


_LOADED: dict[str, tuple] = {}  # the files FILE.py:NAME ran, by path: (the hash of their text, module)
_ORIGINS: dict[int, tuple[Law, LawSource]] = {}  # id(law) -> the law and where it was loaded from


@dataclass(frozen=True)
class LawSource:
    """Where a law of :func:`load_law` came from, as a Dask worker needs it to load the same law
    (:func:`rebuild`): the ``reference`` (``FILE.py:NAME`` or ``module:NAME``), the file's text
    (``None`` for a module: the worker imports it), and the law's :func:`digest`."""

    reference: str
    name: str
    source: str | None
    digest: str


def is_reference(text: str) -> bool:
    """Does the controller name ``text`` point at a law in a file or module (``FILE.py:NAME``,
    ``package.module:NAME``), rather than at the catalogue?"""
    return isinstance(text, str) and ":" in text and not text.startswith(":") and not text.endswith(":")


def _split(reference: str) -> tuple[str, str]:
    where, _, name = reference.rpartition(":")
    if not where or not name.isidentifier():
        raise ParameterError(f"controller {reference!r}: give FILE.py:NAME or module:NAME", "controller")
    return where, name


def _module_of(reference: str, where: str, text: str | None):
    """The module ``where`` of ``reference``: a file's ``text`` run as a module of its own (named
    after the file's absolute path, once per text), or the module imported; the user's errors as
    one :class:`ParameterError` line."""
    import hashlib
    import importlib
    import importlib.util
    from pathlib import Path

    try:
        if text is None:
            return importlib.import_module(where)
        path = Path(where).expanduser().absolute()
        unique = "sipctl_user_law_" + hashlib.sha256(str(path.resolve()).encode()).hexdigest()[:12]
        stamp = hashlib.sha256(text.encode()).hexdigest()
        known = _LOADED.get(unique)
        if known is not None and known[0] == stamp:  # the same file again: the same laws
            return known[1]
        spec = importlib.util.spec_from_loader(unique, loader=None, origin=str(path))
        module = importlib.util.module_from_spec(spec)  # type: ignore[arg-type]
        module.__file__ = str(path)
        exec(compile(text, str(path), "exec"), module.__dict__)  # noqa: S102 - the user's own law file
        _LOADED[unique] = (stamp, module)
        return module
    except Exception as err:  # the user's code: whatever it raises is reported in one line
        raise ParameterError(f"controller {reference!r}: loading {where} failed: {type(err).__name__}: "
                             f"{str(err).splitlines()[0] if str(err) else ''}", "controller") from None


def _law_in(reference: str, module, name: str) -> Law:
    where = reference.rpartition(":")[0]
    if not hasattr(module, name):
        raise ParameterError(f"controller {reference!r}: {where} has no {name}", "controller")
    obj = getattr(module, name)
    if not isinstance(obj, Law) and callable(obj):
        try:
            obj = obj()
        except Exception as err:
            raise ParameterError(f"controller {reference!r}: {name}() failed: {type(err).__name__}: {err}",
                                 "controller") from None
    if not isinstance(obj, Law):
        raise ParameterError(f"controller {reference!r}: {name} is a {type(obj).__name__}, not a sipctl.Law "
                             "(or a function returning one)", "controller")
    return obj


def load_law(reference: str) -> Law:
    """The :class:`Law` that ``reference`` names: ``path/to/file.py:NAME`` (the file is run as a
    module of its own) or ``package.module:NAME`` (imported), where ``NAME`` is a ``Law`` or a
    function of no arguments that returns one; :class:`ParameterError` in one line otherwise
    (``--controller FILE.py:NAME`` on the command line). Where it came from is kept
    (:func:`origin`), so that a Dask worker can load it the same way. A law this process already
    runs under that name with the same definition (:func:`digest`) is that law."""
    from pathlib import Path

    where, name = _split(reference)
    text = None
    if where.endswith(".py"):
        path = Path(where).expanduser()
        if not path.is_file():
            raise ParameterError(f"controller {reference!r}: no file {path}", "controller")
        try:
            text = path.read_text()
        except (OSError, UnicodeDecodeError) as err:
            raise ParameterError(f"controller {reference!r}: cannot read {path}: {err}",
                                 "controller") from None
    law = _law_in(reference, _module_of(reference, where, text), name)
    with _LOCK:
        known = _REGISTRY.get(law.name)
        if known is not None and known != law and digest(known) == digest(law):
            law = known  # the same law loaded again (a copy of the file, a re-run cell): the one running
    _ORIGINS.setdefault(id(law), (law, LawSource(reference, law.name, text, "")))
    return law


def origin(law: Law) -> LawSource | None:
    """Where ``law`` was loaded from by :func:`load_law` (with its :func:`digest`), or ``None``
    for a law made in Python (no Dask worker can load that one)."""
    known = _ORIGINS.get(id(law))
    if known is None or known[0] is not law:
        return None
    src = known[1]
    if not src.digest:
        src = LawSource(src.reference, src.name, src.source, digest(law))
        _ORIGINS[id(law)] = (law, src)
    return src


def shipment(law: Law) -> LawSource:
    """What a Dask worker needs to load ``law`` (:func:`origin`); :class:`ParameterError` for a
    law made in Python, which a worker has no way to load."""
    src = origin(law)
    if src is None:
        raise ParameterError(f"dask workers load a law from its file or module: give the law {law.name} as "
                             "FILE.py:NAME or module:NAME, not as a Python object", "dask")
    return src


_REBUILT: dict[LawSource, Law] = {}


def rebuild(src: LawSource) -> Law:
    """On a Dask worker: the law of ``src`` loaded as :func:`load_law` loads it (the file's text
    as shipped, or the module imported), checked to be the same law (its :func:`digest`), and
    compiled (:func:`compile_law`); once per process. The law this process already runs under
    that name, if it is the same (a worker in the client's process). :class:`ParameterError` in
    one line, naming the worker, if it cannot be loaded or differs."""
    if src in _REBUILT:
        return _REBUILT[src]
    with _LOCK:
        known = _REGISTRY.get(src.name)
        if known is not None and digest(known) == src.digest:
            _REBUILT[src] = known
            return known
        try:
            where, name = _split(src.reference)
            law = _law_in(src.reference, _module_of(src.reference, where, src.source), name)
            if digest(law) != src.digest:
                raise ParameterError(f"controller {src.reference!r} is not the same law here as where the "
                                     "sweep was started (another version of its module?)", "controller")
            compile_law(law.validate())
        except ParameterError as err:
            raise ParameterError(f"on Dask worker {_worker_name()}: {err}", *err.parameters) from None
        _REBUILT[src] = law
    return law


def _worker_name() -> str:
    try:
        from distributed import get_worker

        return get_worker().address
    except (ImportError, ValueError):
        import os
        import socket

        return f"{socket.gethostname()} (pid {os.getpid()})"


def shipments(controllers) -> tuple[LawSource, ...]:
    """What Dask workers need to load the laws of one's own among ``controllers`` (catalogue
    controllers; built-in ones and anything else need nothing): :func:`shipment` of each."""
    out = []
    for c in controllers:
        info = getattr(c, "info", None)
        if isinstance(info, ControllerInfo) and not info.builtin:
            law = _REGISTRY.get(info.name)
            if law is None:
                raise ParameterError(f"controller {info.name} is no law of this process", "controller")
            out.append(shipment(law))
    return tuple(dict.fromkeys(out))
