"""sipctl as a package: a wheel that installs and runs outside the checkout, with every
subpackage and the generated code in it, and ``derive`` not installed."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig
import tomllib
import zipfile
from pathlib import Path

import pytest

from tests.helpers import ROOT


def test_pyproject_lists_every_subpackage_and_not_derive():
    listed = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    found = {".".join(p.parent.relative_to(ROOT).parts) for p in (ROOT / "sipctl").rglob("__init__.py")}
    assert found <= listed and "sipctl._generated" in listed
    assert not any(name.split(".")[0] == "derive" for name in listed)


pytestmark = pytest.mark.xdist_group("wheel")  # one build, on one worker


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    """The wheel ``pip wheel .`` builds from a copy of this checkout's sources (an isolated build,
    as ``python -m build``; in a copy, so that the checkout gets no build/ or egg-info)."""
    src, out = tmp_path_factory.mktemp("src"), tmp_path_factory.mktemp("dist")
    for name in ("pyproject.toml", "README.md", "LICENSE"):
        shutil.copy2(ROOT / name, src / name)
    for name in ("sipctl", "generated"):
        shutil.copytree(ROOT / name, src / name, ignore=shutil.ignore_patterns("__pycache__"))
    proc = subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "-w", str(out),
                           str(src)], capture_output=True, text=True, timeout=600)
    if proc.returncode != 0 and "Could not find a version" in proc.stderr + proc.stdout:
        pytest.skip("no package index to build the wheel with (setuptools): " + proc.stderr.strip()[-200:])
    assert proc.returncode == 0, proc.stdout + proc.stderr
    (path,) = out.glob("sipctl-*.whl")
    return path


def test_the_wheel_carries_the_generated_code_and_the_templates(wheel):
    names = zipfile.ZipFile(wheel).namelist()
    for name in ("manifest.json", "sipctl_generated.c", "sipctl_generated.h", "sipctl_generated.casadi"):
        assert f"sipctl/_generated/{name}" in names
    assert "sipctl/export/templates/cexport/test.c.in" in names
    assert not any(n.startswith("derive/") for n in names)


@pytest.mark.slow
def test_the_installed_wheel_simulates_and_exports_outside_the_checkout(wheel, tmp_path):
    """Installed into a fresh venv (its dependencies taken from this environment's site-packages,
    so that no download is needed), run from a folder outside the checkout: the paper's run and a
    standalone C export work, and the sipctl that ran is the wheel's, not this checkout."""
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
    python = venv / "bin" / "python"
    purelib = "import sysconfig; print(sysconfig.get_paths()['purelib'])"
    site = Path(subprocess.run([str(python), "-c", purelib], capture_output=True, text=True,
                               check=True).stdout.strip())
    # the dependencies (CasADi, NumPy, SciPy, matplotlib) of this environment, after the venv's own
    # packages; a path line of a .pth does not run this environment's .pth files (its editable sipctl)
    (site / "dependencies.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    proc = subprocess.run([sys.executable, "-m", "pip", "--python", str(python), "install", "-q", "--no-deps",
                           "--no-index", str(wheel)], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    work = tmp_path / "elsewhere"
    work.mkdir()
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "SIPCTL_GENERATED")}
    probe = "import sipctl.model.generated as g; print(g.generated_dir())"
    where = subprocess.run([str(python), "-c", probe], capture_output=True, text=True, cwd=work, env=env,
                           check=True).stdout.strip()
    assert Path(where).is_relative_to(venv) and ROOT not in Path(where).parents
    sim = subprocess.run([str(venv / "bin" / "sipctl"), "simulate", "--scenario", "table1-2", "--json"],
                         capture_output=True, text=True, cwd=work, env=env, timeout=600)
    assert sim.returncode == 0, sim.stderr
    assert json.loads(sim.stdout)["status"] == "ok"
    exp = subprocess.run([str(venv / "bin" / "sipctl"), "export", "--controller", "ida-pbc", "--out",
                          str(work / "pkg")], capture_output=True, text=True, cwd=work, env=env, timeout=600)
    assert exp.returncode == 0, exp.stderr
    assert (work / "pkg" / "sip_ida_pbc.c").is_file() and (work / "pkg" / "export.json").is_file()
