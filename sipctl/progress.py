"""A progress bar on stderr for long sweeps: redrawn in place on a terminal, a line every
10% otherwise (logs stay readable)."""

from __future__ import annotations

import sys
import time
from typing import TextIO


class ProgressBar:
    """``bar(done, total)`` draws ``label [#####.....] done/total runs, elapsed, ETA``."""

    def __init__(self, label: str, stream: TextIO | None = None, width: int = 30):
        self.label, self.stream, self.width = label, stream or sys.stderr, width
        self.start = time.perf_counter()
        self.tty = hasattr(self.stream, "isatty") and self.stream.isatty()
        self._last_decile = -1

    def __call__(self, done: int, total: int) -> None:
        if done == 0 and total:
            return  # nothing to show yet
        frac = done / total if total else 1.0
        elapsed = time.perf_counter() - self.start
        eta = elapsed / frac - elapsed if frac > 0 else 0.0
        filled = int(round(frac * self.width))
        text = (f"{self.label} [{'#' * filled}{'.' * (self.width - filled)}] {done}/{total} runs, "
                f"{elapsed:.1f} s" + (f", about {eta:.0f} s left" if 0 < frac < 1 else ""))
        if self.tty:
            self.stream.write("\r" + text + ("\n" if done >= total else ""))
        elif int(frac * 10) > self._last_decile or done >= total:
            self._last_decile = int(frac * 10)
            self.stream.write(text + "\n")
        self.stream.flush()
