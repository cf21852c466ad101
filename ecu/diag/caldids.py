"""The calibration values a tester may write (WriteDataByIdentifier, 0x2E) and read back (0x22).

Each writable data identifier carries one key of the TCU's calibration (:data:`ecu.calibration.KEYS`) as
a whole number of a fixed unit. A written value is validated as a calibration file's would be — its range
and the relations between keys, against the calibration that will apply — then kept in the TCU's NVM, and
takes effect at the next ECUReset or TCU start (a production ECU does not change thresholds under a running
engagement). Reading one gives the value that will apply then: the written one, else the one in effect.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

from dctsim.ecu.calibration import KEYS, Calibration
from dctsim.ground.errors import DiagDataError


@dataclass(frozen=True)
class CalibrationDid:
    """A writable data identifier: its calibration key, the value's struct format and its scale (the value in
    the key's unit × ``scale`` is the number on the wire)."""

    did: int
    key: str
    fmt: str
    scale: float
    unit: str  # the wire value's unit, for documentation

    def encode(self, value: float) -> bytes:
        return struct.pack(self.fmt, round(value * self.scale))

    def decode(self, data: bytes) -> float | int:
        """The key's value in its own unit (an int for whole-number keys); :class:`DiagDataError` for a wrong
        length."""
        if len(data) != struct.calcsize(self.fmt):
            raise DiagDataError(f"{len(data)} bytes, not {struct.calcsize(self.fmt)}")
        (raw,) = struct.unpack(self.fmt, data)
        value = raw / self.scale
        return int(value) if KEYS[self.key][3] and value == int(value) else value

    def current(self, cal: Calibration) -> float:
        return float(getattr(cal, KEYS[self.key][0]))


#: the writable calibration values (a selection: the thresholds an engineer tunes on a gearbox)
CALIBRATION_DIDS = {
    d.did: d
    for d in (
        CalibrationDid(0x0300, "position.hub_zone_mm", ">H", 1e3, "µm"),
        CalibrationDid(0x0301, "position.engaged_mm", ">H", 1e3, "µm"),
        CalibrationDid(0x0302, "override.stop_speed_mm_s", ">H", 10.0, "0.1 mm/s"),
        CalibrationDid(0x0303, "override.retract_margin_mm", ">H", 1e3, "µm"),
        CalibrationDid(0x0304, "override.max_retries", ">B", 1.0, "count"),
        CalibrationDid(0x0305, "excitation.trigger_mm", ">H", 1e3, "µm"),
        CalibrationDid(0x0306, "monitoring.engagement_timeout_ms", ">I", 1.0, "ms"),
        CalibrationDid(0x0307, "monitoring.disengagement_timeout_ms", ">I", 1.0, "ms"),
    )
}
#: the number of written values not yet in effect (0 after an ECUReset or a start)
PENDING_DID = 0x0109
