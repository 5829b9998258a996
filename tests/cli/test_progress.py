"""Progress and status output (issue 12, point 8): plain lines on a non-terminal, ``\\r`` bars
only on a terminal, nothing with ``-q``; ``--version``."""

import io

import pytest

from sipctl import __version__
from sipctl.cli import progress
from tests.helpers import sipctl


class Terminal(io.StringIO):
    def isatty(self):
        return True


@pytest.fixture(autouse=True)
def normal_verbosity():
    progress.set_verbosity(progress.NORMAL)
    yield
    progress.set_verbosity(progress.NORMAL)


def run_bar(stream, total=200):
    bar = progress.ProgressBar("sweep basin", stream=stream)
    for done in range(total + 1):
        bar(done, total)
    return stream.getvalue()


def test_a_bar_in_a_log_is_a_few_plain_lines():
    text = run_bar(io.StringIO())
    assert "\r" not in text
    lines = text.splitlines()
    assert len(lines) == 4, lines  # 25, 50, 75, 100 %
    assert lines[-1].startswith("sweep basin [") and "200/200 runs" in lines[-1]


def test_verbose_gives_a_line_every_tenth_in_a_log():
    progress.set_verbosity(progress.VERBOSE)
    assert len(run_bar(io.StringIO()).splitlines()) == 10


def test_a_bar_on_a_terminal_is_redrawn_in_place():
    text = run_bar(Terminal())
    assert text.startswith("\r") and text.endswith("\n") and "200/200 runs" in text
    assert text.count("\n") == 1  # one newline, when done
    assert text.count("\r") < 20  # redrawn at most 10 times a second, not at every call


def test_quiet_prints_nothing():
    progress.set_verbosity(progress.QUIET)
    stream = io.StringIO()
    assert run_bar(stream) == ""
    progress.status("a status line", stream=stream)
    progress.detail("a detail line", stream=stream)
    assert stream.getvalue() == ""


def test_detail_lines_only_when_verbose():
    stream = io.StringIO()
    progress.status("status", stream=stream)
    progress.detail("detail", stream=stream)
    progress.set_verbosity(progress.VERBOSE)
    progress.detail("detail", stream=stream)
    assert stream.getvalue() == "status\ndetail\n"


def test_version_prints_the_package_version_and_exits_0():
    proc = sipctl("--version", process=True)  # nothing at all on stderr: a whole process shows it
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith(f"sipctl {__version__} (generated code ") and proc.stderr == ""


def test_quiet_and_verbose_are_accepted_before_and_after_the_command():
    quiet = sipctl("-q", "reproduce", "--help")
    assert quiet.returncode == 0
    proc = sipctl("simulate", "--t-final", "0.2", "-v")
    assert proc.returncode == 0, proc.stderr
    assert "sipctl simulate: settings {" in proc.stderr and "attempts" in proc.stderr
    proc = sipctl("simulate", "--t-final", "0.2", "-q", process=True)  # a whole process says nothing
    assert proc.returncode == 0 and proc.stderr == ""


def test_the_command_line_gives_its_caller_the_verbosity_back():
    """``sipctl.cli.commands`` in a process that goes on (the API, a notebook, the tests): its
    ``-q``/``-v`` last only for that command."""
    from sipctl.cli import commands as cli

    progress.set_verbosity(progress.NORMAL)
    assert cli.main(["-q", "scenarios", "--json"]) == 0
    assert progress.verbosity() == progress.NORMAL
    assert cli.main(["-v", "stability", "--KB", "0"]) == 2  # an error, too
    assert progress.verbosity() == progress.NORMAL
