"""What sipctl says on stderr while it works: status lines and progress bars.

One verbosity for the whole process (:func:`set_verbosity`; the CLI's ``-q`` and ``-v``):

- :data:`QUIET` (``-q``): nothing but warnings and errors;
- :data:`NORMAL` (the default): status lines (:func:`status`) and progress bars;
- :data:`VERBOSE` (``-v``): also :func:`detail` lines (resolved settings, integrator
  statistics, timings) and finer progress in logs.

A :class:`ProgressBar` is redrawn in place (``\\r``, at most 10 times a second) only when its
stream is a terminal; elsewhere (a log file, a pipe, CI) it writes a few plain lines, at 25,
50, 75 and 100 % (every 10 % with ``-v``), and never a carriage return.
"""

from __future__ import annotations

import sys
import time
from typing import TextIO

QUIET, NORMAL, VERBOSE = 0, 1, 2
_level = NORMAL
REDRAW_S = 0.1  # a terminal bar is redrawn at most this often (and always at the end)


def set_verbosity(level: int) -> None:
    """Set the process-wide verbosity (:data:`QUIET`, :data:`NORMAL` or :data:`VERBOSE`)."""
    global _level
    _level = max(QUIET, min(VERBOSE, int(level)))


def verbosity() -> int:
    """The process-wide verbosity."""
    return _level


def status(text: str, stream: TextIO | None = None) -> None:
    """A status line on stderr (not with ``-q``)."""
    if _level >= NORMAL:
        print(text, file=stream or sys.stderr, flush=True)


def detail(text: str, stream: TextIO | None = None) -> None:
    """A detail line on stderr (only with ``-v``)."""
    if _level >= VERBOSE:
        print(text, file=stream or sys.stderr, flush=True)


def is_terminal(stream: TextIO) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):  # no isatty, or a closed stream
        return False


class ProgressBar:
    """``bar(done, total)`` draws ``label [#####.....] done/total unit, elapsed, ETA``; the
    ETA is from the rate since the first call, so a resumed sweep that starts at ``done > 0``
    is not taken to have done those runs in no time.

    Silent with ``-q``. On a terminal the bar is redrawn in place; on anything else it is a
    plain line at every quarter (every tenth with ``-v``).
    """

    def __init__(self, label: str, stream: TextIO | None = None, width: int = 30, unit: str = "runs"):
        self.label, self.stream, self.width, self.unit = label, stream or sys.stderr, width, unit
        self.start = time.perf_counter()
        self.first: int | None = None  # done at the first call: runs a resumed sweep did not do now
        self.tty = is_terminal(self.stream)
        self._last_step = -1
        self._last_draw = -float("inf")

    def text(self, done: int, total: int) -> str:
        """The bar as one line of text, without ``\\r`` or newline."""
        frac = min(done / total, 1.0) if total else 1.0
        elapsed = time.perf_counter() - self.start
        first = self.first or 0  # the rate is that of this process's runs (a resume starts at first)
        eta = elapsed * (total - done) / (done - first) if done > first else 0.0
        filled = int(round(frac * self.width))
        return (f"{self.label} [{'#' * filled}{'.' * (self.width - filled)}] {done}/{total} {self.unit}, "
                f"{elapsed:.1f} s" + (f", about {eta:.0f} s left" if 0 < frac < 1 and done > first else ""))

    def __call__(self, done: int, total: int) -> None:
        if self.first is None:
            self.first = done
        if _level < NORMAL or (done == 0 and total):
            return  # quiet, or nothing to show yet
        finished = done >= total
        now = time.perf_counter()
        if self.tty:
            if not finished and now - self._last_draw < REDRAW_S:
                return
            self._last_draw = now
            self.stream.write("\r" + self.text(done, total) + ("\n" if finished else ""))
        else:
            steps = 10 if _level >= VERBOSE else 4
            step = steps if finished else int(steps * done / total)
            if step <= self._last_step or (step == 0 and not finished):
                return
            self._last_step = step
            self.stream.write(self.text(done, total) + "\n")
        self.stream.flush()
