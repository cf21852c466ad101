"""The shift requester as a bus node (``VEH``): sends VEH_ShiftRequest from a scenario's sequence.

It watches TCU_SyncStatus to know when a request has been served, and is ``done`` once every step of the
sequence is complete and ``settle_s`` has passed (or ``max_s`` is reached). Pure and time-stepped.
"""

from __future__ import annotations

from dataclasses import dataclass

from dbc import Codec, Decoded

#: request names in scenario files → VEH_ShiftRequest.SyncRequest values (DBC choices)
REQUESTS = {"none": 0, "engage": 1, "disengage": 2}
STATE_ENGAGED = 4
STATES_FAILED = (6, 7)  # Failed, SafeState


@dataclass(frozen=True)
class Step:
    """One request of a sequence. ``at_s``: not before this time; ``after_s``: this long after the
    previous step completed. An ``engage`` step completes when the TCU reports Engaged (or Failed)."""

    request: str
    gear: int = 4
    at_s: float = 0.0
    after_s: float = 0.0


class RequesterNode:
    name = "VEH"
    phase = 0
    receives = ("TCU_SyncStatus",)

    def __init__(self, steps: list[Step], codec: Codec, *, max_s: float, settle_s: float, period_s: float = 1e-3):
        self.steps = list(steps)
        self.codec = codec
        self.max_s = max_s
        self.settle_s = settle_s
        self.period = period_s
        self.every = max(1, int(round(codec.cycle_time_s("VEH_ShiftRequest") / period_s)))
        self.index = -1  # step being served
        self.request = REQUESTS["none"]
        self.gear = 0
        self.started_at = None
        self.completed_at = None  # of the previous step
        self.state = None  # latest TCU_SyncStatus.SyncState seen
        self.state_time = None
        self.records: list[dict] = []
        self.done = False
        self.timed_out = False

    def warm_up(self) -> None:
        scratch = RequesterNode(self.steps, self.codec, max_s=self.max_s, settle_s=self.settle_s, period_s=self.period)
        for k in range(12):
            scratch.step(k * self.period)

    def on_frame(self, frame: Decoded, t: float) -> None:
        if frame.name == "TCU_SyncStatus":
            self.state = int(frame.signals["SyncState"])
            self.state_time = t

    def _complete(self, t: float) -> bool:
        step = self.steps[self.index]
        if step.request == "engage" and self.state_time is not None and self.state_time >= self.started_at:
            if self.state == STATE_ENGAGED:
                self.records[-1].update(outcome="engaged", completed_s=t)
                return True
            if self.state in STATES_FAILED:
                self.records[-1].update(outcome="failed", completed_s=t)
                return True
        if step.request == "none":
            self.records[-1].update(outcome="done", completed_s=t)
            return True
        return False

    def _advance(self, t: float) -> None:
        if self.done:
            return
        if t >= self.max_s - 1e-12:
            if self.records and "outcome" not in self.records[-1]:
                self.records[-1].update(outcome="timeout", completed_s=t)
            self.timed_out = self.index < len(self.steps) - 1 or bool(self.records and
                                                                    self.records[-1]["outcome"] == "timeout")
            self.done = True
            return
        if self.index >= 0 and self.completed_at is None and self._complete(t):
            self.completed_at = t
        if self.index < 0 or self.completed_at is not None:
            if self.index + 1 >= len(self.steps):
                if self.completed_at is not None and t - self.completed_at >= self.settle_s - 1e-12:
                    self.done = True
                return
            nxt = self.steps[self.index + 1]
            earliest = max(nxt.at_s, (self.completed_at or 0.0) + nxt.after_s)
            if t >= earliest - 1e-12:
                self.index += 1
                self.request = REQUESTS[nxt.request]
                self.gear = nxt.gear if nxt.request != "none" else 0
                self.started_at = t
                self.completed_at = None
                self.records.append({"request": nxt.request, "gear": nxt.gear, "requested_s": t})

    def step(self, t: float) -> list[tuple[str, bytes]]:
        self._advance(t)
        k = int(round(t / self.period))
        if k % self.every:
            return []
        return [("VEH_ShiftRequest", self.codec.encode("VEH_ShiftRequest",
                                                       {"SyncRequest": self.request, "TargetGear": self.gear}))]

    def summary(self) -> dict:
        return {"node": self.name, "steps": self.records, "timed_out": self.timed_out}
