"""Benchmarks of sipctl against a plain NumPy/SciPy baseline (``make bench``; not part of
``make test``). ``python -m benchmarks`` measures and writes ``benchmarks/results.md``."""
