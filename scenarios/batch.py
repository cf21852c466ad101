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
from plant.model import RPM
from plant.node import GearboxNode
from scenarios.faults import check, wrap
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


def engagement_results(gbx: dict, tcu: dict, veh: dict, frames: int, veh_to_plant_s: float = 0.0
                       ) -> list[EngagementResult]:
    """One result per Engage request of a run, from the GBX, TCU and VEH node summaries (batch objects'
    ``summary()`` or the JSON the node processes wrote).

    The k-th Engage request of the requester is the k-th engage record of the TCU; its plant episode is
    the first one that starts (cone contact) after the request and before the next request. Durations and
    phase times count from the request; ``veh_to_plant_s`` maps the requester's clock onto the plant's
    (0 in batch and lockstep, the clock start difference in real time).
    """
    requests = veh.get("steps") or [{"request": "engage", "requested_s": 0.0}]
    served = [r for r in requests if r["request"] != "none"]
    tcu_engages = [r for r in tcu.get("requests", []) if r["request"] == "engage"]
    episodes = list(gbx.get("episodes", [gbx["events"]]))
    results = []
    for k, req in enumerate(r for r in served if r["request"] == "engage"):
        start = req["requested_s"] + veh_to_plant_s
        later = [r["requested_s"] + veh_to_plant_s for r in served if r["requested_s"] > req["requested_s"]]
        end = min(later, default=math.inf)
        window = [e for e in episodes if e["cone_contact"] is not None and start - 1e-9 <= e["cone_contact"] < end]
        events = dict(window[0]) if window else dict.fromkeys(PHASE_KEYS + ("interlocked", "slip_at_hub_contact_rad_s"))
        if window and events["engaged"] is None:
            # an override that pulled the sleeve back behind the cone ends the plant's episode; the request
            # is served by the later episode that engaged (its phases before that stay the first attempt's)
            done = next((e for e in window[1:] if e["engaged"] is not None), None)
            if done is not None:
                events["engaged"], events["interlocked"] = done["engaged"], done["interlocked"]
        record = tcu_engages[k] if k < len(tcu_engages) else {}
        if "completed_s" not in record:  # still open when the run ended: the TCU's state then
            record = {**record, "state": tcu["sync_state"], "fault": tcu["fault_code"], "overrides": tcu["overrides"],
                      "engagement_time_s": tcu["engagement_time_s"]}

        def since_request(value):
            return None if value is None else _ms(value - start)

        phases = {key: since_request(events[key]) for key in PHASE_KEYS}
        phases["interlocked"] = since_request(events["interlocked"])
        results.append(EngagementResult(
            clutch=gbx["clutch"], shift=gbx["shift"], alignment=gbx["alignment"] if k == 0 else req.get("alignment"),
            strategy=tcu["strategy"], engaged=events["engaged"] is not None, duration_ms=since_request(events["engaged"]),
            phases=phases, overrides=record.get("overrides", 0), sync_state=record.get("state", tcu["sync_state"]),
            fault_code=record.get("fault", tcu["fault_code"]), ecu_engagement_time_ms=_ms(record.get("engagement_time_s")),
            slip_at_hub_contact_rad_s=events["slip_at_hub_contact_rad_s"], frames=frames))
    return results


def build_nodes(scenario: Scenario, codec: Codec, *, params: PlantParams | None = None,
                cal: Calibration | None = None, trace: bool = False, self_kill: bool = False):
    """The GBX, VEH and TCU nodes of a scenario (parameters and calibration loaded and validated), each with
    the scenario's faults that live in it (``self_kill``: a kill fault SIGKILLs this process)."""
    if params is None:
        params = load_params(scenario.params, scenario.param_set, clutch=None if scenario.params else scenario.clutch)
    if cal is None:
        cal = load_calibration(scenario.calibration, scenario.calibration_set)
    period = cal.fast_period_ms * 1e-3
    first, *later = scenario.alignments()
    gbx = GearboxNode(params, scenario.shift, first, codec, trace=trace, period_s=period,
                      expected_duration_s=scenario.max_s, later_alignments=tuple(later))
    drive = (params.output_speed * RPM, 3 if scenario.shift == "up" else 5)
    veh = RequesterNode(list(scenario.steps), codec, max_s=scenario.max_s, settle_s=scenario.settle_s,
                        period_s=period, drive=drive)
    tcu = TcuNode(scenario.strategy, cal, codec)
    if scenario.faults:
        gbx, veh, tcu = (wrap(node, scenario.faults, codec, self_kill) for node in (gbx, veh, tcu))
    return gbx, veh, tcu


def scenario_checks(scenario: Scenario, nodes, codec: Codec) -> list:
    """The scenario's [expect] checked against the nodes' summaries (batch)."""
    return check(scenario.expect, scenario.faults, {n.name: n.summary() for n in nodes}, codec)


def run_direct(nodes, codec: Codec, period_s: float, max_s: float, sink=None) -> int:
    """Step ``nodes`` in the lockstep order without a bus; returns the number of frames exchanged.
    ``sink(t, frame_id, data)``, if given, sees every frame (e.g. to write a log)."""
    ids = {}
    frames = 0
    phases = sorted({n.phase for n in nodes})
    for k in range(int(math.ceil(max_s / period_s)) + 2):
        t = round(k * period_s * 1e6) * 1e-6  # as the lockstep nodes read it from SIM_Tick.SimTime (µs)
        for phase in phases:
            for node in nodes:
                if node.phase != phase:
                    continue
                for name, data in node.step(t):
                    frames += 1
                    frame_id = ids.setdefault(name, codec.frame_id(name))
                    if sink is not None:
                        sink(t, frame_id, data)
                    decoded = codec.decode(frame_id, data)
                    for other in nodes:
                        if other is not node and name in other.receives:
                            other.on_frame(decoded, t)
        if any(n.done for n in nodes):
            break
    return frames


def run_sequence(scenario: Scenario, codec: Codec | None = None, *, params: PlantParams | None = None,
                 cal: Calibration | None = None, trace: bool = False):
    """Run a scenario in batch: returns (one EngagementResult per Engage request, the three nodes)."""
    codec = codec or Codec()
    gbx, veh, tcu = build_nodes(scenario, codec, params=params, cal=cal, trace=trace)
    frames = run_direct((gbx, veh, tcu), codec, gbx.period, scenario.max_s)
    results = engagement_results(gbx.summary(), tcu.summary(), veh.summary(), frames)
    if trace and results:
        results[0].trace = gbx.plant.trace()
        results[0].commands = gbx.commands
    return results, (gbx, veh, tcu)


def run_scenario(scenario: Scenario, codec: Codec | None = None, *, params: PlantParams | None = None,
                 cal: Calibration | None = None, trace: bool = False):
    """Run a scenario in batch: returns (the first engagement's EngagementResult, the three nodes)."""
    results, nodes = run_sequence(scenario, codec, params=params, cal=cal, trace=trace)
    if not results:
        raise ValueError(f"scenario {scenario.name}: no engage step")
    return results[0], nodes


def run_engagement(params: PlantParams, shift: str, alignment: float, strategy: str,
                   cal: Calibration | None = None, codec: Codec | None = None, *,
                   max_time_s: float = 0.4, settle_s: float = 0.01, trace: bool = False) -> EngagementResult:
    """One Engage request at t = 0, run until the TCU reports Engaged (+``settle_s``), Failed, or ``max_time_s``."""
    from plant.params import clutch_name

    scenario = Scenario(name="simulate", clutch=clutch_name(params), shift=shift, alignment=alignment,
                        strategy=strategy, max_s=max_time_s, settle_s=settle_s)
    result, _ = run_scenario(scenario, codec, params=params, cal=cal, trace=trace)
    return result
