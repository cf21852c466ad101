"""Batch wiring: the GBX, VEH and TCU nodes in one process, exchanging *encoded frames* through the codec.

Every tick (the TCU's fast period, 1 ms):
1. phase 0 (inputs): the gearbox integrates to the tick and encodes the sensor frames due (DBC cycle
   times, E2E on the protected ones); the requester encodes VEH_ShiftRequest when due;
2. phase 1 (control): the TCU, having received those frames (decoded, CRC and counter checked), runs
   its tasks; the gearbox and the requester receive what it sends.
The run ends after the tick in which the requester reports done. This is exactly the order the lockstep
clock imposes on separate processes (:mod:`dbc.node`), so batch and lockstep agree to the last digit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from dbc import Codec
from ecu import Calibration, load_calibration
from ecu.node import TcuNode
from plant import PlantParams, load_params
from plant.node import GearboxNode
from scenarios.requester import RequesterNode
from scenarios.scenario import Scenario

PHASE_KEYS = ("cone_contact", "synchronised", "unblocked", "hub_contact", "engaged")


@dataclass
class EngagementResult:
    clutch: str
    shift: str
    alignment: float
    strategy: str
    engaged: bool
    duration_ms: float | None
    phases: dict
    overrides: int
    sync_state: str
    fault_code: str
    ecu_engagement_time_ms: float | None
    slip_at_hub_contact_rad_s: float | None
    frames: int
    trace: dict | None = field(default=None, repr=False)
    commands: list | None = field(default=None, repr=False)

    def to_json(self) -> dict:
        return {
            "duration_ms": self.duration_ms, "engaged": self.engaged, "phases": self.phases,
            "overrides": self.overrides, "strategy": self.strategy, "clutch": self.clutch,
            "shift": self.shift, "alignment": self.alignment, "sync_state": self.sync_state,
            "fault_code": self.fault_code, "ecu_engagement_time_ms": self.ecu_engagement_time_ms,
            "slip_at_hub_contact_rad_s": self.slip_at_hub_contact_rad_s, "frames": self.frames,
        }


def _ms(value):
    return None if value is None else round(value * 1e3, 4)


def engagement_result(gbx: dict, tcu: dict, frames: int, request_s: float = 0.0) -> EngagementResult:
    """One engagement's result from the GBX and TCU node summaries (batch, or JSON from node processes).

    Durations and phase times are counted from the Engage request, ``request_s`` in the plant's clock (s).
    """
    def since_request(value):
        return None if value is None else _ms(value - request_s)

    events = gbx["events"]
    phases = {key: since_request(events[key]) for key in PHASE_KEYS}
    phases["interlocked"] = since_request(events["interlocked"])
    return EngagementResult(
        clutch=gbx["clutch"], shift=gbx["shift"], alignment=gbx["alignment"], strategy=tcu["strategy"],
        engaged=gbx["engaged"], duration_ms=since_request(events["engaged"]), phases=phases, overrides=tcu["overrides"],
        sync_state=tcu["sync_state"], fault_code=tcu["fault_code"],
        ecu_engagement_time_ms=_ms(tcu["engagement_time_s"]),
        slip_at_hub_contact_rad_s=events["slip_at_hub_contact_rad_s"], frames=frames)


def first_engage_s(veh: dict) -> float:
    """Time (s, requester's clock) of the first Engage request of a requester summary; 0 if none was sent."""
    return next((step["requested_s"] for step in veh.get("steps", []) if step["request"] == "engage"), 0.0)


def build_nodes(scenario: Scenario, codec: Codec, *, params: PlantParams | None = None,
                cal: Calibration | None = None, trace: bool = False):
    """The GBX, VEH and TCU nodes of a scenario (parameters and calibration loaded and validated)."""
    if params is None:
        params = load_params(scenario.params, scenario.param_set, clutch=None if scenario.params else scenario.clutch)
    if cal is None:
        cal = load_calibration(scenario.calibration, scenario.calibration_set)
    period = cal.fast_period_ms * 1e-3
    gbx = GearboxNode(params, scenario.shift, scenario.alignment, codec, trace=trace, period_s=period,
                      expected_duration_s=scenario.max_s)
    veh = RequesterNode(list(scenario.steps), codec, max_s=scenario.max_s, settle_s=scenario.settle_s,
                        period_s=period)
    tcu = TcuNode(scenario.strategy, cal, codec)
    return gbx, veh, tcu


def run_direct(nodes, codec: Codec, period_s: float, max_s: float) -> int:
    """Step ``nodes`` in the lockstep order without a bus; returns the number of frames exchanged."""
    ids = {}
    frames = 0
    phases = sorted({n.phase for n in nodes})
    for k in range(int(math.ceil(max_s / period_s)) + 2):
        t = k * period_s
        for phase in phases:
            for node in nodes:
                if node.phase != phase:
                    continue
                for name, data in node.step(t):
                    frames += 1
                    frame_id = ids.setdefault(name, codec.frame_id(name))
                    decoded = codec.decode(frame_id, data)
                    for other in nodes:
                        if other is not node and name in other.receives:
                            other.on_frame(decoded, t)
        if any(n.done for n in nodes):
            break
    return frames


def run_scenario(scenario: Scenario, codec: Codec | None = None, *, params: PlantParams | None = None,
                 cal: Calibration | None = None, trace: bool = False):
    """Run a scenario in batch: returns (EngagementResult, the three nodes)."""
    codec = codec or Codec()
    gbx, veh, tcu = build_nodes(scenario, codec, params=params, cal=cal, trace=trace)
    frames = run_direct((gbx, veh, tcu), codec, gbx.period, scenario.max_s)
    result = engagement_result(gbx.summary(), tcu.summary(), frames, first_engage_s(veh.summary()))
    if trace:
        result.trace = gbx.plant.trace()
        result.commands = gbx.commands
    return result, (gbx, veh, tcu)


def run_engagement(params: PlantParams, shift: str, alignment: float, strategy: str,
                   cal: Calibration | None = None, codec: Codec | None = None, *,
                   max_time_s: float = 0.4, settle_s: float = 0.01, trace: bool = False) -> EngagementResult:
    """One Engage request at t = 0, run until the TCU reports Engaged (+``settle_s``), Failed, or ``max_time_s``."""
    from plant.params import clutch_name

    scenario = Scenario(name="simulate", clutch=clutch_name(params), shift=shift, alignment=alignment,
                        strategy=strategy, max_s=max_time_s, settle_s=settle_s)
    result, _ = run_scenario(scenario, codec, params=params, cal=cal, trace=trace)
    return result
