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


@pytest.fixture(scope="session")
def reproduced(tmp_path_factory):
    """One ``sipctl reproduce --t-final 2 --study none`` (``main`` of the CLI, in a fresh
    interpreter) whose one-time compile is made to take 1.5 s: its process and its output
    folder, for the tests of the command's outputs (``tests/cli/test_cli.py``) and of the
    report's wall times (``tests/paper/test_report.py``), which drew the same figures twice; they
    are marked ``xdist_group("reproduce")``, so that one worker runs it once."""
    from tests.helpers import python

    out = tmp_path_factory.mktemp("reproduce") / "res"
    code = f"""
import functools, sys, time
from sipctl.model import generated
real = generated._library.__wrapped__
@functools.cache
def slow():
    time.sleep(1.5)
    return real()
generated._library = slow
from sipctl.cli.commands import main
sys.exit(main(["reproduce", "--out", {str(out)!r}, "--t-final", "2", "--study", "none"]))
"""
    return python(code, timeout=240), out
