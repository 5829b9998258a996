"""Issue 22, point 7: every command-line option has one documented Python name, accepted by the
function its command calls, in one table in the README that cannot go stale."""

import importlib
import inspect
import re
from pathlib import Path

import pytest

import sipctl
from sipctl.cli import names

README = Path(__file__).resolve().parents[2] / "README.md"
BEGIN, END = "<!-- options table: python -m sipctl.cli.names -->", "<!-- end of the options table -->"


def _function(path: str):
    module, _, name = path.rpartition(".")
    return getattr(importlib.import_module(module), name)


def test_the_readme_table_is_the_parsers():
    text = README.read_text()
    assert BEGIN in text and END in text, "the README's options table has lost its markers"
    table = text[text.index(BEGIN) + len(BEGIN):text.index(END)].strip()
    assert table == names.markdown(), "README options table is stale: run python -m sipctl.cli.names"


def test_every_option_of_every_command_is_in_the_table():
    from sipctl.cli.parser import build_parser

    rows = names.options()
    assert {r.command for r in rows} == set(names.API)
    table = names.markdown(rows)
    for r in rows:
        assert ", ".join(f"`{o}`" for o in r.options) in table, r
    sub = next(a for a in build_parser()._actions if hasattr(a, "choices") and a.choices)
    assert set(sub.choices) - {"sweep"} <= set(names.API)  # every command calls a function of the API


@pytest.mark.parametrize("command", sorted(names.API))
def test_each_python_name_is_accepted_by_its_commands_function(command):
    """The keyword reaches the function's own check of its settings: given with a second,
    unknown one (``~probe``, sorted after every name), the error names the probe, so the keyword
    was known, and nothing runs."""
    f = _function(names.API[command])
    params = inspect.signature(f).parameters
    more = any(p.kind is p.VAR_KEYWORD for p in params.values())
    for r in (r for r in names.options() if r.command == command and r.keyword):
        keyword = r.keyword.split("=")[0]
        if keyword in params:
            continue
        assert more, f"{command}: {names.API[command]} takes no {keyword!r} ({r.options})"
        with pytest.raises(sipctl.ParameterError) as caught:
            f(**{keyword: object(), "~probe": 1})
        message = str(caught.value)
        assert re.search(r"unknown setting '~probe'", message), (command, keyword, message)


def test_pd_kp_and_the_negated_flags_have_their_python_names():
    """What a user met: ``--pd-kp`` (K_P of PD) by its option's name in Python; ``--no-refine``
    is ``refine=False``; ``sipctl.assess`` and ``sipctl.reproduce`` take the CLI's names."""
    run = sipctl.simulate(controller="pd", pd_kp=30, t_final=0.1)
    assert run.controller.gains.values[0] == 30
    spelled = {(r.command, r.dest): r.keyword for r in names.options()}
    assert spelled[("optimal", "no_refine")] == "refine=False"
    assert {"tau_max", "control_rate", "delay", "noise_std", "seed", "quantize"} <= set(
        inspect.signature(sipctl.assess).parameters)
    assert "out" in inspect.signature(sipctl.reproduce).parameters
