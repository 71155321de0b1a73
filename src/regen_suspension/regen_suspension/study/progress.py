"""A progress bar on stderr with the rate and the time left, for the studies."""

from __future__ import annotations

import math
import sys
import time
from typing import TextIO

TTY_INTERVAL_S = 0.1
"""Least time between two redraws on a terminal (s)."""
CLEAR_LINE = "\x1b[K"
"""Erase to the end of the line (what a longer line left)."""


def _clock(seconds: float) -> str:
    """``1:02:03`` / ``2:03`` / ``--`` for an unknown time."""
    if not math.isfinite(seconds):
        return "--"
    s = round(seconds)
    h, rest = divmod(s, 3600)
    m, s = divmod(rest, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m}:{s:02d}"


class Progress:
    """A progress bar: steps done of the total, the rate, the time left, the failures.

    On a terminal it redraws one line, at most ten times a second; elsewhere (a log, a
    pipe) it writes a line for the first and the last step and at most one per
    ``interval_s`` between them.

    Args:
        total: Steps to do.
        label: What is running (the line's start).
        enabled: False writes nothing.
        unit: What a step is, for the rate (``cells/s``).
        width: Characters of the bar.
        interval_s: Least time between two lines when not on a terminal (s).
        stream: Where to write (default: stderr).
    """

    def __init__(
        self,
        total: int,
        label: str,
        enabled: bool = True,
        unit: str = "steps",
        width: int = 30,
        interval_s: float = 5.0,
        stream: TextIO | None = None,
    ) -> None:
        self.total = max(total, 1)
        self.label = label
        self.enabled = enabled
        self.unit = unit
        self.width = width
        self.interval_s = interval_s
        self.stream = stream if stream is not None else sys.stderr
        self.done = 0
        self.failed = 0
        self.start = time.perf_counter()
        self._last_line = -float("inf")
        self._tty = bool(getattr(self.stream, "isatty", lambda: False)())

    @property
    def rate(self) -> float:
        """Steps per second so far (0 before the first)."""
        elapsed = time.perf_counter() - self.start
        return self.done / elapsed if elapsed > 0.0 else 0.0

    @property
    def eta_s(self) -> float:
        """Seconds left at the rate so far (inf before the first step)."""
        rate = self.rate
        return (self.total - self.done) / rate if rate > 0.0 else float("inf")

    def begin(self) -> None:
        """Start the clock now, unless a step is already done (e.g. once the workers run)."""
        if self.done == 0:
            self.start = time.perf_counter()

    def drop(self, n: int) -> None:
        """Take ``n`` steps off the total: they need not run (e.g. found in a journal)."""
        self.total = max(self.total - n, self.done, 1)

    def step(self, what: str = "", failed: bool = False) -> None:
        """Count one finished step (``failed``: it finished with an error)."""
        self.done += 1
        self.failed += int(failed)
        if not self.enabled:
            return
        now = time.perf_counter()
        elapsed = now - self.start
        last = self.done >= self.total
        fails = f", {self.failed} failed" if self.failed else ""
        figures = (
            f"{self.done}/{self.total} {self.rate:.3g} {self.unit}/s, "
            f"{_clock(elapsed)} elapsed, {_clock(self.eta_s)} left{fails}"
        )
        if self._tty:
            if not last and now - self._last_line < TTY_INTERVAL_S:
                return
            self._last_line = now
            filled = round(self.width * self.done / self.total)
            bar = "#" * filled + "." * (self.width - filled)
            end = "\n" if last else ""
            self.stream.write(f"\r{self.label} [{bar}] {figures} {what}{CLEAR_LINE}{end}")
        elif self.done == 1 or last or now - self._last_line >= self.interval_s:
            self.stream.write(f"{self.label}: {figures} {what}\n")
            self._last_line = now
        self.stream.flush()
