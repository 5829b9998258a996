"""The generated model: the functions of ``generated/`` and what the runtime knows of them.

- :mod:`sipctl.model.generated`: loading (and compiling once) the functions ``make derive``
  wrote, checked against the manifest;
- :mod:`sipctl.model.calls`: calling them from NumPy without copies;
- :mod:`sipctl.model.catalogue`: what the manifest says of the model and its controllers (names,
  gains, defaults, equations), and the laws registered at run time;
- :mod:`sipctl.model.equilibrium`: the equilibria of eq. (2) and their stability (Fig. 2);
- :mod:`sipctl.model.stability`: eq. (3) and the exact closed-loop gain bound (Fig. 3).
"""

from sipctl._lazy import attach

__getattr__, __dir__ = attach(__name__, {
    "generated": "sipctl.model.generated", "calls": "sipctl.model.calls",
    "catalogue": "sipctl.model.catalogue", "equilibrium": "sipctl.model.equilibrium",
    "stability": "sipctl.model.stability",
})
