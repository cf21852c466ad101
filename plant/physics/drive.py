"""The output shaft as the gearbox sees it: the vehicle states its speed, the shaft reaches it at no more
than the acceleration a vehicle can give it.

The output shaft turns with the driven wheels through the final drive, ω_out = i_f · ω_wheel. The fastest
the wheels change speed is a wheel locking under hard braking or spinning up on ice: an estimate of
|ω̇_wheel| ≲ 1000 rad/s² (a wheel at 100 rad/s, 115 km/h on a 0.32 m wheel, locked within 0.1 s), and
i_f ≤ 4.5 for passenger cars, so |ω̇_out| ≲ 4500 rad/s² (docs/physics.md, the output shaft). A stated
speed further away than that allows within one step (a frame from a faulty or hostile sender: 0 ↔ 16383.75
rpm at the frame's cycle) is reached at the bound, and counted — the synchroniser is never handed a slip
step no driveline can make.
"""

from __future__ import annotations

import math

#: the output shaft's largest angular acceleration, rad/s² (module docstring: i_f · |ω̇_wheel| ≈ 4500)
MAX_OUTPUT_ACCELERATION = 5000.0


class OutputShaft:
    """The output shaft's speed ω_out (rad/s), following the speed the vehicle states at
    |dω_out/dt| ≤ :data:`MAX_OUTPUT_ACCELERATION`."""

    def __init__(self, speed: float, max_acceleration: float = MAX_OUTPUT_ACCELERATION):
        self.speed = speed
        self.stated = speed
        self.max_acceleration = max_acceleration
        #: stated speeds the shaft could not take within one step of the node (reached at the bound)
        self.limited = 0
        self._period = 1e-3

    def state(self, speed: float, period_s: float) -> None:
        """The vehicle states ``speed`` (rad/s); the node steps every ``period_s`` (s)."""
        if not math.isfinite(speed):
            return
        self._period = period_s
        if abs(speed - self.speed) > self.max_acceleration * period_s * (1 + 1e-9):
            self.limited += 1
        self.stated = speed

    def follow(self) -> float | None:
        """The speed after one step towards the stated one; None when it is there already."""
        gap = self.stated - self.speed
        if gap == 0.0:
            return None
        most = self.max_acceleration * self._period
        self.speed = self.stated if abs(gap) <= most * (1 + 1e-9) else self.speed + math.copysign(most, gap)
        return self.speed
