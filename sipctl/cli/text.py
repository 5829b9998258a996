"""What the command line prints for people: numbers rounded, values aligned, gains and
controllers named as the paper names them, formulas in the paper's notation, and library
errors with the command's own spelling of its options."""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence

from sipctl.model.catalogue import catalogue


def number(v) -> str:
    """A value for people: 4 significant digits (``7.02``, not ``7.0200000000000005``),
    integers as they are, ``None`` as ``none``."""
    if v is None:
        return "none"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def controller_label(name: str) -> str:
    """How a user names a controller (``ida-pbc`` for the generated ``ida_pbc``)."""
    info = catalogue().controllers.get(name)
    return name if info is None else info.label


def named(values: dict) -> str:
    """``K_B = 10, K_P = 25, K_V = 1`` (``none`` for no values)."""
    return ", ".join(f"{k} = {number(v)}" for k, v in values.items()) or "none"


def named_gains(controller: str, gains) -> str:
    """A controller's gains by their names in the paper; ``gains`` a dict or a list in the
    generated order."""
    if isinstance(gains, dict):
        return named(gains)
    try:
        names = catalogue().controller(controller).gain_names
    except ValueError:  # a controller this process does not know (a law of another session)
        names = ()
    return named(dict(zip(names, gains, strict=True))) if len(names) == len(gains) else str(gains)


UNITS = {"th0_range": "rad", "th1_range": "rad", "q0": "rad", "q_d": "rad", "t_final": "s", "dt_out": "s",
         "tol": "rad", "median_time_to_reach_s": "s", "max_peak_torque": "N m", "d_max": "s",
         "resolution": "s", "control_rate": "Hz", "delay": "s", "box_area_rad2": "rad^2"}


def summary_value(key: str, value, summary: dict) -> str:
    """One entry of a sweep's summary, with its unit."""
    text = _summary_text(key, value, summary)
    return f"{text} {UNITS[key]}" if key in UNITS and value is not None else text


def _summary_text(key: str, value, summary: dict) -> str:
    if key == "all_starts_reached_from_tau_max" and isinstance(value, dict):  # None: no limit swept
        return named({c: "never" if v is None else v for c, v in value.items()})
    if key == "controller":
        return controller_label(value)
    if key == "gains":
        return named_gains(summary.get("controller", ""), value)
    if key == "grid" and isinstance(value, list):
        return " x ".join(map(str, value))
    if (key.endswith("_fraction") or key == "success_rate") and isinstance(value, float):
        return f"{100 * value:.1f} %"
    if isinstance(value, dict):
        return named(value)
    if isinstance(value, list):
        return "[" + ", ".join(number(v) for v in value) + "]"
    return number(value)


def aligned(rows: Sequence[tuple[str, str]], indent: str = "  ") -> str:
    """``key   value`` lines with the values in one column."""
    width = max((len(k) for k, _ in rows), default=0)
    return "\n".join(f"{indent}{k:<{width}}  {v}" for k, v in rows)


def table(rows: Sequence[Sequence[str]], header: Sequence[str]) -> str:
    """Rows of text in aligned columns under ``header``."""
    widths = [max(len(r[i]) for r in [header, *rows]) for i in range(len(header))]
    return "\n".join("  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip()
                     for r in [header, *rows])


def cell(key: str, value) -> str:
    """One result of a study in a table: ``-`` for none, rates in percent."""
    if value is None:
        return "-"
    return f"{100 * value:.1f} %" if key.endswith("_rate") else number(value)


def by_controller_tables(per: Mapping[str, Mapping[str, Mapping]], fields: Mapping[str, str],
                         column: str) -> str:
    """A study's results per controller (rows) and per value of what it varies (columns, named
    ``column``), one table per entry of ``fields`` (``{key: title}``); rates in percent."""
    out = []
    for key, title in fields.items():
        cols = list(next(iter(per.values())))
        rows = []
        for name, row in per.items():
            rows.append([name, *(cell(key, row[c].get(key)) for c in cols)])
        out.append(f"  {title}:\n" + "\n".join("    " + line for line in
                                                table(rows, [f"{column} =", *cols]).splitlines()))
    return "\n".join(out)


def eigenvalues_text(pairs: Sequence[Sequence[float]]) -> str:
    """``[re, im]`` pairs as ``-300 +- 460i, -0.12`` (a conjugate pair once)."""
    out = []
    for real, im in pairs:
        if im < 0 and [real, -im] in [list(p) for p in pairs]:
            continue
        out.append(f"{real:.4g} +- {abs(im):.4g}i" if im else f"{real:.4g}")
    return ", ".join(out)


def math_text(formula: str) -> str:
    """A formula as SymPy prints it (``3*g**2*l**2``) in the notation of the paper's text
    (``3 g^2 l^2``): powers with ``^``, products by juxtaposition."""
    return re.sub(r"(?<=[\w)])\*(?=[\w(])", " ", formula.replace("**", "^"))


def in_cli_terms(message: str, parameters: Sequence[str], options: Mapping[str, str]) -> str:
    """A library error's ``message`` as the command line says it: each Python setting the error
    names (``parameters``) spelt as the command's option (``t_final`` -> ``--t-final``), where
    ``options`` (Python name -> option string) has one."""
    for name in parameters:
        option = options.get(name)
        if option:
            # the name as a word of the text, not inside a path, a package (sipctl[dask]) or a quote
            message = re.sub(rf"(?<![\w\-\[./'\"]){re.escape(name)}(?![\w\-\]./'\"])", option, message)
    return message
