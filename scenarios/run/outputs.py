"""What a run over a bus leaves: the summaries its nodes wrote, each node's clock figures checked against
the bus log (the results are made of them by :mod:`~dctsim.scenarios.results.outcome`)."""

from __future__ import annotations

from pathlib import Path

from dctsim.dbc import Codec
from dctsim.scenarios.results.summaries import ClockFigures, NodeSummaries
from dctsim.scenarios.run.buslog import BusLog
from dctsim.scenarios.run.supervisor import Supervisor


def collect_summaries(
    out: Path,
    sup: Supervisor,
    buslog: BusLog | None,
    codec: Codec,
    errors: list[str],
    interrupted: bool = False,
) -> tuple[NodeSummaries, dict[str, ClockFigures]]:
    """The summaries the nodes wrote, each node's clock figures, its frames checked against the log (a
    run a signal stopped may end before a node could write one: no error then)."""
    names = (*sup.live, *sup.killed)
    summaries = NodeSummaries.read(out, names)
    present = summaries.present()
    for name in names:
        if name not in present and name in sup.procs and name not in sup.killed and not interrupted:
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
