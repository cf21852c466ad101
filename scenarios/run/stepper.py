"""The one in-process lockstep loop: nodes stepped in this process in the lockstep order, exchanging *encoded
frames* through the codec — what batch runs and the in-process rig step, in either configuration.

Every tick (the TCU's fast period, 1 ms), phase by phase (:mod:`dbc.lockstep`):

1. phase 0 (inputs): the frames played from outside (a rig's test) and those of the phase-0 nodes, each node
   having stepped to the tick (the gearbox integrates and encodes its sensor frames, the vehicle its own);
2. phase 1 (control): the TCU, having received those frames (decoded, CRC and counter checked), runs its
   tasks.

A phase's frames are delivered once every node of the phase has stepped, each through
:meth:`~dctsim.dbc.Codec.accept` — a frame the DBC refuses stays on the bus (it is logged) but reaches no
node, as over a bus. This is the order the lockstep clock imposes on separate processes, so batch and
lockstep agree to the last digit.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

from dctsim.dbc import Codec
from dctsim.dbc.lockstep import PHASE_INPUTS, Node
from dctsim.ground.errors import FrameRejected

#: one frame of a tick on the bus: its sender's name (None: played from outside), message, frame ID, payload
OnBus = tuple[str | None, str, int, bytes]


class Stepper:
    """Steps ``nodes`` tick by tick in the lockstep order (see the module)."""

    def __init__(self, nodes: Iterable[Node], codec: Codec):
        self.nodes = tuple(nodes)
        self.codec = codec
        phases = sorted({n.phase for n in self.nodes} | {PHASE_INPUTS})  # played frames go out in phase 0
        self.phases = tuple(tuple(n for n in self.nodes if n.phase == p) for p in phases)
        #: (message, its sender) → (frame ID, the nodes that hear it): looked up once, not per frame
        self._routes: dict[tuple[str, str | None], tuple[int, tuple[Node, ...]]] = {}
        #: frames put on the bus that the DBC refuses (they reach no node), by message
        self.rejected: dict[str, int] = {}

    def _route(self, name: str, sender: str | None) -> tuple[int, tuple[Node, ...]]:
        hit = self._routes.get((name, sender))
        if hit is None:
            receivers = tuple(n for n in self.nodes if n.name != sender and name in n.receives)
            hit = self._routes[(name, sender)] = (self.codec.frame_id(name), receivers)
        return hit

    def tick(self, t: float, played: Sequence[tuple[str, bytes]] = ()) -> list[OnBus]:
        """Step every node to ``t`` (s), phase by phase, ``played`` going out in phase 0; every frame of the
        tick in the order the bus carries it."""
        on_bus: list[OnBus] = []
        accept = self.codec.accept
        for k, phase_nodes in enumerate(self.phases):
            start = len(on_bus)
            if k == 0:
                for name, data in played:
                    on_bus.append((None, name, self._route(name, None)[0], data))
            for node in phase_nodes:
                for name, data in node.step(t):
                    on_bus.append((node.name, name, self._route(name, node.name)[0], data))
            for sender, name, frame_id, data in on_bus[start:]:
                try:
                    decoded = accept(frame_id, data)
                except FrameRejected:
                    self.rejected[name] = self.rejected.get(name, 0) + 1
                    continue  # a faulted frame the receivers refuse, as over a bus
                if decoded is None:
                    continue
                for other in self._route(name, sender)[1]:
                    other.on_frame(decoded, t)
        return on_bus

    @property
    def done(self) -> bool:
        """A node has nothing more to do (the vehicle after its sequence): a run ends after this tick."""
        return any(node.done for node in self.nodes)
