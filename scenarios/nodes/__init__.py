"""The rig's own nodes besides the gearbox and the TCU: the shift requester (VEH), fault injection wrapped
around any node, and the assembly of a scenario's three nodes. Pure and time-stepped, like every node."""

from dctsim.scenarios.nodes.assembly import RigNodes, build_nodes
from dctsim.scenarios.nodes.faults import FaultyNode, wrap
from dctsim.scenarios.nodes.requester import REQUESTS, RequestStep, ShiftRequesterNode, ShiftRequesterSummary

__all__ = [
    "REQUESTS",
    "FaultyNode",
    "RequestStep",
    "RigNodes",
    "ShiftRequesterNode",
    "ShiftRequesterSummary",
    "build_nodes",
    "wrap",
]
