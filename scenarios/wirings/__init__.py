"""The three wirings of the same nodes: batch (one process, no bus), lockstep and real time (node processes
on a bus, with a supervisor, a time master and a bus log), and the transport they run on (``--bus``, the
local bus server and its client, the node runner's clocks)."""

from dctsim.ground.errors import BusError, RunError
from dctsim.scenarios.wirings.batch import (
    run_direct,
    run_engagement,
    run_scenario,
    run_sequence,
    scenario_checks,
)
from dctsim.scenarios.wirings.bus import is_loopback, open_bus, parse_bus
from dctsim.scenarios.wirings.runner import FrameSource, Runner, RunResult, run
from dctsim.scenarios.wirings.supervisor import LocalBusServer

__all__ = [
    "BusError",
    "FrameSource",
    "LocalBusServer",
    "RunError",
    "RunResult",
    "Runner",
    "is_loopback",
    "open_bus",
    "parse_bus",
    "run",
    "run_direct",
    "run_engagement",
    "run_scenario",
    "run_sequence",
    "scenario_checks",
]
