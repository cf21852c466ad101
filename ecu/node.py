"""The TCU as a bus node: wraps :class:`ecu.tcu.Tcu` with the alive counters of the frames it sends.

Pure and time-stepped (see :mod:`dbc.node`): the same object runs in batch, lockstep and real time.
"""

from __future__ import annotations

from dbc import Codec, Decoded
from ecu.calibration import Calibration
from ecu.states import SyncState
from ecu.tcu import INPUTS, Tcu


class TcuNode:
    name = "TCU"
    phase = 1  # control: runs after the sensor frames of the same tick have arrived
    receives = INPUTS

    def __init__(self, strategy: str, cal: Calibration, codec: Codec):
        self.codec = codec
        self.tcu = Tcu(strategy, cal, codec)
        self.strategy = strategy
        self.counters: dict[str, int] = {}
        self.done = False  # the TCU runs until stopped

    def warm_up(self) -> None:
        """Run every code path of the tasks once on a scratch TCU, so the first real-time tick is not late."""
        scratch = TcuNode(self.strategy, self.tcu.cal, self.codec)
        sleeve = self.codec.encode("GBX_SleevePosition", {"SleevePosition": 1.0}, counter=0)
        request = self.codec.encode("VEH_ShiftRequest", {"SyncRequest": 1, "TargetGear": 4})
        for k in range(12):
            t = k * 1e-3
            scratch.on_frame(self.codec.decode(self.codec.frame_id("GBX_SleevePosition"), sleeve), t)
            scratch.on_frame(self.codec.decode(self.codec.frame_id("VEH_ShiftRequest"), request), t)
            scratch.step(t)

    def on_frame(self, frame: Decoded, t: float) -> None:
        self.tcu.receive(frame, t)

    def step(self, t: float) -> list[tuple[str, bytes]]:
        """Fast task (and slow task when due) at ``t`` (s); the frames they send."""
        out = []
        for name, signals in self.tcu.tasks(t):
            counter = None
            if self.codec.is_protected(name):
                counter = self.counters.get(name, 0)
                self.counters[name] = counter + 1
            out.append((name, self.codec.encode(name, signals, counter)))
        return out

    def summary(self) -> dict:
        ctl = self.tcu.controller
        return {"node": self.name, "strategy": self.strategy, "sync_state": SyncState(ctl.state).name,
                "fault_code": self.tcu.fault.name, "overrides": ctl.override_count,
                "engagement_time_s": ctl.engagement_time_s, "requests": ctl.records,
                "faults": self.tcu.faults, "fault_log": self.tcu.fault_log, "e2e": self.tcu.com.counters(),
                "sleeve_input": self.tcu.sleeve_status, "pressure_input": self.tcu.pressure_status}
