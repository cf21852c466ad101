"""What both configurations' TCUs share of their input monitoring and fault bookkeeping: a debounced
condition, the faults of a lost position input, and the record of every fault occurrence (counted, logged
with its time)."""

from __future__ import annotations

from typing import TypedDict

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


class FaultRecord:
    """Every fault occurrence of a TCU: per fault its count and first/last time (:attr:`counts`), and the log
    (:attr:`log`), one entry per occurrence."""

    def __init__(self) -> None:
        self.counts: dict[str, FaultCount] = {}
        self.log: list[FaultLogEntry] = []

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
