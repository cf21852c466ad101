"""The frame source of a replay: the recorded frames of the driven nodes, put on the bus by the run.

- Lockstep: recorded times map onto simulated ticks (tick k holds the frames recorded in [k, k+1) ms after
  the recording's origin) and each is delivered in its sender's phase, so the replay is deterministic.
- Real time: the frames are sent from a second bus connection through python-can's ``MessageSync``
  against absolute deadlines from the log timestamps; the send-time errors are measured.

Counters and CRCs go out as recorded.
"""

from __future__ import annotations

import math
import sys
import threading
import time
from collections.abc import Sequence

import can

from dctsim.dbc import Codec
from dctsim.dbc.lockstep import NODE_PHASE
from dctsim.scenarios.format.scenario import Scenario
from dctsim.scenarios.nodes.requester import RequestStep
from dctsim.scenarios.process.frames import low_timer_slack
from dctsim.scenarios.replay.recording import Recorded
from dctsim.scenarios.replay.selection import requests_from_frames, with_outcomes
from dctsim.scenarios.transport.bus import open_bus

#: while the real-time sender runs, the GIL is handed over every 0.2 ms (Python's default is 5 ms): the
#: sender shares it with the runner's logging loop
SWITCH_INTERVAL_S = 2e-4


class RecordedSource:
    """Plays ``frames`` (recorded frames of the ``drive`` nodes, times on the replay's clock) for a run.

    ``reference`` are the live nodes' recorded frames: with the played ones they tell the requests of a
    played requester. ``end_s``: the run ends after the last recorded tick."""

    def __init__(
        self,
        frames: list[Recorded],
        reference: list[Recorded],
        end_s: float,
        drive: tuple[str, ...],
        codec: Codec,
        period_s: float = 1e-3,
    ):
        self.nodes = drive
        self.frames = frames
        self.reference = reference
        self.end_s = end_s
        self.codec = codec
        self.period = period_s
        self.send_errors: list[float] = []  # real time: send time − recorded time of each frame, s
        self._by_tick: dict[tuple[int, int], list[Recorded]] = {}
        for f in frames:
            key = (math.floor(f.t / period_s + 1e-6), NODE_PHASE[f.sender])
            self._by_tick.setdefault(key, []).append(f)
        self._url: str | None = None
        self._thread: threading.Thread | None = None
        self._error: str | None = None
        self._done = threading.Event()
        self._switch_interval = sys.getswitchinterval()
        self._stop = threading.Event()

    def as_run(self, scenario: Scenario, clock: str) -> Scenario:
        # the recording holds its own timing (a real-time one its pre-roll): no pre-roll added here
        return scenario.with_(clock=clock, max_s=max(scenario.max_s, self.end_s + 0.05))

    def lockstep_frames(self, tick: int, phase: int, t: float) -> Sequence[can.Message]:
        return [
            can.Message(arbitration_id=f.arbitration_id, data=f.data, is_extended_id=False, timestamp=t)
            for f in self._by_tick.get((tick, phase), ())
        ]

    def requests(self, tcu: dict | None = None) -> list[RequestStep]:
        """The played requests, with their outcomes as the live ``tcu``'s summary reports them."""
        return with_outcomes(requests_from_frames(self.frames + self.reference, self.codec), tcu)

    # -- real time ----------------------------------------------------------------------------------------
    def start(self, url: str) -> None:
        self._url = url
        self._switch_interval = sys.getswitchinterval()
        sys.setswitchinterval(SWITCH_INTERVAL_S)
        self._thread = threading.Thread(target=self._send_recorded, name="replay-sender", daemon=True)
        self._thread.start()

    def finished(self) -> bool:
        return self._done.is_set()

    def close(self) -> str | None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(5)
        sys.setswitchinterval(self._switch_interval)
        return self._error

    def _send_recorded(self) -> None:
        """Send the played frames at start + t (absolute deadlines through MessageSync) from a bus of its
        own."""
        low_timer_slack()  # per thread: without it every sleep overshoots by the default 50 µs slack
        try:
            assert self._url is not None
            bus = open_bus(self._url)
        except Exception as exc:  # reported by the run
            self._error = f"replay sender cannot open the bus: {exc}"
            self._done.set()
            return
        try:
            start = time.perf_counter()
            first = self.frames[0].t
            time.sleep(
                max(0.0, first - (time.perf_counter() - start))
            )  # MessageSync's clock starts at frame 1
            msgs = (
                can.Message(arbitration_id=f.arbitration_id, data=f.data, is_extended_id=False, timestamp=f.t)
                for f in self.frames
            )
            for msg in can.MessageSync(msgs, timestamps=True, skip=3600.0):
                now = time.perf_counter() - start
                bus.send(msg)
                self.send_errors.append(now - msg.timestamp)
                if self._stop.is_set():
                    break
        except can.CanError as exc:
            self._error = f"replay sender: {exc}"
        finally:
            bus.shutdown()
            self._done.set()
