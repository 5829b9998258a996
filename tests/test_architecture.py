"""The runtime's structure: no import circle, the layers in one direction, the library quiet.

An import circle is counted as Python would run it: every ``import`` and ``from ... import``
in ``sipctl/``, at module level and inside functions, except those under ``if TYPE_CHECKING``
(annotations only, never executed). ``from package import name`` is an edge to the package
(its ``__init__.py``) and to ``package.name`` if that is a module.
"""

from __future__ import annotations

import ast
from pathlib import Path

from tests.helpers import ROOT, python

PACKAGE = ROOT / "sipctl"


def _modules() -> dict[str, Path]:
    out = {}
    for f in PACKAGE.rglob("*.py"):
        name = ".".join(f.relative_to(ROOT).with_suffix("").parts)
        out[name.removesuffix(".__init__")] = f
    return out


def _type_checking_lines(tree: ast.AST) -> set[int]:
    blocks = [i for i in ast.walk(tree) if isinstance(i, ast.If) and "TYPE_CHECKING" in ast.unparse(i.test)]
    return {n.lineno for i in blocks for n in ast.walk(i) if hasattr(n, "lineno")}


def import_graph() -> dict[str, set[str]]:
    """``module -> modules it imports`` within ``sipctl`` (the package ``sipctl`` itself aside)."""
    mods = _modules()
    edges: dict[str, set[str]] = {m: set() for m in mods}
    for m, f in mods.items():
        tree = ast.parse(f.read_text())
        skip = _type_checking_lines(tree)
        base = m.split(".") if f.name == "__init__.py" else m.split(".")[:-1]
        for node in ast.walk(tree):
            if getattr(node, "lineno", None) in skip:
                continue
            targets: list[str] = []
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                mod = (".".join(base[:len(base) - node.level + 1] + ([node.module] if node.module else []))
                       if node.level else (node.module or ""))
                targets = [mod, *(f"{mod}.{a.name}" for a in node.names)]
            for t in targets:
                while t and t not in mods:
                    t = t.rpartition(".")[0]
                if t and t not in (m, "sipctl"):
                    edges[m].add(t)
    return edges


def circles(edges: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected sets of more than one module (or a module importing itself)."""
    def reach(a: str) -> set[str]:
        stack, seen = [a], set()
        while stack:
            for w in edges[stack.pop()]:
                if w not in seen:
                    seen.add(w)
                    stack.append(w)
        return seen

    r = {m: reach(m) for m in edges}
    out, done = [], set()
    for m in sorted(edges):
        if m in done or m not in r[m]:
            continue
        comp = sorted(x for x in edges if x in r[m] and m in r[x])
        done |= set(comp)
        out.append(comp)
    return out


def test_the_checker_finds_a_circle():
    assert circles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_no_import_circle_in_the_runtime():
    assert circles(import_graph()) == []


def test_the_library_never_prints():
    """Diagnostics go to the ``sipctl`` logger or to :mod:`warnings`; only the command line
    (``sipctl/cli/``) writes to stdout or stderr itself."""
    offenders = []
    for m, f in _modules().items():
        if m.startswith("sipctl.cli"):
            continue
        tree = ast.parse(f.read_text())
        offenders += [f"{m}:{n.lineno}" for n in ast.walk(tree)
                      if isinstance(n, ast.Call) and getattr(n.func, "id", None) == "print"]
        offenders += [f"{m}:{n.lineno}" for n in ast.walk(tree)
                      if isinstance(n, ast.Attribute) and n.attr in ("stdout", "stderr")
                      and getattr(n.value, "id", None) == "sys" and not m.startswith("sipctl.log")]
    assert offenders == []


def test_importing_and_drawing_with_the_plots_leaves_the_matplotlib_backend_as_it_was():
    """``import sipctl.plots`` used to call ``matplotlib.use("Agg")``, switching a notebook's
    backend; the figures draw on their own Agg canvas and choose none."""
    code = ("import matplotlib\nmatplotlib.use('svg')\n"
            "import sipctl.plots, sipctl.plots.runs, sipctl.plots.analysis, sipctl.plots.sweeps\n"
            "import sipctl.plots.animation, sipctl.paper.figures, sipctl.cli.commands\n"
            "import sipctl\n"
            "traj = sipctl.simulate('table1-1', t_final=0.5)\n"
            "traj.plot().canvas.draw()\n"
            "print(matplotlib.get_backend())\n")
    env = {k: v for k, v in __import__("os").environ.items() if k != "MPLBACKEND"}
    out = python(code, env=env)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "svg"


def test_subpackages_are_reachable_without_their_own_import():
    """``import sipctl; sipctl.control.plant()`` (SciPy's lazy submodules); ``import sipctl``
    itself loads neither NumPy nor CasADi."""
    code = ("import sys, sipctl\nlight = 'numpy' not in sys.modules and 'casadi' not in sys.modules\n"
            "sys_ = sipctl.control.plant()\n"
            "print(light, sys_.nstates, sipctl.simulation.INTEGRATORS['radau'].name,\n"
            "      sipctl.sweeps.basin.__name__)\n")
    out = python(code)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["True", "4", "radau", "basin"]


def test_every_dotted_reference_in_the_docs_and_docstrings_resolves():
    """``sipctl.x.y`` in the README, docs/, the benchmarks' notes and the code's docstrings names
    something that exists: a docstring that describes a path the code no longer has is a defect."""
    import importlib
    import re

    def resolves(ref: str) -> bool:
        parts = ref.split(".")
        for i in range(len(parts), 0, -1):
            try:
                obj = importlib.import_module(".".join(parts[:i]))
            except ImportError:
                continue
            try:
                for p in parts[i:]:
                    obj = getattr(obj, p)
            except AttributeError:
                return False
            return True
        return False

    files = [ROOT / "README.md", *(ROOT / "docs").glob("*.md"), *(ROOT / "benchmarks").glob("*.md"),
             *PACKAGE.rglob("*.py"), *(ROOT / "derive").glob("*.py")]
    pattern = re.compile(r"\bsipctl(?:\.[A-Za-z_]\w*)+")
    stale = sorted({f"{f.relative_to(ROOT)}: {m.group(0)}" for f in files
                    for m in pattern.finditer(f.read_text())
                    if not m.group(0).endswith((".py", ".md", ".json")) and not resolves(m.group(0))})
    assert stale == []


def test_every_file_the_docs_and_docstrings_name_exists():
    """``sipctl/simulation/radau.py``, ``tests/derive/test_codegen.py``, ``docs/model.md``: the paths
    the README, docs/ and the code's docstrings and messages name are there."""
    import re

    files = [ROOT / "README.md", *(ROOT / "docs").glob("*.md"), *(ROOT / "benchmarks").glob("*.md"),
             *PACKAGE.rglob("*.py"), *(ROOT / "derive").glob("*.py"), *(ROOT / "tests").rglob("*.py")]
    pattern = re.compile(r"(?<![\w/.-])((?:sipctl|derive|tests|docs|benchmarks)/[\w/]+\.(?:py|md))")
    missing = sorted({f"{f.relative_to(ROOT)}: {m.group(1)}" for f in files
                      for m in pattern.finditer(f.read_text()) if not (ROOT / m.group(1)).exists()})
    assert missing == []


def test_an_application_that_configured_the_logger_first_keeps_its_configuration():
    """Importing sipctl after ``logging.getLogger("sipctl").setLevel(WARNING)`` keeps WARNING
    (the library's INFO default only fills a level nobody set), and a handler set up first is
    the only one."""
    code = ("import logging\nlog = logging.getLogger('sipctl')\nlog.setLevel(logging.WARNING)\n"
            "import sipctl.log\nassert log.level == logging.WARNING, log.level\n"
            "assert log.handlers == [sipctl.log.DEFAULT_HANDLER]\n")
    done = python(code, timeout=60)
    assert done.returncode == 0, done.stderr
    code = ("import logging\nlog = logging.getLogger('sipctl')\nh = logging.NullHandler()\n"
            "log.addHandler(h)\nimport sipctl.log\nassert log.handlers == [h], log.handlers\n")
    done = python(code, timeout=60)
    assert done.returncode == 0, done.stderr
    default = python("import logging, sipctl.log\nlog = logging.getLogger('sipctl')\n"
                     "assert log.level == logging.INFO and len(log.handlers) == 1", timeout=60)
    assert default.returncode == 0, default.stderr
