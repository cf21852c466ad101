"""The whole gearbox's shift schedule: in which gear to drive at an output speed and pedal, with the gear
ratios and shift points of the TCU's calibration (``[gearbox]``, ``[schedule]``, docs/calibration.md).

Shift points are engine speeds, rpm, rising with the pedal (0 … 1): up-shift above ``up``, down-shift below
``down`` — the gap between them is the hysteresis that keeps a steady drive from hunting.
"""

from __future__ import annotations

from dataclasses import dataclass

from dctsim.dbc.layout import FORWARD
from dctsim.ecu.calibration import Calibration


@dataclass(frozen=True)
class ShiftSchedule:
    ratios: dict[str, float]  # forward gear → ratio (input shaft / gear speed)
    up_idle_rpm: float
    up_full_rpm: float
    down_idle_rpm: float
    down_full_rpm: float
    kick_down_pedal: float

    @classmethod
    def of(cls, cal: Calibration) -> ShiftSchedule:
        """The schedule of calibration ``cal``."""
        return cls(
            {g: cal.ratio(g) for g in FORWARD},
            cal.up_idle_rpm,
            cal.up_full_rpm,
            cal.down_idle_rpm,
            cal.down_full_rpm,
            cal.kick_down_pedal,
        )

    def up(self, pedal: float) -> float:
        return self.up_idle_rpm + (self.up_full_rpm - self.up_idle_rpm) * pedal

    def down(self, pedal: float) -> float:
        return self.down_idle_rpm + (self.down_full_rpm - self.down_idle_rpm) * pedal

    def gear(self, current: str, output_rpm: float, pedal: float) -> str:
        """The gear to drive in: ``current`` moved up or down one step at a time while its engine speed is
        past a shift point; at a kick-down, the lowest gear that stays below the full-pedal up-shift."""
        ratios = self.ratios
        k = FORWARD.index(current)
        if pedal >= self.kick_down_pedal:
            for g in FORWARD:
                if ratios[g] * output_rpm < self.up(1.0):
                    return g if FORWARD.index(g) < k else current
        while k < len(FORWARD) - 1 and ratios[FORWARD[k]] * output_rpm > self.up(pedal):
            k += 1
        while k > 0 and ratios[FORWARD[k]] * output_rpm < self.down(pedal):
            k -= 1
        return FORWARD[k]
