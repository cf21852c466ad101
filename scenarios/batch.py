"""Batch wiring: plant and TCU in one process, exchanging *encoded frames* through the dbc codec.

Every tick (the TCU's fast period, 1 ms by default):
1. the gearbox samples its sensors and encodes the sensor frames due (DBC cycle times, E2E on the
   protected ones); the shift requester encodes VEH_ShiftRequest when due;
2. the TCU receives them (decoded, CRC and counter checked) and runs its tasks;
3. the gearbox decodes TCU_SyncCmd and holds that command while the plant integrates to the next tick.
So quantisation, counters and CRCs are exactly what a bus would carry; only transport and clock are absent.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from dbc import Codec
from ecu import Calibration, SyncRequest, SyncState, Tcu, load_calibration
from plant import Plant, PlantParams
from plant.io import SENSOR_MESSAGES, command_from_signals, sensor_signals
from plant.params import clutch_name

PHASE_KEYS = ("cone_contact", "synchronised", "unblocked", "hub_contact", "engaged")


@dataclass
class EngagementResult:
    clutch: str
    shift: str
    alignment: float
    strategy: str
    engaged: bool
    duration_ms: float | None
    phases: dict
    overrides: int
    sync_state: str
    fault_code: str
    ecu_engagement_time_ms: float | None
    slip_at_hub_contact_rad_s: float | None
    frames: int
    trace: dict | None = field(default=None, repr=False)
    commands: list | None = field(default=None, repr=False)

    def to_json(self) -> dict:
        return {
            "duration_ms": self.duration_ms, "engaged": self.engaged, "phases": self.phases,
            "overrides": self.overrides, "strategy": self.strategy, "clutch": self.clutch,
            "shift": self.shift, "alignment": self.alignment, "sync_state": self.sync_state,
            "fault_code": self.fault_code, "ecu_engagement_time_ms": self.ecu_engagement_time_ms,
            "slip_at_hub_contact_rad_s": self.slip_at_hub_contact_rad_s, "frames": self.frames,
        }


def _ms(value):
    return None if value is None else round(value * 1e3, 4)


def run_engagement(params: PlantParams, shift: str, alignment: float, strategy: str,
                   cal: Calibration | None = None, codec: Codec | None = None, *,
                   max_time_s: float = 0.4, settle_s: float = 0.002, trace: bool = False) -> EngagementResult:
    """One Engage request at t = 0, run until full engagement (+``settle_s``), a TCU failure or ``max_time_s``."""
    codec = codec or Codec()
    cal = cal or load_calibration()
    tick = cal.fast_period_ms * 1e-3
    plant = Plant(params, shift, alignment, trace=trace)
    tcu = Tcu(strategy, cal, codec)
    ids = {name: codec.frame_id(name) for name in (*SENSOR_MESSAGES, "VEH_ShiftRequest", "TCU_SyncCmd",
                                                    "TCU_SyncStatus")}
    period_ticks = {name: max(1, int(round(codec.cycle_time_s(name) / tick)))
                    for name in (*SENSOR_MESSAGES, "VEH_ShiftRequest")}
    counters = {name: 0 for name in (*SENSOR_MESSAGES, "TCU_SyncCmd")}
    commands = [] if trace else None
    frames = 0
    n_max = int(math.ceil(max_time_s / tick))
    engaged_at = None
    for k in range(n_max + 1):
        t = k * tick
        # 1. gearbox and requester frames due at t
        sensors = plant.sensors()
        outgoing = []
        for name in SENSOR_MESSAGES:
            if k % period_ticks[name] == 0:
                counter = counters[name] if codec.is_protected(name) else None
                outgoing.append((name, codec.encode(name, sensor_signals(sensors, name), counter, saturate=True)))
                counters[name] += 1
        if k % period_ticks["VEH_ShiftRequest"] == 0:
            outgoing.append(("VEH_ShiftRequest", codec.encode("VEH_ShiftRequest",
                                                              {"SyncRequest": int(SyncRequest.ENGAGE),
                                                               "TargetGear": 4})))
        # 2. TCU receives and runs its tasks
        for name, data in outgoing:
            tcu.receive(codec.decode(ids[name], data), t)
        for name, signals in tcu.tasks(t):
            counter = counters.get(name) if codec.is_protected(name) else None
            data = codec.encode(name, signals, counter)
            if counter is not None:
                counters[name] += 1
            outgoing.append((name, data))
            # 3. gearbox takes the command
            if name == "TCU_SyncCmd":
                active, idle, excite = command_from_signals(codec.decode(ids[name], data).signals)
                plant.command(active, idle, excite)
                if commands is not None:
                    commands.append((t, active, idle, excite))
        frames += len(outgoing)
        if plant.engaged and engaged_at is None:
            engaged_at = t
        if engaged_at is not None and t - engaged_at >= settle_s:
            break
        if tcu.state in (SyncState.FAILED, SyncState.SAFE_STATE):
            break
        plant.advance_to(t + tick)

    events = plant.events()
    phases = {key: _ms(events[key]) for key in PHASE_KEYS}
    phases["interlocked"] = _ms(events["interlocked"])
    ctl = tcu.controller
    return EngagementResult(
        clutch=clutch_name(params), shift=shift, alignment=alignment, strategy=strategy,
        engaged=plant.engaged, duration_ms=_ms(events["engaged"]), phases=phases,
        overrides=ctl.override_count, sync_state=SyncState(ctl.state).name,
        fault_code=tcu.fault.name, ecu_engagement_time_ms=_ms(ctl.engagement_time_s),
        slip_at_hub_contact_rad_s=events["slip_at_hub_contact_rad_s"], frames=frames,
        trace=plant.trace() if trace else None, commands=commands,
    )

