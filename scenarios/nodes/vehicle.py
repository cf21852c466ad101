"""The vehicle of the whole gearbox (``VEH`` of the whole-gearbox configuration): a drive — the output
shaft's speed changing at a rate, the pedal, a driver's gear request at set times — and the clutch swap, done
when the shift schedule wants the gear the TCU has pre-selected and the TCU reports it engaged on the idle
shaft. Publishes ``VEH_GearboxDrive`` every 10 ms; reads ``TCU_GearboxStatus``.

The clutch swap is the TCU's decision, made here on its behalf until the clutches are the TCU's: the node
is handed the TCU's shift schedule (a callable ``schedule(gear, output_rpm, pedal) → gear``) and the
gearbox's ratios by whoever assembles it, and imports no ECU code. Pure and time-stepped; speeds in rpm,
times in s.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any, TypedDict

from dctsim.dbc import Codec, Decoded
from dctsim.dbc.layout import CLUTCH_OF_SHAFT, CODE_OF_GEAR, GEAR_OF_CODE, SHAFT_OF_GEAR
from dctsim.dbc.lockstep import NodeSummary
from dctsim.scenarios.format.spec import Drive, DriveStep

#: a shift schedule: (the gear driving, output rpm, pedal 0 … 1) → the gear to drive in
Schedule = Callable[[str, float, float], str]


class Shift(TypedDict):
    """A clutch swap: when (s) and into which gear."""

    t: float
    gear: str


class DriveVehicleSummary(NodeSummary, total=False):
    """What the whole gearbox's vehicle reports when it stops (``VEH.json`` of a run)."""

    node: str
    configuration: str  # "gearbox"
    gear: str
    output_rpm: float
    shifts: list[Shift]


class DriveVehicleNode:
    name = "VEH"
    phase = 0
    receives = ("TCU_GearboxStatus",)

    def __init__(
        self,
        codec: Codec,
        drive: Drive,
        duration_s: float,
        schedule: Schedule,
        ratios: Mapping[str, float],
        period_s: float = 1e-3,
    ):
        """``drive``: what the vehicle does; it is done at ``duration_s``; ``schedule``: the TCU's shift
        schedule; ``ratios``: the gearbox's ratios (engine speed = ratio × output speed)."""
        self.codec = codec
        self.drive = drive
        self.duration_s = duration_s
        self.schedule = schedule
        self.ratios = dict(ratios)
        self.period = period_s
        self.gear = drive.start_gear
        self.output_rpm = drive.start_rpm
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
        current = self.drive.steps[0]
        for step in self.drive.steps:
            if step.at_s <= t + 1e-9:
                current = step
        return current

    def step(self, t: float) -> list[tuple[str, bytes]]:
        now = self._step_now(t)
        if self._last_t is not None:
            self.output_rpm = max(0.0, self.output_rpm + now.rate_rpm_s * (t - self._last_t))
        self._last_t = t
        self._swap(t, now.pedal)
        if t >= self.duration_s - 1e-9:
            self.done = True
        if round(t / self.period) % self.every:
            return []
        engine = self.ratios[self.gear] * self.output_rpm
        signals = {
            "OutputShaftSpeed": self.output_rpm,
            "EngineSpeed": engine,
            "ClosedClutch": CLUTCH_OF_SHAFT[SHAFT_OF_GEAR[self.gear]],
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
        wanted = self.schedule(self.gear, self.output_rpm, pedal)
        idle = "EvenGear" if SHAFT_OF_GEAR[self.gear] == "odd" else "OddGear"
        if wanted == target and GEAR_OF_CODE.get(int(self.status[idle])) == target:
            self.gear = target
            self.shifts.append((t, target))

    def summary(self) -> DriveVehicleSummary:
        return {
            "node": self.name,
            "configuration": "gearbox",
            "gear": self.gear,
            "output_rpm": self.output_rpm,
            "shifts": [{"t": t, "gear": g} for t, g in self.shifts],
        }
