"""The lockstep protocol, as the DBC defines it, and the node contract every wiring steps.

Messages (all in ``dctsim.dbc``, sender SIM for the tick and control, one ``<NODE>_TickAck`` per node):

1. a node announces itself with ``<NODE>_TickAck`` Ready=1 (repeated every 0.2 s until the first tick);
2. for every tick the time master sends ``SIM_Tick`` (SimTime µs, TickCounter, Phase) for phase 0, waits for
   the acks of the phase-0 nodes, then the same tick for phase 1, and so on;
3. a node whose phase it is steps to SimTime, sends its frames, then its ack (Done = the node is done);
4. ``SIM_Control`` Stop ends the run (Start starts the real-time clocks; Reset: a node kept by a rig starts
   over, announcing itself again).

Frames a node sends before its ack reach every other node before the next tick (the bus delivers in order),
so a lockstep run is deterministic. An external node joins by reading the DBC alone.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, Protocol, TypedDict

from dctsim.dbc.codec import Decoded

#: phase 0: inputs (the gearbox samples its sensors, the requester its request); phase 1: control (the TCU)
PHASE_INPUTS = 0
PHASE_CONTROL = 1
#: SIM_Control.Command values
CONTROL_START = 1
CONTROL_STOP = 2
#: a rig that keeps a lockstep node process for its next test: the node is built afresh from the scenario
#: its control pipe names and waits for tick 0 (``scenarios.process.control``)
CONTROL_RESET = 3
#: SIM_Tick.TickCounter wraps at 2**24 (its 24 bits): a node runs only the tick after the one it ran last
TICK_COUNTER_MODULO = 1 << 24
#: the longest lockstep run, s: SIM_Tick.SimTime counts µs in 32 bits (4294.97 s), less a margin for the
#: settling after the last request
LOCKSTEP_MAX_S = 4290.0
#: messages of the clock protocol itself (not production traffic)
CLOCK_MESSAGES = ("SIM_Tick", "SIM_Control", "TCU_TickAck", "GBX_TickAck", "VEH_TickAck")
#: the nodes of the rig in the fixed order a lockstep log lists their frames within a tick, and their phases
NODE_ORDER = ("GBX", "VEH", "TCU")
NODE_PHASE = {"GBX": PHASE_INPUTS, "VEH": PHASE_INPUTS, "TCU": PHASE_CONTROL}


class NodeSummary(TypedDict, total=False):
    """What every node's summary record holds besides its own: the node runner's clock figures (``clock``)
    and what fault injection did (``faults_injected`` by kind, ``killed_s``: when the node was killed)."""

    clock: dict
    faults_injected: dict[str, int]
    killed_s: float | None


class Node(Protocol):
    """A pure, time-stepped bus node: the same object runs in batch, lockstep and real time.

    ``name`` is its DBC node (``GBX``, ``TCU``, ``VEH``), ``phase`` its lockstep phase, ``receives`` the
    messages it wants. Time ``t`` is in seconds of the node's own clock.
    """

    @property
    def name(self) -> str:
        """Its DBC node: GBX, TCU, VEH."""
        ...

    @property
    def phase(self) -> int:
        """Its lockstep phase (PHASE_INPUTS or PHASE_CONTROL)."""
        ...

    @property
    def receives(self) -> Sequence[str]:
        """The messages it takes."""
        ...

    @property
    def done(self) -> bool:
        """The node has nothing more to do (the requester after its sequence); most nodes never are."""
        ...

    def on_frame(self, frame: Decoded, t: float) -> None:
        """Take one received frame, already decoded by the codec."""
        ...

    def step(self, t: float) -> list[tuple[str, bytes]]:
        """Advance to ``t`` and return the frames due then, as (message name, payload)."""
        ...

    def warm_up(self) -> None:
        """Run every code path once on a scratch copy, so that the first real-time tick is not late."""
        ...

    def summary(self) -> Mapping[str, Any]:
        """What the node did, JSON-ready (each node's record type says which keys)."""
        ...
