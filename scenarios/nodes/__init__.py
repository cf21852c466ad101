"""A scenario's three nodes assembled, either configuration's (``assembly``); the vehicles (VEH): the single
synchroniser's shift requester (``requester``) and the whole gearbox's drive (``vehicle``); fault injection
wrapped around any node (``faults``); the gearbox's state as a record (``snapshots``). Pure and
time-stepped, like every node."""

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
