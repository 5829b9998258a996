"""Public names of a package, imported on first use (PEP 562; SciPy's and scikit-image's way).

A package's ``__init__.py`` lists what it offers and where each name is defined; nothing is
imported until a name is asked for. So ``import sipctl`` costs no NumPy, CasADi or matplotlib,
``sipctl.control.plant()`` works without its own import, and a package face adds no import
edge between the modules behind it.
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Callable


def attach(package: str, names: dict[str, str]) -> tuple[Callable[[str], object], Callable[[], list[str]]]:
    """``(__getattr__, __dir__)`` for ``package``: ``names`` maps each public name to
    ``"module"`` (the name is that module) or ``"module:attribute"``. A name is imported on
    first use and then kept in the package's namespace."""

    def __getattr__(name: str) -> object:
        target = names.get(name)
        if target is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        module_name, _, attribute = target.partition(":")
        module = importlib.import_module(module_name)
        value = getattr(module, attribute) if attribute else module
        setattr(sys.modules[package], name, value)
        return value

    def __dir__() -> list[str]:
        return sorted(set(vars(sys.modules[package])) | set(names))

    return __getattr__, __dir__
