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



_DASK: dict = {}  # the running cluster of ``dask_cluster``, while the tests that run next use it


@pytest.fixture
def dask_cluster():
    """The address of a local Dask cluster (two worker processes, one thread each) for the tests
    that only submit work to it, shared by such tests that run one after the other (their
    ``xdist_group("dask")`` keeps them together on one xdist worker: one cluster for them all).
    It is started before the test that first asks for it changes ``sys.path``, and closed after
    the last of a run of them (:func:`pytest_runtest_teardown`): an idle cluster takes about a
    tenth of a core. The tests that kill workers or the scheduler start real processes of their
    own (``tests/sweeps/test_cluster.py``)."""
    if "cluster" not in _DASK:
        distributed = pytest.importorskip("distributed")
        # a free port for its HTTP routes: with dashboard_address=None they take 8787, and a second
        # cluster at the same time (another test, another user's) warns that the port is in use
        _DASK["cluster"] = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                                    dashboard_address="127.0.0.1:0")
    return _DASK["cluster"].scheduler_address


def _close_dask() -> None:
    cluster = _DASK.pop("cluster", None)
    if cluster is not None:
        cluster.close()


def pytest_runtest_teardown(item: pytest.Item, nextitem: pytest.Item | None) -> None:
    if nextitem is None or "dask_cluster" not in getattr(nextitem, "fixturenames", ()):
        _close_dask()


def pytest_sessionfinish(session: pytest.Session) -> None:
    _close_dask()  # an interrupted session too
