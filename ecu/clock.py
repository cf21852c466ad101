"""The TCU's timers: time differences of the node's clock (float s) compared in whole microseconds, so that a
timeout of 500 ms fires on the tick after 500 ms, not a float rounding earlier or later."""

from __future__ import annotations


def elapsed_us(now_s: float, since_s: float) -> int:
    """Whole microseconds from ``since_s`` to ``now_s`` (both s), rounded to the nearest."""
    return round((now_s - since_s) * 1e6)


def us(duration_s: float) -> int:
    """A duration in s as whole microseconds."""
    return round(duration_s * 1e6)
