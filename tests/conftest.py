"""Suite-wide set-up: the generated C is compiled (or found in the cache) once, before any test.

On a fresh cache the compile takes about a minute. Done here, in the process that runs the
session (with pytest-xdist: the controller, before it starts its workers), it happens once, and
no test's subprocess prints the compile message or waits on the cache's lock in its place.
The tests of the cache itself use their own caches and a tiny generated folder
(``tests/model/test_cache.py``).
"""

from __future__ import annotations

import pytest


def pytest_sessionstart(session: pytest.Session) -> None:
    if hasattr(session.config, "workerinput"):  # an xdist worker: the controller has done it
        return
    from sipctl.model import generated

    try:
        generated.backend()
    except generated.GeneratedCodeError:
        pass  # stale or missing generated code: the tests that check it say so
