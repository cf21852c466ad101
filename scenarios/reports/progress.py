"""Progress lines on stderr for long work: redrawn in place on a terminal, every 10 % otherwise."""

from __future__ import annotations

import math
import sys
import time
from typing import TextIO


class Progress:
    """A progress line on stderr with rate and ETA: redrawn in place on a terminal, every 10 % otherwise.

    Called as ``progress(done, total, resumed)``; the rate counts only the work done since :meth:`start`
    (``resumed`` items were done before, by an interrupted run)."""

    def __init__(
        self,
        label: str = "sweep",
        unit: str = "engagements",
        stream: TextIO | None = None,
        enabled: bool = True,
    ):
        self.label, self.unit = label, unit
        self.stream = stream or sys.stderr
        self.enabled = enabled
        self.tty = self.stream.isatty()
        self.t0 = time.perf_counter()
        self._last_decile = -1

    def start(self) -> None:
        """The work starts now (the rate is measured from here)."""
        self.t0 = time.perf_counter()

    def __call__(self, done: int, total: int, resumed: int = 0) -> None:
        if not self.enabled:
            return
        elapsed = time.perf_counter() - self.t0
        rate = (done - resumed) / elapsed if elapsed > 0 else 0.0
        eta = (total - done) / rate if rate > 0 else math.inf
        line = (
            f"[{self.label}] {done}/{total} {self.unit} {100 * done / total:5.1f} %  "
            f"{rate:7.1f}/s  ETA {eta:6.1f} s"
            if math.isfinite(eta)
            else ""
        )
        if self.tty:
            print("\r" + line.ljust(78), end="", file=self.stream, flush=True)
        else:
            decile = int(10 * done / total)
            if decile != self._last_decile:
                self._last_decile = decile
                print(line, file=self.stream, flush=True)

    def close(self) -> None:
        if self.enabled and self.tty:
            print(file=self.stream, flush=True)
