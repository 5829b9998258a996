"""The README's Python examples run as written (issue 10: a notebook-style example that runs
as a test)."""

import re

from tests.helpers import ROOT

README = ROOT / "README.md"


def python_blocks() -> list[str]:
    text = README.read_text()
    section = text[text.index("### From Python"):]
    section = section[:section.index("\n## ")]
    return re.findall(r"```python\n(.*?)```", section, re.S)


def test_the_readme_python_examples_run(tmp_path, monkeypatch):
    blocks = python_blocks()
    assert len(blocks) >= 2
    monkeypatch.chdir(tmp_path)
    # the Law example runs on CasADi's virtual machine here (its C compile, ~10 s, is timed by
    # benchmarks/laws.py; tests/test_laws.py holds the compile path)
    from sipctl.model import generated

    generated.backend()  # the built-in functions keep their backend (compiled C where there is a compiler)
    monkeypatch.setenv("SIPCTL_BACKEND", "serialized")
    namespace: dict = {}
    for block in blocks:  # one namespace, as in a notebook
        exec(compile(block, str(README), "exec"), namespace)
    assert (tmp_path / "pd.npz").is_file() and (tmp_path / "pd.params.json").is_file()
