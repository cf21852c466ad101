"""The vehicle of the whole gearbox (``VEH`` of the whole-gearbox configuration): a drive sequence
(:mod:`scenarios.format.drive`) — the output shaft's speed changing at a rate, the pedal, a driver's gear
request at set times — and the clutch swap, done when the shift schedule wants the gear the TCU has
pre-selected and the TCU reports it engaged on the idle shaft. Publishes ``VEH_GearboxDrive`` every 10 ms;
reads ``TCU_GearboxStatus``.

Pure and time-stepped; speeds in rpm, times in s.
"""

from __future__ import annotations

from typing import Any

from dctsim.dbc import Codec, Decoded
from dctsim.ecu.preselect import CODE_OF_GEAR, GEAR_OF_CODE, RATIOS, SHAFT_OF_GEAR, ShiftSchedule
from dctsim.scenarios.format.drive import DriveSequence, DriveStep, shipped_drives

#: the shipped drive sequences (``scenarios/files/drive``)
SEQUENCES = shipped_drives()


class DriveVehicle:
    name = "VEH"
    phase = 0
    receives = ("TCU_GearboxStatus",)

    def __init__(self, codec: Codec, sequence: DriveSequence, period_s: float = 1e-3):
        self.codec = codec
        self.sequence = sequence
        self.schedule = ShiftSchedule()
        self.period = period_s
        self.gear = sequence.start_gear
        self.output_rpm = sequence.start_rpm
        self.every = max(1, round(codec.period_s("VEH_GearboxDrive") / period_s))
        self.status: dict[str, Any] = {}
        self.shifts: list[tuple[float, str]] = []
        self.done = False
        self._last_t: float | None = None

    def warm_up(self) -> None:
        """Nothing to compile ahead: a lockstep node is never late."""

    def on_frame(self, frame: Decoded, t: float) -> None:
        self.status = dict(frame.signals)

    def _step_now(self, t: float) -> DriveStep:
        current = self.sequence.steps[0]
        for step in self.sequence.steps:
            if step.at_s <= t + 1e-9:
                current = step
        return current

    def step(self, t: float) -> list[tuple[str, bytes]]:
        now = self._step_now(t)
        if self._last_t is not None:
            self.output_rpm = max(0.0, self.output_rpm + now.rate_rpm_s * (t - self._last_t))
        self._last_t = t
        self._swap(t, now.pedal)
        if t >= self.sequence.duration_s - 1e-9:
            self.done = True
        if round(t / self.period) % self.every:
            return []
        engine = RATIOS[self.gear] * self.output_rpm
        signals = {
            "OutputShaftSpeed": self.output_rpm,
            "EngineSpeed": engine,
            "ClosedClutch": 1 if SHAFT_OF_GEAR[self.gear] == "odd" else 2,
            "DrivingGear": CODE_OF_GEAR[self.gear],
            "Pedal": round(now.pedal * 100),
            "GearRequest": CODE_OF_GEAR[now.request] if now.request else 0,
        }
        return [("VEH_GearboxDrive", self.codec.encode("VEH_GearboxDrive", signals, saturate=True))]

    def _swap(self, t: float, pedal: float) -> None:
        """The clutches swap once the schedule wants the TCU's target and the TCU has it engaged."""
        if not self.status:
            return
        target = GEAR_OF_CODE.get(int(self.status["TargetGear"]))
        if target is None or target == "R" or SHAFT_OF_GEAR[target] == SHAFT_OF_GEAR[self.gear]:
            return
        wanted = self.schedule.gear(self.gear, self.output_rpm, pedal)
        idle = "EvenGear" if SHAFT_OF_GEAR[self.gear] == "odd" else "OddGear"
        if wanted == target and GEAR_OF_CODE.get(int(self.status[idle])) == target:
            self.gear = target
            self.shifts.append((t, target))

    def summary(self) -> dict[str, Any]:
        return {
            "node": self.name,
            "sequence": self.sequence.name,
            "gear": self.gear,
            "output_rpm": self.output_rpm,
            "shifts": [{"t": t, "gear": g} for t, g in self.shifts],
        }
