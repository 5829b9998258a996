"""sipctl: the soft inverted pendulum with affine curvature, IDA-PBC and its baselines.

The runtime loads only the functions that ``make derive`` generated into ``generated/``
(never SymPy): :mod:`sipctl.simulate` (closed-loop runs), :mod:`sipctl.sweeps` (basins,
gain maps, robustness), :mod:`sipctl.equilibria`, :mod:`sipctl.analysis`, and the CLI
:mod:`sipctl.cli`.
"""

__version__ = "0.1.0"
