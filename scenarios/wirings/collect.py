"""What a run leaves: the summaries its nodes wrote, each node's clock figures checked against the bus log,
and the results (engagements, requests, the fault scenario's checks)."""

from __future__ import annotations

from pathlib import Path
from typing import Any, cast

from dctsim.dbc import Codec
from dctsim.scenarios.nodes.requester import RequesterSummary, RequestStep
from dctsim.scenarios.results.checks import Check, check
from dctsim.scenarios.results.engagement import EngagementResult, engagement_results
from dctsim.scenarios.results.summaries import ClockFigures, NodeSummaries
from dctsim.scenarios.wirings.buslog import BusLog
from dctsim.scenarios.wirings.supervisor import Supervisor


def collect_summaries(
    out: Path, sup: Supervisor, buslog: BusLog | None, codec: Codec, errors: list[str]
) -> tuple[NodeSummaries, dict[str, ClockFigures]]:
    """The summaries the nodes wrote, each node's clock figures, its frames checked against the log."""
    names = (*sup.live, *sup.killed)
    summaries = NodeSummaries.read(out, names)
    present = summaries.present()
    for name in names:
        if name not in present and name in sup.procs and name not in sup.killed:
            errors.append(f"node {name} wrote no summary")
    nodes: dict[str, ClockFigures] = {}
    logged = buslog.logged if buslog is not None else {}
    for name in names:  # every frame a node sent is in the log?
        if name not in present:
            continue
        fig = summaries.clock(name)
        sent = sum(fig.get("frames_sent", {}).values())
        mine = sum(n for msg, n in logged.items() if codec.sender(msg) == name)
        fig["frames_logged"] = mine
        # frames on the node's IDs that it did not send (another node spoofing them) cannot be told
        # from its own: what is known is the shortfall, or the surplus, never a negative count
        fig["frames_missing"] = max(0, sent - mine)
        if mine > sent:
            fig["frames_foreign"] = mine - sent
        nodes[name] = fig
    return summaries, nodes


def run_results(
    summaries: NodeSummaries,
    source: Any,
    buslog: BusLog | None,
    expect: Any,
    faults: Any,
    codec: Codec,
) -> tuple[list[EngagementResult], list[RequestStep], list[Check]]:
    """The engagements, the requests and (a fault scenario) the checks of a run, from its summaries;
    ``source``: the played nodes of a replay (None), ``faults``: as the nodes ran them."""
    veh: RequesterSummary
    if summaries.veh is not None:
        veh = summaries.veh
    elif source is not None and "VEH" in source.nodes:
        veh = {"steps": source.requests(cast(dict, summaries.tcu))}
    else:
        veh = {}
    engagements: list[EngagementResult] = []
    if summaries.gbx is not None and summaries.tcu is not None:
        offset = 0.0
        gbx_start = summaries.clock("GBX").get("start_wall_s")
        veh_start = summaries.clock("VEH").get("start_wall_s") if summaries.veh is not None else None
        if gbx_start is not None and veh_start is not None:  # real time: requester clock → plant clock
            offset = veh_start - gbx_start
        node_frames = buslog.per_request.counts if buslog is not None else []
        engagements = engagement_results(summaries.gbx, summaries.tcu, veh, node_frames, offset)
    requests = veh.get("steps", [])
    checks: list[Check] = []
    if expect is not None:
        # real time: node clocks related by their start times, on the TCU's (the GBX's if it was killed)
        present = summaries.present()
        ref = next((n for n in ("TCU", "GBX", "VEH") if n in present), None)
        ref_start = summaries.clock(ref).get("start_wall_s") if ref is not None else None
        offsets = {}
        for name in present:
            start_wall = summaries.clock(name).get("start_wall_s")
            if start_wall is not None and ref_start is not None:
                offsets[name] = start_wall - ref_start
        checks = check(expect, faults, summaries, codec, offsets)
    return engagements, requests, checks
