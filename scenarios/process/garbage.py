"""The garbage collector of a real-time node, run where the period has slack.

CPython collects a generation whenever enough container objects have been allocated since the last
collection: at any point of a tick, the poll before the next deadline included, where a collection is
lateness. A real-time node turns the automatic collector off and makes the same collections, by the same
thresholds, right after each tick's work, when the rest of the period is idle anyway.
"""

from __future__ import annotations

import contextlib
import gc
from collections.abc import Iterator


@contextlib.contextmanager
def collector_off() -> Iterator[None]:
    """The automatic collector off inside (:func:`collect_due` makes its collections), as it was after."""
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was_enabled:
            gc.enable()


def collect_due() -> int | None:
    """Make the collection the automatic collector would have made by now, if one is due: the oldest
    generation whose count is past its threshold (``gc.get_threshold``), once the youngest is. Returns the
    generation collected, or None."""
    young, middle, old = gc.get_count()
    young_limit, middle_limit, old_limit = gc.get_threshold()
    if young_limit == 0 or young <= young_limit:
        return None  # nothing due (or collection switched off by the user's thresholds)
    generation = 2 if old > old_limit else 1 if middle > middle_limit else 0
    gc.collect(generation)
    return generation
