"""What a run plays itself instead of starting a node: the frame source of a replay (or of a test's hostile
node), as the runner sees it."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol

import can

from dctsim.scenarios.format.scenario import Scenario
from dctsim.scenarios.nodes.requester import RequestStep


class FrameSource(Protocol):
    """Nodes a run plays itself from recorded frames instead of starting them (a replay)."""

    #: the nodes played (not started as processes)
    nodes: tuple[str, ...]
    #: the run ends after this much time (s): the last recorded frame played
    end_s: float

    def as_run(self, scenario: Scenario, clock: str) -> Scenario:
        """The scenario the live nodes get."""
        ...

    def lockstep_frames(self, tick: int, phase: int, t: float) -> Sequence[can.Message]:
        """Lockstep: the frames to put on the bus in this tick and phase, stamped ``t``."""
        ...

    def start(self, url: str) -> None:
        """Real time: start sending, from a bus connection of its own, now."""
        ...

    def finished(self) -> bool:
        """Real time: every frame has been sent (or sending failed)."""
        ...

    def close(self) -> str | None:
        """Real time: sending is over; the error that ended it, if any."""
        ...

    def requests(self, tcu: dict | None = None) -> list[RequestStep]:
        """The requester's steps as the played frames show them (used when VEH is played), with their
        outcomes as the live TCU's summary ``tcu`` reports them."""
        ...
