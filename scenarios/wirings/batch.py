"""Batch wiring: the GBX, VEH and TCU nodes in one process, exchanging *encoded frames* through the codec.

Every tick (the TCU's fast period, 1 ms):
1. phase 0 (inputs): the gearbox integrates to the tick and encodes the sensor frames due (DBC cycle
   times, E2E on the protected ones); the requester encodes VEH_ShiftRequest when due;
2. phase 1 (control): the TCU, having received those frames (decoded, CRC and counter checked), runs
   its tasks; the gearbox and the requester receive what it sends.
The run ends after the tick in which the requester reports done. This is exactly the order the lockstep
clock imposes on separate processes (:mod:`dbc.lockstep`), so batch and lockstep agree to the last digit.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable

from dctsim.dbc import Codec
from dctsim.dbc.lockstep import Node
from dctsim.ecu import Calibration
from dctsim.ground.errors import FrameRejected
from dctsim.plant import PlantParams
from dctsim.plant.params import clutch_name
from dctsim.scenarios.format.scenario import Scenario
from dctsim.scenarios.nodes.assembly import RigNodes, build_nodes
from dctsim.scenarios.results.checks import Check, check
from dctsim.scenarios.results.engagement import EngagementResult, RequestFrames, engagement_results
from dctsim.scenarios.results.summaries import NodeSummaries


def summaries_of(nodes: RigNodes) -> NodeSummaries:
    """The batch nodes' summaries, as the node processes would have written them."""
    s = {n.name: n.summary() for n in nodes}
    return NodeSummaries(gbx=s["GBX"], tcu=s["TCU"], veh=s["VEH"])  # type: ignore[arg-type]


def scenario_checks(scenario: Scenario, nodes: RigNodes, codec: Codec) -> list[Check]:
    """The scenario's [expect] checked against the nodes' summaries (batch)."""
    return check(scenario.expect, scenario.faults, summaries_of(nodes), codec)


def run_direct(
    nodes: Iterable[Node],
    codec: Codec,
    period_s: float,
    max_s: float,
    sink: Callable[[float, int, bytes], None] | None = None,
    per_request: RequestFrames | None = None,
) -> int:
    """Step ``nodes`` in the lockstep order without a bus; returns the number of frames exchanged.
    ``sink(t, frame_id, data)``, if given, sees every frame (e.g. to write a log); ``per_request`` counts
    them per served request."""
    nodes = tuple(nodes)
    frames = 0
    in_order = [node for phase in sorted({n.phase for n in nodes}) for node in nodes if node.phase == phase]
    # who hears each message a node sends, and its frame ID: looked up once, not per frame
    routes: dict[str, tuple[int, tuple[Node, ...]]] = {}

    def route(name: str, sender: Node) -> tuple[int, tuple[Node, ...]]:
        hit = routes.get(name)
        if hit is None:
            receivers = tuple(other for other in nodes if other is not sender and name in other.receives)
            hit = routes[name] = (codec.frame_id(name), receivers)
        return hit

    for k in range(math.ceil(max_s / period_s) + 2):
        t = round(k * period_s * 1e6) * 1e-6  # as the lockstep nodes read it from SIM_Tick.SimTime (µs)
        for node in in_order:
            for name, data in node.step(t):
                frames += 1
                frame_id, receivers = route(name, node)
                if sink is not None:
                    sink(t, frame_id, data)
                if per_request is not None:
                    per_request.add(frame_id, data, t)
                try:
                    decoded = codec.accept(frame_id, data)
                except FrameRejected:
                    continue  # a faulted frame the receivers refuse, as over a bus
                if decoded is None:
                    continue
                for other in receivers:
                    other.on_frame(decoded, t)
        if any(node.done for node in nodes):
            break
    return frames


def run_sequence(
    scenario: Scenario,
    codec: Codec | None = None,
    *,
    params: PlantParams | None = None,
    cal: Calibration | None = None,
    trace: bool = False,
) -> tuple[list[EngagementResult], RigNodes]:
    """Run a scenario in batch: returns (one EngagementResult per Engage request, the three nodes)."""
    codec = codec or Codec()
    nodes = build_nodes(scenario, codec, params=params, cal=cal, trace=trace)
    frames = RequestFrames(codec)
    run_direct(nodes, codec, nodes.period_s, scenario.max_s, per_request=frames)
    s = summaries_of(nodes)
    assert s.gbx is not None and s.tcu is not None and s.veh is not None
    results = engagement_results(s.gbx, s.tcu, s.veh, frames.counts)
    if trace and results:
        results[0].trace = nodes.gearbox.plant.trace()
        results[0].commands = nodes.gearbox.commands
    return results, nodes


def run_scenario(
    scenario: Scenario,
    codec: Codec | None = None,
    *,
    params: PlantParams | None = None,
    cal: Calibration | None = None,
    trace: bool = False,
) -> tuple[EngagementResult, RigNodes]:
    """Run a scenario in batch: returns (the first engagement's EngagementResult, the three nodes)."""
    results, nodes = run_sequence(scenario, codec, params=params, cal=cal, trace=trace)
    if not results:
        raise ValueError(f"scenario {scenario.name}: no engage step")
    return results[0], nodes


def run_engagement(
    params: PlantParams,
    shift: str,
    alignment: float,
    strategy: str,
    cal: Calibration | None = None,
    codec: Codec | None = None,
    *,
    max_time_s: float = 0.4,
    settle_s: float = 0.01,
    trace: bool = False,
) -> EngagementResult:
    """One Engage request at t = 0, run until the TCU reports Engaged (+``settle_s``), Failed, or
    ``max_time_s``."""
    scenario = Scenario(
        name="simulate",
        clutch=clutch_name(params),
        shift=shift,
        alignment=alignment,
        strategy=strategy,
        max_s=max_time_s,
        settle_s=settle_s,
    )
    result, _ = run_scenario(scenario, codec, params=params, cal=cal, trace=trace)
    return result
