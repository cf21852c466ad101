"""Hub-contact position learn: the TCU moves the sleeve slowly towards the gear and reports where the
chamfers stop it — the ring's (synchronisation: the sleeve held at X₀ while the cone works) and the gear's
dog teeth (X_C, where indexing begins). A workshop routine (UDS RoutineControl 0x0203), run from neutral.

With on/off solenoids the sleeve cannot be pushed gently; it is made to follow a position reference that
moves at ``learn.creep_speed_mm_s`` (≈ 5 % of the free stroke's speed): the active solenoid is energised while
the sleeve is more than ``learn.band_mm`` behind the reference, the idle one while it is as far ahead (the
valves' lag makes it swing ± 0.5 mm about the reference; a lead on the speed, tried at 3–10 ms, made it stall
short of the chamfers and report false contacts). Where
chamfers hold the sleeve the reference runs away from it; a following error of ``learn.following_error_mm``
while pushed is the contact, and the learned position is where that error began to build. Then the idle
cylinder returns the sleeve to neutral. The ring is met first with the active solenoid held on (it has to
synchronise the gear, which a creep could not do against the drag); the creep starts once the ring has let
the sleeve through and the sleeve has been braked.

Positions are sleeve travel as the TCU senses it (mm, + towards the gear); times in s.
"""

from __future__ import annotations

import math
import struct

from dctsim.ecu.calibration import Calibration
from dctsim.ecu.controller import Command

RUNNING, COMPLETED, ABORTED = 1, 2, 3
#: why a learn ended without a position (the results' last byte)
REASONS = {"": 0, "timeout": 1, "engaged without contact": 2, "sleeve signal lost": 3, "vehicle request": 4}
NOT_FOUND = 0xFFFF
#: the ring holds the sleeve when it stays within 2 × band for this many ticks: the ring holds it for
#: 40–50 ms at full force, the free stroke covers 3.5 mm in as long, and real-time frame jitter (a frame
#: late, two in one tick) does not look like a stop
RING_WINDOW_TICKS = 10


class PositionLearn:
    """One learn, started at ``t0`` (s); :meth:`step` each fast-task tick gives the solenoid command."""

    def __init__(self, cal: Calibration, t0: float):
        self.cal = cal
        self.t0 = t0
        self.dt = cal.fast_period_ms * 1e-3
        self.phase = "approach"
        self.status = RUNNING
        self.reason = ""
        self.ring_mm: float | None = None  # where the ring held the sleeve (synchronisation)
        self.hub_mm: float | None = None  # where the gear's chamfers held it
        self._last: float | None = None
        self._reference = 0.0
        self._tracked = 0
        self._error_from: float | None = None  # where the following error began to build
        self._recent: list[float] = []  # approach: the latest positions
        self._kick = 0  # retract: fast-task ticks of a push towards neutral still to go
        # the reference needs this many ticks to run a following error's length ahead
        self._settle_ticks = math.ceil(cal.learn_following_error_mm / (cal.learn_creep_speed_mm_s * self.dt))

    @property
    def running(self) -> bool:
        return self.status == RUNNING

    def abort(self, reason: str) -> None:
        """End the learn without a position (the sleeve is returned to neutral first)."""
        if self.phase != "retract":
            self.reason = reason
            self.phase = "retract"

    def step(self, t: float, position_mm: float | None) -> Command:
        cal = self.cal
        if position_mm is None:  # no sensor, no control: both off, and the learn is over
            self.reason = self.reason or "sleeve signal lost"
            self.status = ABORTED
            return Command()
        x = position_mm
        v = 0.0 if self._last is None else (x - self._last) / self.dt  # mm/s
        self._last = x
        if self.phase != "retract" and t - self.t0 > cal.learn_timeout_ms * 1e-3:
            self.abort("timeout")
        if self.phase != "retract" and x >= cal.engaged_mm:
            self.abort("engaged without contact")
        if self.phase == "approach":
            self._recent.append(x)
            recent = self._recent[-RING_WINDOW_TICKS:]
            held = len(recent) == RING_WINDOW_TICKS and max(recent) - min(recent) < 2 * cal.learn_band_mm
            if self.ring_mm is None and x > cal.neutral_window_mm and held:
                self.ring_mm = x  # held by the ring while the cone synchronises
            if self.ring_mm is not None and x > self.ring_mm + 2 * cal.learn_band_mm:
                self.phase = "brake"  # the ring has let go: the sleeve flies towards the gear
            return Command(active=True)
        if self.phase == "brake":
            if v < 1.5 * cal.learn_creep_speed_mm_s:
                self.phase, self._reference, self._tracked = "creep", x, 0
                return Command()
            return Command(idle=True)
        if self.phase == "creep":
            return self._creep(x)
        # retract as a disengagement does: pushed out while above the release travel, then coasting into
        # the detent, kicked towards neutral when it stops outside; over once at rest in the neutral window
        at_rest = abs(v) < cal.rest_speed_mm_s
        if abs(x) < cal.neutral_window_mm and at_rest:
            self.status = ABORTED if self.reason else COMPLETED
            return Command()
        if x > cal.disengage_release_mm:
            return Command(idle=True)
        if at_rest and self._kick == 0:
            self._kick = max(1, round(cal.disengage_kick_ms / cal.fast_period_ms))
        if self._kick > 0 and abs(x) < cal.neutral_window_mm:
            self._kick = 0  # in the window: the detent takes it from here
        if self._kick > 0:
            self._kick -= 1
            return Command(active=x < 0, idle=x > 0)
        return Command()

    def _creep(self, x: float) -> Command:
        cal = self.cal
        self._reference += cal.learn_creep_speed_mm_s * self.dt
        error = self._reference - x  # > 0: behind the reference
        if error <= cal.learn_band_mm:
            self._error_from = None
        elif self._error_from is None:
            self._error_from = x
        else:
            self._error_from = max(self._error_from, x)
        if abs(error) < cal.learn_following_error_mm:
            self._tracked += 1
        if error > cal.learn_following_error_mm and self._tracked >= self._settle_ticks:
            self.hub_mm = self._error_from
            self.phase = "retract"
            return Command(idle=True)
        return Command(active=error > cal.learn_band_mm, idle=error < -cal.learn_band_mm)

    def record(self) -> bytes:
        """The routine's results: status (1 running, 2 completed, 3 aborted), the ring and hub contact
        positions (µm, 0xFFFF: not found), the reason an aborted learn ended."""

        def um(value: float | None) -> int:
            return NOT_FOUND if value is None else max(0, min(NOT_FOUND - 1, round(value * 1e3)))

        return struct.pack(">BHHB", self.status, um(self.ring_mm), um(self.hub_mm), REASONS[self.reason])
