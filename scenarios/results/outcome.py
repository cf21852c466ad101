"""What a run of either configuration did, from its node summaries: the single synchroniser's engagements
and requests, or the whole gearbox's rail engagements, clutch swaps and faults — and the checks of the
scenario's ``[expect]``. The same in batch, lockstep and real time (node clocks related by their starts)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import cast

from dctsim.dbc import Codec
from dctsim.ecu.gearbox.node import GearboxTcuSummary
from dctsim.ecu.monitors import FaultLogEntry
from dctsim.plant.gearbox.node import GearboxPlantSummary
from dctsim.scenarios.format.scenario import Scenario
from dctsim.scenarios.nodes.requester import RequestStep, ShiftRequesterSummary
from dctsim.scenarios.nodes.vehicle import DriveVehicleSummary, Shift
from dctsim.scenarios.results.checks import Check, check
from dctsim.scenarios.results.engagement import EngagementResult, engagement_results
from dctsim.scenarios.results.gearbox import (
    RailEngagement,
    faults_logged,
    gearbox_checks,
    rail_engagements,
    shifts_made,
)
from dctsim.scenarios.results.summaries import NodeSummaries


@dataclass
class Outcome:
    """The results of one run: the single synchroniser's (``engagements``, ``requests``) or the whole
    gearbox's (``rails``, ``shifts``, ``faults``), and the checks of the scenario's ``[expect]``."""

    engagements: list[EngagementResult] = field(default_factory=list)
    requests: list[RequestStep] = field(default_factory=list)
    checks: list[Check] = field(default_factory=list)
    rails: dict[str, list[RailEngagement]] = field(default_factory=dict)
    shifts: list[Shift] = field(default_factory=list)
    faults: list[FaultLogEntry] = field(default_factory=list)


def clock_offsets(summaries: NodeSummaries) -> dict[str, float]:
    """Real time: each node's clock start minus the reference node's (the TCU's, else the GBX's), s; empty
    in batch and lockstep, where every node runs on one clock."""
    present = summaries.present()
    ref = next((n for n in ("TCU", "GBX", "VEH") if n in present), None)
    ref_start = summaries.clock(ref).get("start_wall_s") if ref is not None else None
    offsets = {}
    for name in present:
        start_wall = summaries.clock(name).get("start_wall_s")
        if start_wall is not None and ref_start is not None:
            offsets[name] = start_wall - ref_start
    return offsets


def outcome(
    scenario: Scenario,
    summaries: NodeSummaries,
    codec: Codec,
    node_frames: list[int] | None = None,
    played_requests: list[RequestStep] | None = None,
) -> Outcome:
    """The results of ``scenario``'s run (as run: its faults as the nodes had them) from the summaries;
    ``node_frames``: the node frames per served request (the single synchroniser's); ``played_requests``:
    the requests of a requester played from a recording (a replay)."""
    offsets = clock_offsets(summaries)
    if scenario.gearbox:
        return _gearbox(scenario, summaries, codec, offsets)
    veh: ShiftRequesterSummary
    if summaries.veh is not None:
        veh = cast(ShiftRequesterSummary, summaries.veh)
    elif played_requests is not None:
        veh = {"steps": played_requests}
    else:
        veh = {}
    result = Outcome(requests=veh.get("steps", []))
    gbx, tcu = summaries.gbx, summaries.tcu
    if gbx is not None and tcu is not None:
        offset = 0.0
        gbx_start = summaries.clock("GBX").get("start_wall_s")
        veh_start = summaries.clock("VEH").get("start_wall_s") if summaries.veh is not None else None
        if gbx_start is not None and veh_start is not None:  # real time: requester clock → plant clock
            offset = veh_start - gbx_start
        result.engagements = engagement_results(gbx, tcu, veh, node_frames or [], offset)  # type: ignore[arg-type]
    if scenario.expect is not None:
        result.checks = check(scenario.expect, scenario.faults, summaries, codec, offsets)
    return result


def _gearbox(
    scenario: Scenario, summaries: NodeSummaries, codec: Codec, offsets: dict[str, float]
) -> Outcome:
    gbx = cast(GearboxPlantSummary | None, summaries.gbx)
    tcu = cast(GearboxTcuSummary | None, summaries.tcu)
    veh = cast(DriveVehicleSummary | None, summaries.veh)
    tcu_to_plant = offsets.get("TCU", 0.0) - offsets.get("GBX", 0.0)
    result = Outcome(
        rails=rail_engagements(gbx, tcu, tcu_to_plant),
        shifts=shifts_made(veh),
        faults=faults_logged(tcu),
    )
    if scenario.expect is not None:
        start = min((f.from_s + offsets.get(f.target(codec), 0.0) for f in scenario.faults), default=0.0)
        result.checks = gearbox_checks(
            scenario.expect, scenario.faults, scenario.drive, gbx, tcu, veh, start, offsets
        )
    return result
