"""The result of each engagement of a run, from the node summaries: durations and phase times from the Engage
request, the TCU's verdict, the regenerated slip — the same record in batch, lockstep and real time."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, cast

from dctsim.dbc import Codec
from dctsim.ecu.controller import RequestRecord
from dctsim.ecu.single.node import SynchroniserTcuSummary
from dctsim.ground.errors import FrameRejected
from dctsim.plant.model import Episode
from dctsim.plant.single.node import SynchroniserPlantSummary
from dctsim.scenarios.nodes.requester import RequestStep, ShiftRequesterSummary

PHASE_KEYS = ("cone_contact", "synchronised", "unblocked", "hub_contact", "engaged")


class RequestFrames:
    """The node frames of a run counted per served request, as the bus shows them: a segment starts with the
    tick (time stamp) in which ``VEH_ShiftRequest`` changes to a request (Engage or Disengage), and runs to
    the next one; the frames before the first request count with the first. Counting by tick makes the split
    the same whatever order a tick's frames come in (batch, lockstep); the segments add up to the run's
    node frames."""

    def __init__(self, codec: Codec):
        self.codec = codec
        self.request_id = codec.frame_id("VEH_ShiftRequest")
        self.counts = [0]
        self._last = 0
        self._started = False
        self._tick_t: float | None = None
        self._in_tick = 0  # frames of the current tick counted in the current segment

    def add(self, frame_id: int, data: bytes, t: float) -> None:
        if t != self._tick_t:
            self._tick_t, self._in_tick = t, 0
        if frame_id == self.request_id:
            try:
                decoded = self.codec.accept(frame_id, data)
            except FrameRejected:
                decoded = None  # counted where it falls; a refused frame requests nothing
            value = int(decoded.signals["SyncRequest"]) if decoded is not None else self._last
            if value != self._last and value != 0:
                if self._started:  # the tick's frames so far move with it into the new segment
                    self.counts[-1] -= self._in_tick
                    self.counts.append(self._in_tick)
                self._started = True
            self._last = value
        self.counts[-1] += 1
        self._in_tick += 1

    @property
    def total(self) -> int:
        return sum(self.counts)


@dataclass
class EngagementResult:
    """One engagement: times in ms from its Engage request; ``sync_state`` / ``fault_code`` the TCU's verdict
    on the request (names); ``frames`` the node frames from its request to the next one; ``trace`` /
    ``commands`` the plant's internal trace and the command changes it took, when asked for (batch, first
    engagement)."""

    clutch: str
    shift: str
    alignment: float | None
    strategy: str
    engaged: bool
    duration_ms: float | None
    phases: dict[str, float | None]
    overrides: int
    sync_state: str
    fault_code: str
    ecu_engagement_time_ms: float | None
    slip_at_hub_contact_rad_s: float | None
    frames: int
    trace: dict[str, Any] | None = field(default=None, repr=False)
    commands: list[tuple[float, bool, bool, bool]] | None = field(default=None, repr=False)
    #: the gear was still engaged from an earlier request when this one came (a looped replay, a repeated
    #: Engage): served at once, no phases of its own
    already_engaged: bool = False
    #: ½·I·s² of the slip the splines' interlock zeroed, J (the dog clash; None: not interlocked)
    clash_energy_J: float | None = None

    def to_json(self) -> dict[str, Any]:
        return {
            "duration_ms": self.duration_ms,
            "engaged": self.engaged,
            "phases": self.phases,
            "overrides": self.overrides,
            "strategy": self.strategy,
            "clutch": self.clutch,
            "shift": self.shift,
            "alignment": self.alignment,
            "sync_state": self.sync_state,
            "fault_code": self.fault_code,
            "ecu_engagement_time_ms": self.ecu_engagement_time_ms,
            "slip_at_hub_contact_rad_s": self.slip_at_hub_contact_rad_s,
            "frames": self.frames,
            "already_engaged": self.already_engaged,
            "clash_energy_J": self.clash_energy_J,
        }


def _ms(value: float | None) -> float | None:
    return None if value is None else round(value * 1e3, 4)


def _since(value: float | None, start: float) -> float | None:
    """An event time (s) as ms after the request at ``start`` (s)."""
    return None if value is None else _ms(value - start)


def engagement_results(
    gbx: SynchroniserPlantSummary,
    tcu: SynchroniserTcuSummary,
    veh: ShiftRequesterSummary,
    frames: list[int],
    veh_to_plant_s: float = 0.0,
) -> list[EngagementResult]:
    """One result per Engage request of a run, from the GBX, TCU and VEH node summaries (batch objects'
    ``summary()`` or the JSON the node processes wrote).

    The k-th Engage request of the requester is the k-th engage record of the TCU; its plant episode is
    the first one that starts (cone contact) after the request and before the next request. Durations and
    phase times count from the request; ``veh_to_plant_s`` maps the requester's clock onto the plant's
    (0 in batch and lockstep, the clock start difference in real time). ``frames``: the node frames per
    served request (:class:`RequestFrames`); an engagement gets its request's.
    """
    requests: list[RequestStep] = veh.get("steps") or [{"request": "engage", "requested_s": 0.0}]
    served = [r for r in requests if r["request"] != "none"]
    tcu_engages = [r for r in tcu.get("requests", []) if r["request"] == "engage"]
    episodes: list[Episode] = list(gbx.get("episodes", [gbx["events"]]))
    results = []
    position = {id(r): i for i, r in enumerate(served)}
    for k, req in enumerate(r for r in served if r["request"] == "engage"):
        start = req["requested_s"] + veh_to_plant_s
        later = [r["requested_s"] + veh_to_plant_s for r in served if r["requested_s"] > req["requested_s"]]
        end = min(later, default=math.inf)
        window = [
            e for e in episodes if e["cone_contact"] is not None and start - 1e-9 <= e["cone_contact"] < end
        ]
        before = [e for e in episodes if e["cone_contact"] is not None and e["cone_contact"] < start - 1e-9]
        record: RequestRecord = tcu_engages[k] if k < len(tcu_engages) else {}
        # no new episode, the last one engaged and the TCU says so: the gear was in already
        already = (
            not window
            and bool(before)
            and before[-1]["engaged"] is not None
            and record.get("state") == "Engaged"
        )
        events: dict[str, float | None] = (
            cast(dict[str, float | None], dict(window[0]))
            if window
            else dict.fromkeys((*PHASE_KEYS, "interlocked", "slip_at_hub_contact_rad_s", "clash_energy_J"))
        )
        if window and events["engaged"] is None:
            # an override that pulled the sleeve back behind the cone ends the plant's episode; the request
            # is served by the later episode that engaged (its phases before that stay the first attempt's)
            done = next((e for e in window[1:] if e["engaged"] is not None), None)
            if done is not None:
                events["engaged"], events["interlocked"] = done["engaged"], done["interlocked"]
                events["clash_energy_J"] = done.get("clash_energy_J")
        if "completed_s" not in record:  # still open when the run ended: the TCU's state then
            record = {
                **record,
                "state": tcu["sync_state"],
                "fault": tcu["fault_code"],
                "overrides": tcu["overrides"],
                "engagement_time_s": tcu["engagement_time_s"],
            }
        phases = {key: _since(events[key], start) for key in PHASE_KEYS}
        phases["interlocked"] = _since(events["interlocked"], start)
        results.append(
            EngagementResult(
                clutch=gbx["clutch"],
                shift=gbx["shift"],
                alignment=gbx["alignment"] if k == 0 else None,
                strategy=tcu["strategy"],
                engaged=events["engaged"] is not None or already,
                duration_ms=0.0 if already else _since(events["engaged"], start),
                phases=phases,
                overrides=record.get("overrides") or 0,
                sync_state=record.get("state", tcu["sync_state"]),
                fault_code=record.get("fault", tcu["fault_code"]),
                ecu_engagement_time_ms=_ms(record.get("engagement_time_s")),
                slip_at_hub_contact_rad_s=events["slip_at_hub_contact_rad_s"],
                frames=frames[position[id(req)]] if position[id(req)] < len(frames) else 0,
                already_engaged=already,
                clash_energy_J=events.get("clash_energy_J"),
            )
        )
    return results
