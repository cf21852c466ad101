"""The shift requester as a bus node (``VEH``): sends VEH_ShiftRequest from a scenario's sequence, and
VEH_DriveState (output shaft speed, the gear engaged on the other shaft) as the sequence changes them.

It watches TCU_SyncStatus to know when a request has been served, and is ``done`` once every step of the
sequence is complete and ``settle_s`` has passed (or ``max_s`` is reached). Pure and time-stepped.
"""

from __future__ import annotations

from typing import TypedDict

from dctsim.dbc import Codec, Decoded
from dctsim.dbc.lockstep import NodeSummary
from dctsim.scenarios.format.spec import Step

#: request names in scenario files → VEH_ShiftRequest.SyncRequest values (DBC choices)
REQUESTS = {"none": 0, "engage": 1, "disengage": 2}
STATE_IDLE = 0
STATE_ENGAGED = 4
STATES_FAILED = (6, 7)  # Failed, SafeState


class RequestStep(TypedDict, total=False):
    """One step of the sequence as the requester served it: the request, when it was sent (s of the
    requester's clock), its outcome (``engaged``, ``neutral``, ``done``, ``failed``, ``timeout``; absent while
    open) and when that came."""

    request: str
    gear: int
    requested_s: float
    outcome: str
    completed_s: float


class ShiftRequesterSummary(NodeSummary, total=False):
    """What the requester node reports when it stops (``VEH.json`` of a run)."""

    node: str
    steps: list[RequestStep]
    timed_out: bool


class ShiftRequesterNode:
    name = "VEH"
    phase = 0
    receives = ("TCU_SyncStatus",)

    def __init__(
        self,
        steps: list[Step],
        codec: Codec,
        *,
        max_s: float,
        settle_s: float,
        period_s: float = 1e-3,
        drive: tuple[float, int] | None = None,
    ):
        self.steps = list(steps)
        self.codec = codec
        self.max_s = max_s
        self.settle_s = settle_s
        self.period = period_s
        self.every = max(1, round(codec.period_s("VEH_ShiftRequest") / period_s))
        self.drive_every = max(1, round(codec.period_s("VEH_DriveState") / period_s))
        #: (output shaft rpm, other-shaft gear), or None: VEH_DriveState is not sent (plant keeps its own)
        self.drive = drive
        self._ramp: tuple[float, float, float, float] | None = None  # (t0, rpm0, t1, rpm1) while ramping
        self.index = -1  # step being served
        self.request = REQUESTS["none"]
        self.gear = 0
        self.started_at = 0.0  # s: when the current step's request went out
        self.completed_at: float | None = None  # of the previous step
        self.state: int | None = None  # latest TCU_SyncStatus.SyncState seen
        self.state_time: float | None = None
        self.served: int | None = None  # TCU_SyncStatus.ServedRequest of that status
        self.records: list[RequestStep] = []
        self.done = False
        self.timed_out = False

    def warm_up(self) -> None:
        scratch = ShiftRequesterNode(
            self.steps,
            self.codec,
            max_s=self.max_s,
            settle_s=self.settle_s,
            period_s=self.period,
            drive=self.drive,
        )
        for k in range(12):
            scratch.step(k * self.period)

    def on_frame(self, frame: Decoded, t: float) -> None:
        if frame.name == "TCU_SyncStatus":
            self.state = int(frame.signals["SyncState"])
            self.served = int(frame.signals.get("ServedRequest", self.request))
            self.state_time = t

    def _complete(self, t: float) -> bool:
        step = self.steps[self.index]
        # the TCU's state answers this request only once it says it serves it (a status sent just before the
        # request reached the TCU still shows the previous request's end state)
        if (
            step.request != "none"
            and self.state_time is not None
            and self.state_time >= self.started_at
            and self.served == REQUESTS[step.request]
        ):
            if self.state == (STATE_ENGAGED if step.request == "engage" else STATE_IDLE):
                self._end_step("engaged" if step.request == "engage" else "neutral", t)
                return True
            if self.state in STATES_FAILED:
                self._end_step("failed", t)
                return True
        if step.request == "none":
            self._end_step("done", t)
            return True
        return False

    def _end_step(self, outcome: str, t: float) -> None:
        self.records[-1]["outcome"] = outcome
        self.records[-1]["completed_s"] = t

    def _advance(self, t: float) -> None:
        if self.done:
            return
        if t >= self.max_s - 1e-12:
            if self.records and "outcome" not in self.records[-1]:
                self._end_step("timeout", t)
            self.timed_out = self.index < len(self.steps) - 1 or bool(
                self.records and self.records[-1]["outcome"] == "timeout"
            )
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
                self._change_drive(nxt, t)

    def _change_drive(self, step: Step, t: float) -> None:
        if self.drive is None or (step.output_rpm is None and step.engaged_gear is None):
            return
        rpm, gear = self._drive_now(t)
        if step.engaged_gear is not None:
            gear = step.engaged_gear
        if step.output_rpm is not None and step.ramp_s > 0:
            self._ramp = (t, rpm, t + step.ramp_s, step.output_rpm)
        elif step.output_rpm is not None:
            rpm, self._ramp = step.output_rpm, None
        self.drive = (rpm, gear)

    def _drive_now(self, t: float) -> tuple[float, int]:
        assert self.drive is not None  # only asked when the requester drives the vehicle side
        rpm, gear = self.drive
        if self._ramp is not None:
            t0, rpm0, t1, rpm1 = self._ramp
            if t >= t1:
                rpm, self._ramp = rpm1, None
                self.drive = (rpm, gear)
            else:
                rpm = rpm0 + (rpm1 - rpm0) * (t - t0) / (t1 - t0)
        return rpm, gear

    def step(self, t: float) -> list[tuple[str, bytes]]:
        before = (self.request, self.gear)
        self._advance(t)
        k = round(t / self.period)
        out = []
        if k % self.every == 0 or (self.request, self.gear) != before:  # cyclic, and at once on a change
            out.append(
                (
                    "VEH_ShiftRequest",
                    self.codec.encode(
                        "VEH_ShiftRequest", {"SyncRequest": self.request, "TargetGear": self.gear}
                    ),
                )
            )
        if self.drive is not None and k % self.drive_every == 0:
            rpm, gear = self._drive_now(t)
            out.append(
                (
                    "VEH_DriveState",
                    self.codec.encode(
                        "VEH_DriveState", {"OutputShaftSpeed": rpm, "EngagedGear": gear}, saturate=True
                    ),
                )
            )
        return out

    def summary(self) -> ShiftRequesterSummary:
        return {"node": self.name, "steps": self.records, "timed_out": self.timed_out}
