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

#: one frame of a tick on the bus: its sender's name (None: played from outside), message, frame ID, payload,
#: and the nodes that hear it
OnBus = tuple[str | None, str, int, bytes, tuple[Node, ...]]


class Stepper:
    """Steps ``nodes`` tick by tick in the lockstep order (see the module)."""

    def __init__(self, nodes: Iterable[Node], codec: Codec):
        self.nodes = tuple(nodes)
        self.codec = codec
        phases = sorted({n.phase for n in self.nodes} | {PHASE_INPUTS})  # played frames go out in phase 0
        #: sender (None: played from outside) → message → (frame ID, the nodes that hear it): looked up once
        self._routes: dict[str | None, dict[str, tuple[int, tuple[Node, ...]]]] = {None: {}}
        #: per phase, its nodes with their names (a wrapped node's name is a property: read once) and routes
        self.phases = tuple(
            tuple((n, n.name, self._routes.setdefault(n.name, {})) for n in self.nodes if n.phase == p)
            for p in phases
        )
        #: frames put on the bus that the DBC refuses (they reach no node), by message
        self.rejected: dict[str, int] = {}

    def _route(self, name: str, sender: str | None) -> tuple[int, tuple[Node, ...]]:
        receivers = tuple(n for n in self.nodes if n.name != sender and name in n.receives)
        hit = self._routes[sender][name] = (self.codec.frame_id(name), receivers)
        return hit

    def tick(self, t: float, played: Sequence[tuple[str, bytes]] = ()) -> list[OnBus]:
        """Step every node to ``t`` (s), phase by phase, ``played`` going out in phase 0; every frame of the
        tick in the order the bus carries it."""
        on_bus: list[OnBus] = []
        accept = self.codec.accept
        for k, phase_nodes in enumerate(self.phases):
            start = len(on_bus)
            if k == 0:
                played_routes = self._routes[None]
                for name, data in played:
                    frame_id, receivers = played_routes.get(name) or self._route(name, None)
                    on_bus.append((None, name, frame_id, data, receivers))
            for node, sender, routes in phase_nodes:
                for name, data in node.step(t):
                    frame_id, receivers = routes.get(name) or self._route(name, sender)
                    on_bus.append((sender, name, frame_id, data, receivers))
            for _, name, frame_id, data, receivers in on_bus[start:] if start else on_bus:
                try:
                    decoded = accept(frame_id, data)
                except FrameRejected:
                    self.rejected[name] = self.rejected.get(name, 0) + 1
                    continue  # a faulted frame the receivers refuse, as over a bus
                if decoded is None:
                    continue
                for other in receivers:
                    other.on_frame(decoded, t)
        return on_bus

    @property
    def done(self) -> bool:
        """A node has nothing more to do (the vehicle after its sequence): a run ends after this tick."""
        return any(node.done for node in self.nodes)
