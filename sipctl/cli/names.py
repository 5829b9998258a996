"""Every command-line option beside its Python name: one table, read off the parser.

Each command calls one function of the Python API (:data:`API`); an option's Python keyword is
its name without the dashes, ``-`` read as ``_`` (``--pd-kp`` is ``pd_kp``, ``--t-final``
``t_final``), except where :data:`SPELLED` says otherwise (a negated flag is the positive
keyword set to ``False``), and a few options only a terminal needs (:data:`CLI_ONLY`). The
README's table is :func:`markdown` (``python -m sipctl.cli.names``); a test checks that it is
the README's and that every keyword is accepted by its command's function.
"""

from __future__ import annotations

import argparse
import re
from dataclasses import dataclass

API = {"simulate": "sipctl.simulate", "compare": "sipctl.compare", "scenarios": "sipctl.scenarios",
       "equilibria": "sipctl.equilibria", "stability": "sipctl.stability", "reproduce": "sipctl.reproduce",
       "assess": "sipctl.assess", "optimal": "sipctl.optimal", "yardstick": "sipctl.yardstick",
       "export": "sipctl.export.export",
       **{f"sweep {s}": "sipctl." + f"sweep_{s}"  # sipctl.sweep_basin, ...
          for s in ("basin", "gains", "robustness", "budget", "delay", "noise")}}

# what only the command line needs; in Python: the result's methods, or nothing
CLI_ONLY = {"help": "-", "verbosity": "`logging` (the `sipctl` logger)", "json": "the result's `.to_dict()`",
            "plot": "the result's `.plot()` (a Matplotlib figure)", "animate": "`sipctl.plots.animate`",
            "shape": "`sipctl.plots.shape_plot`", "size": "`size=` of `sipctl.plots.animate`"}
CLI_ONLY_IN = {("out", "simulate"): "`sipctl.io.write_trajectory`",
               ("out", "optimal"): "`sipctl.io.write_trajectory`",
               ("out", "sweep gains"): "the result's `.to_dict()`"}
SPELLED = {"no_refine": "refine=False", "no_shooting": "shooting=False", "no_pareto": "pareto=False",
           "no_studies": "studies=False"}


_END = re.compile(r"(?<!Sec)(?<!Fig)(?<!Figs)(?<!eq)(?<!Eq)\.\s+(?=[A-Z])|;\s|\s\(default")


@dataclass(frozen=True)
class Option:
    """One option of one command: how it is typed, its Python keyword (``None``: command line
    only, with ``instead`` the Python way to the same thing), and its help's first clause."""

    command: str
    options: tuple[str, ...]
    dest: str
    keyword: str | None
    instead: str
    help: str


def _walk(parser: argparse.ArgumentParser, prefix: tuple[str, ...] = ()):
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from _walk(sub, (*prefix, name))
        elif action.option_strings and prefix:
            yield " ".join(prefix), action


def _first(text: str | None) -> str:
    """The help's first clause: up to a sentence's end (not "eq. (3)", "e.g. 1"), a ``;`` or
    its default."""
    text = " ".join((text or "").replace("%%", "%").split())
    text = _END.split(text, maxsplit=1)[0].rstrip(" .")
    return text + ")" * (text.count("(") - text.count(")"))  # a clause cut inside its parentheses


def options(parser: argparse.ArgumentParser | None = None) -> list[Option]:
    """Every option of every command that calls the API (:data:`API`), in the parser's order."""
    from sipctl.cli.parser import build_parser

    out = []
    for command, action in _walk(parser or build_parser()):
        if command not in API:
            continue
        dest = action.dest
        instead = CLI_ONLY_IN.get((dest, command)) or CLI_ONLY.get(dest)
        keyword = None if instead is not None else SPELLED.get(dest, dest)
        negated = isinstance(action, argparse._StoreFalseAction) or (
            isinstance(action, argparse._StoreConstAction) and action.const is False)
        if keyword == dest and negated:
            keyword = f"{dest}=False"  # --no-early-stop: early_stop=False
        out.append(Option(command, tuple(action.option_strings), dest, keyword, instead or "",
                          _first(action.help)))
    return out


def markdown(rows: list[Option] | None = None) -> str:
    """The README's table: one row per option and Python name, with the commands that take it."""
    rows = options() if rows is None else rows
    merged: dict[tuple, list[str]] = {}
    helps: dict[tuple, str] = {}
    for r in rows:
        python = f"`{r.keyword}`" if r.keyword else f"(CLI only: {r.instead})"
        key = (", ".join(f"`{o}`" for o in r.options), python)
        merged.setdefault(key, []).append(r.command)
        helps.setdefault(key, r.help)
    lines = ["| option | Python | commands | what |", "|---|---|---|---|"]
    for (opts, kw), commands in sorted(merged.items(), key=lambda kv: kv[0][0].lstrip("`-").lower()):
        cmds = "all" if len(commands) == len(API) else ", ".join(commands)
        lines.append(f"| {opts} | {kw} | {cmds} | {helps[(opts, kw)].replace('|', chr(92) + '|')} |")
    return "\n".join(lines)


if __name__ == "__main__":
    print(markdown())
