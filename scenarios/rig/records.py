"""What :class:`~scenarios.rig.rig.Rig` gives a test: frames, and the plant's state (the single
synchroniser's or the whole gearbox's)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class Frame:
    """A frame on the rig's bus: simulated time (s), message name, signals (choices by their DBC names)."""

    t: float
    name: str
    signals: Mapping[str, Any]


@dataclass(frozen=True)
class PlantState:
    """The plant after the last tick, read only: sleeve travel as its sensor reads it (mm) and speed (mm/s),
    cylinder pressures (bar), cone slip (rad/s), when it engaged (s), the phase's name, engaged. The same
    record in process and over the bus (there the gearbox process writes it after every tick)."""

    time_s: float
    sleeve_mm: float
    sleeve_speed_mm_s: float
    cylinder1_bar: float
    cylinder2_bar: float
    slip_rad_s: float
    #: when the current engagement engaged (plant time, s; None: not yet) — the batch run's event time
    engaged_at_s: float | None
    phase: str
    engaged: bool


@dataclass(frozen=True)
class GearboxState:
    """The whole gearbox after the last tick, read only: its time (s), each rail's travel as its sensor reads
    it (mm, + towards the rail's second gear), the gear engaged on each input shaft (``None``: neutral), the
    input shafts' and the output shaft's speeds (rpm). The same record in process and over the bus."""

    time_s: float
    rails_mm: Mapping[str, float]
    engaged: Mapping[str, str | None]
    shaft_rpm: Mapping[str, float]
    output_rpm: float
