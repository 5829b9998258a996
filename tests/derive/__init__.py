"""The derivation's tests (derive/, SymPy).

SymPy keeps the results of its operations in LRU caches of 1000 entries each (its default
``SYMPY_CACHE_SIZE``); the derivations here overflow them, so the same differentiations and
expansions are done again and again. Unbounded (``None``), the four files of the ``derive``
xdist group take a sixth less CPU (41.1 -> 34.4 s user, measured; 3 MB more memory). Set before
SymPy is imported: pytest imports this package before its test modules, and no module
collected earlier imports SymPy. A ``SYMPY_CACHE_SIZE`` already set is kept.
"""

import os

os.environ.setdefault("SYMPY_CACHE_SIZE", "None")
