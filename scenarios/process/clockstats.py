"""What a node measures of its own clock: ticks, lateness in fixed memory, overruns, frames sent and
refused."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from dctsim.scenarios.results.summaries import LATENESS_RANGE_MS, ClockFigures


class LatenessHistogram:
    """Tick lateness in fixed memory for any run length: counts in 1 µs bins up to 10 ms and 100 µs bins up
    to 1 s (later is counted at 1 s), the exact maximum. Percentiles to the bin's resolution; one beyond
    1 s is given as 1 s (``LATENESS_RANGE_MS``: at least that)."""

    FINE_S, FINE_BINS = 1e-6, 10_000  # 0 … 10 ms
    COARSE_S, COARSE_BINS = 1e-4, 9_900  # 10 ms … 1 s

    def __init__(self) -> None:
        self.counts = np.zeros(self.FINE_BINS + self.COARSE_BINS + 1, dtype=np.int64)
        self.count = 0
        self.max_s = 0.0

    def add(self, lateness_s: float) -> None:
        late = max(0.0, lateness_s)
        fine_end = self.FINE_BINS * self.FINE_S
        if late < fine_end:
            i = int(late / self.FINE_S)
        else:
            i = min(self.FINE_BINS + int((late - fine_end) / self.COARSE_S), len(self.counts) - 1)
        self.counts[i] += 1
        self.count += 1
        self.max_s = max(self.max_s, late)

    def percentile_s(self, q: float) -> float:
        """The ``q``-th percentile (0–100), s: the middle of the bin it falls in."""
        rank = max(1, math.ceil(q / 100.0 * self.count))
        i = int(np.searchsorted(np.cumsum(self.counts), rank))
        if i < self.FINE_BINS:
            return (i + 0.5) * self.FINE_S
        if i >= len(self.counts) - 1:  # beyond the range: known only to be at least its end
            return LATENESS_RANGE_MS / 1e3
        return self.FINE_BINS * self.FINE_S + (i - self.FINE_BINS + 0.5) * self.COARSE_S

    def __bool__(self) -> bool:
        return self.count > 0


@dataclass
class ClockStats:
    """What a node measured of its own clock. Lateness in seconds."""

    clock: str
    ticks: int = 0
    overruns: int = 0
    lateness: LatenessHistogram = field(default_factory=LatenessHistogram, repr=False)
    #: real time: wall-clock time (time.time(), s) of the node's t = 0, to relate nodes' clocks afterwards
    start_wall_s: float | None = None
    #: frames the node put on the bus, per message (clock frames not counted)
    sent: dict[str, int] = field(default_factory=dict)
    #: frames the node received and refused, per message (``other``: an ID the DBC lacks) and reason
    rejected: dict[str, dict[str, int]] = field(default_factory=dict)

    def to_json(self) -> ClockFigures:
        out: ClockFigures = {
            "clock": self.clock,
            "ticks": self.ticks,
            "overruns": self.overruns,
            "frames_sent": dict(self.sent),
            "frames_rejected": {name: dict(reasons) for name, reasons in self.rejected.items()},
        }
        if self.start_wall_s is not None:
            out["start_wall_s"] = self.start_wall_s
        if self.lateness:
            out["lateness_p50_ms"] = round(self.lateness.percentile_s(50) * 1e3, 4)
            out["lateness_p99_ms"] = round(self.lateness.percentile_s(99) * 1e3, 4)
            out["lateness_max_ms"] = round(self.lateness.max_s * 1e3, 4)
        return out
