"""What both configurations' TCUs share of their input monitoring and fault bookkeeping: a debounced
condition, the faults of a lost position input, and the record of every fault occurrence (counted, logged
with its time)."""

from __future__ import annotations

from collections import deque
from collections.abc import Iterator
from itertools import islice
from typing import Generic, TypedDict, TypeVar

from dctsim.ecu.states import FaultCode

#: a position input's COM status → the fault it is (the sleeve's, or a rail's)
POSITION_LOST = {"TIMEOUT": FaultCode.SLEEVE_SIGNAL_TIMEOUT, "E2E_ERROR": FaultCode.SLEEVE_SIGNAL_E2E}


class FaultCount(TypedDict):
    """How often a fault occurred (rising edges) and when first and last (s)."""

    count: int
    first_s: float
    last_s: float


class FaultLogEntry(TypedDict, total=False):
    """One occurrence of a fault: when (s), which (its name), in which SyncState (name), and where (the whole
    gearbox: the rail, gear or shaft it concerns)."""

    t: float
    fault: str
    state: str
    where: str


class Debounce:
    """A condition that must hold ``n`` samples in a row to set, and fail ``n`` in a row to clear."""

    def __init__(self, n: int):
        self.n, self.active, self._run = n, False, 0

    def sample(self, bad: bool) -> bool:
        if bad != self.active:
            self._run += 1
            if self._run >= self.n:
                self.active, self._run = bad, 0
        else:
            self._run = 0
        return self.active


T = TypeVar("T")
#: what a TCU keeps of each of its logs (requests, faults): the latest entries; a bus that toggles a request
#: or a fault every tick for hours must not grow its memory without end
MAX_LOG_ENTRIES = 10_000


class BoundedLog(Generic[T]):
    """An append-only log keeping its latest ``keep`` entries; :attr:`total` counts every entry appended,
    and :meth:`since` gives those appended after a reader's last look (by that count)."""

    def __init__(self, keep: int = MAX_LOG_ENTRIES):
        self._items: deque[T] = deque(maxlen=keep)
        self.total = 0

    def append(self, item: T) -> None:
        self._items.append(item)
        self.total += 1

    def since(self, seen: int) -> list[T]:
        """The entries appended after the first ``seen`` (those still kept)."""
        first = self.total - len(self._items)
        return list(islice(self._items, max(0, seen - first), None))

    @property
    def dropped(self) -> int:
        """Entries no longer kept (the oldest)."""
        return self.total - len(self._items)

    def __len__(self) -> int:
        return len(self._items)

    def __iter__(self) -> Iterator[T]:
        return iter(self._items)

    def __getitem__(self, k: int) -> T:
        return self._items[k]

    def __bool__(self) -> bool:
        return bool(self._items)

    def __eq__(self, other: object) -> bool:
        return list(self._items) == (list(other) if isinstance(other, (list, BoundedLog)) else other)

    __hash__ = None  # type: ignore[assignment]

    def __repr__(self) -> str:
        return f"BoundedLog({list(self._items)!r}, total={self.total})"


class FaultRecord:
    """Every fault occurrence of a TCU: per fault its count and first/last time (:attr:`counts`), and the log
    (:attr:`log`), one entry per occurrence."""

    def __init__(self) -> None:
        self.counts: dict[str, FaultCount] = {}
        self.log: BoundedLog[FaultLogEntry] = BoundedLog()

    def occurred(self, t: float, fault: str, state: str | None = None, where: str | None = None) -> None:
        """``fault`` occurred at ``t`` (a rising edge)."""
        entry = self.counts.setdefault(fault, {"count": 0, "first_s": t, "last_s": t})
        entry["count"] += 1
        entry["last_s"] = t
        logged: FaultLogEntry = {"t": t, "fault": fault}
        if state is not None:
            logged["state"] = state
        if where is not None:
            logged["where"] = where
        self.log.append(logged)

    @property
    def total(self) -> int:
        return sum(f["count"] for f in self.counts.values())
