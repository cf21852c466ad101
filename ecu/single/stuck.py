"""The sleeve position's plausibility against its cylinders: a sleeve pushed where nothing holds it moves.

A sensor that freezes at a plausible value sends valid frames (CRC, alive counter, range and gradient all
pass); what gives it away is the actuator: the net cylinder pressure pushes the sleeve, and the position does
not change. Production TCUs monitor this pair (the "position does not follow the actuation" check of an
electro-hydraulic shift actuator). Nothing holds a pushed sleeve except its stops: forward (into the gear)
the blocker ring while it blocks (at the cone contact, ``stuck.ring_from_mm`` … ``ring_to_mm``) and the
chamfers and end stop beyond ``stuck.chamfer_from_mm``; backward, nothing short of neutral. Elsewhere a
push of ``stuck.push_bar`` (net, active minus idle, on the 20 mm bore: 94 N against the detent's 50 N peak)
moves a free 1 kg sleeve by ``stuck.band_mm`` within a millisecond or two.

The monitor judges each new position sample once, with a pressure sample no older than two of its cycles
(a late frame is no standstill, a stale pressure no push: real time on a loaded host must not look like a
stuck sensor). It adds up the time of the samples with such a push during which the position stayed within
``band_mm`` of where it was; at ``stuck.time_ms`` the fault is set, and it stays set until the position
moves by more than ``band_mm`` (the sensor, or the sleeve, lives again). Samples without a push do not clear
the sum (kicks of 10 ms at a time add up), motion does.
"""

from __future__ import annotations

from dctsim.ecu.calibration import Calibration


class StuckSleeveMonitor:
    """:meth:`sample` once per new position sample; :attr:`active` while the position has not followed a
    push for ``stuck.time_ms``; :attr:`longest_ms` the most pushed time without motion seen (calibration)."""

    def __init__(self, cal: Calibration, sample_period_ms: float):
        self.cal = cal
        self.sample_period_ms = sample_period_ms  # the position sensor's cycle
        self.active = False
        self._reference_mm: float | None = None  # where the sleeve was when it last moved
        self._pushed_samples = 0  # samples pushed without moving since then
        self.longest_ms = 0.0

    def _free(self, x_mm: float, net_push_bar: float) -> bool:
        """True when a net push of ``net_push_bar`` (bar, + towards the gear) at travel ``x_mm`` (mm) acts
        on a sleeve nothing holds."""
        cal = self.cal
        if net_push_bar >= cal.stuck_push_bar:  # into the gear: the ring and the chamfers hold it
            return x_mm < cal.stuck_ring_from_mm or cal.stuck_ring_to_mm < x_mm < cal.stuck_chamfer_from_mm
        if net_push_bar <= -cal.stuck_push_bar:  # back towards neutral: free until neutral
            return x_mm > cal.neutral_window_mm
        return False

    def sample(self, position_mm: float | None, active_bar: float | None, idle_bar: float | None) -> bool:
        """One new position sample (mm, None: not valid) and the cylinder pressures (bar, None: not valid or
        stale). Returns :attr:`active`."""
        if position_mm is None:
            return self.active  # nothing to judge: the input's own monitors have it
        if self._reference_mm is None or abs(position_mm - self._reference_mm) > self.cal.stuck_band_mm:
            self._reference_mm, self._pushed_samples, self.active = position_mm, 0, False
            return False
        if active_bar is None or idle_bar is None or not self._free(position_mm, active_bar - idle_bar):
            return self.active
        self._pushed_samples += 1
        pushed_ms = self._pushed_samples * self.sample_period_ms
        self.longest_ms = max(self.longest_ms, pushed_ms)
        if pushed_ms >= self.cal.stuck_time_ms:
            self.active = True
        return self.active
