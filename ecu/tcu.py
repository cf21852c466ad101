"""The virtual TCU: COM layer + synchroniser state machine + strategy, with its cyclic tasks.

Pure and stepped with explicit time: the caller delivers decoded frames (``receive``) and calls
``tasks(t)`` on the fast-task grid; it gets back the frames to send as (message, signals) pairs.
The TCU knows the gearbox only through the bus signals of the DBC.
"""

from __future__ import annotations

from dbc import Codec, Decoded
from ecu.calibration import Calibration
from ecu.com import ComLayer
from ecu.controller import Command, SyncController
from ecu.states import FaultCode, SyncRequest, SyncState
from ecu.strategies import make_strategy

INPUTS = ("GBX_SleevePosition", "GBX_Pressures", "GBX_Speeds", "VEH_ShiftRequest")


class Tcu:
    def __init__(self, strategy: str, cal: Calibration, codec: Codec):
        self.cal = cal
        self.codec = codec
        self.strategy = make_strategy(strategy, cal)
        self.controller = SyncController(self.strategy, cal)
        self.com = ComLayer({name: codec.cycle_time_s(name) for name in INPUTS}, cal.input_timeout_cycles)
        self.command = Command()
        self._fast_tick = 0
        self._ticks_per_slow = max(1, cal.slow_period_ms // cal.fast_period_ms)

    def receive(self, frame: Decoded, t: float) -> None:
        self.com.receive(frame, t)

    def _sleeve_position(self, t: float):
        if not self.com.fresh("GBX_SleevePosition", t):
            return None
        return self.com.value("GBX_SleevePosition", "SleevePosition")

    def tasks(self, t: float) -> list[tuple[str, dict]]:
        """Run the tasks due at ``t`` (s): the fast task always, the slow task every slow period."""
        out = []
        position = self._sleeve_position(t)
        request = SyncRequest(int(self.com.value("VEH_ShiftRequest", "SyncRequest", 0)))
        ctl = self.controller
        input_ok = position is not None or ctl.state in (SyncState.IDLE, SyncState.ENGAGED, SyncState.FAILED)
        self.command = ctl.fast_task(t, position, request, input_ok)
        out.append(("TCU_SyncCmd", {"ActiveSolenoid": int(self.command.active),
                                    "IdleSolenoid": int(self.command.idle),
                                    "ExcitationEngage": int(self.command.excitation)}))
        if self._fast_tick % self._ticks_per_slow == 0:
            out.append(("TCU_SyncStatus", self.status_signals()))
        self._fast_tick += 1
        return out

    def status_signals(self) -> dict:
        ctl = self.controller
        eng_ms = (ctl.engagement_time_s or 0.0) * 1e3
        return {"SyncState": int(ctl.state), "OverrideCount": min(ctl.override_count, 15),
                "EngagementTime": min(round(eng_ms, 2), 655.35), "FaultCode": int(ctl.fault),
                "Strategy": self.strategy.code}

    @property
    def state(self) -> SyncState:
        return self.controller.state

    @property
    def fault(self) -> FaultCode:
        return self.controller.fault
