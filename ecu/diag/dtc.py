"""The TCU's fault memory: one DTC per fault the TCU detects, its ISO 14229-1 status byte, snapshot records,
an occurrence counter, aging over operation cycles, and persistence as an ECU keeps it in NVM.

The status bits (ISO 14229-1:2020 Annex D.2) follow the test results the TCU reports for each DTC
(:meth:`DtcMemory.report`: failed or passed, at a time, with a snapshot of the plant as the TCU sees it):

- ``testFailed`` (bit 0): the latest result; ``testFailedThisOperationCycle`` (1) and
  ``testNotCompletedThisOperationCycle`` (6) are per operation cycle (:meth:`DtcMemory.new_operation_cycle`:
  a TCU start, an ECUReset);
- ``pendingDTC`` (2): failed this cycle or the last; cleared at the end of a cycle whose tests all passed;
- ``confirmedDTC`` (3): failed in :data:`CONFIRM_CYCLES` operation cycles (the TCU's detections are
  debounced already, and each takes it to SafeState: confirmed at once); aged out after
  :data:`AGING_CYCLES` cycles without a failure;
- ``testNotCompletedSinceLastClear`` (4), ``testFailedSinceLastClear`` (5): since ClearDiagnosticInformation;
- ``warningIndicatorRequested`` (7): the rig has no warning lamp; never set.

Snapshot record 1 is the plant at the first failure since the last clear, record 2 at the most recent one;
extended data record 1 is the occurrence counter (failures since the last clear, saturating at 255),
record 2 the aging counter. The memory is written to its NVM file (JSON, atomically) whenever it changes,
with the calibration values a tester wrote (:mod:`ecu.diag.caldids`); a file that cannot be read is
reported (``problem``) and the memory starts empty, a file that cannot be written is reported and the TCU
goes on — never a crash.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from dctsim.ground.errors import NvmError
from dctsim.ground.files import write_atomic

TEST_FAILED = 0x01
TEST_FAILED_THIS_CYCLE = 0x02
PENDING = 0x04
CONFIRMED = 0x08
NOT_COMPLETED_SINCE_CLEAR = 0x10
FAILED_SINCE_CLEAR = 0x20
NOT_COMPLETED_THIS_CYCLE = 0x40
WARNING_INDICATOR = 0x80
#: the status bits by their ISO 14229-1 names (bit 0 first)
STATUS_BIT_NAMES = (
    "testFailed",
    "testFailedThisOperationCycle",
    "pendingDTC",
    "confirmedDTC",
    "testNotCompletedSinceLastClear",
    "testFailedSinceLastClear",
    "testNotCompletedThisOperationCycle",
    "warningIndicatorRequested",
)
#: the status bits this memory supports (ReadDTCInformation's DTCStatusAvailabilityMask)
AVAILABILITY_MASK = 0x7F
#: the status of a DTC never tested since the last clear
CLEARED_STATUS = NOT_COMPLETED_SINCE_CLEAR | NOT_COMPLETED_THIS_CYCLE
CONFIRM_CYCLES = 1
AGING_CYCLES = 40
NVM_VERSION = 2
#: NVM layouts this memory reads (version 1 had no calibration values)
NVM_READABLE = (1, 2)


@dataclass(frozen=True)
class DtcDefinition:
    """A DTC: its 3-byte number (two bytes of the P-code, then the failure type byte), the TCU fault code
    (``TCU_SyncStatus.FaultCode``'s DBC name) it stands for, and what it means."""

    code: str  # e.g. "P1712"
    fault: str
    text: str

    @property
    def number(self) -> int:
        """The 3-byte DTC (ISO 15031-6 encoding of the P-code, failure type byte 0x00)."""
        system = "PCBU".index(self.code[0])
        digits = int(self.code[1:], 16)  # the four characters after the letter, as hex digits
        return ((system << 14) | digits) << 8


#: one DTC per TCU fault (manufacturer codes P17xx: transmission, manufacturer-controlled)
DTCS = (
    DtcDefinition("P1711", "EngagementTimeout", "gear not engaged within the engagement timeout"),
    DtcDefinition("P1712", "SleeveSignalTimeout", "sleeve position signal missing (GBX_SleevePosition)"),
    DtcDefinition("P1713", "SleeveSignalE2E", "sleeve position signal failing its E2E check"),
    DtcDefinition("P1714", "SleeveImplausible", "sleeve position implausible"),
    DtcDefinition("P1715", "OverrideRetriesExhausted", "sleeve override retries exhausted"),
    DtcDefinition("P1716", "DisengagementTimeout", "sleeve not back in neutral within the timeout"),
    DtcDefinition("P1717", "PressureImplausible", "cylinder pressure implausible"),
    DtcDefinition("P1718", "PressureSignalTimeout", "cylinder pressure signal missing (GBX_Pressures)"),
    DtcDefinition("P1719", "RequestTimeout", "shift request signal missing (VEH_ShiftRequest)"),
)
#: the whole gearbox's TCU: its pre-selection layer's faults, and each rail's position signal
GEARBOX_DTCS = (
    DtcDefinition(
        "P1720", "PreselectOnDrivenShaft", "pre-selection asked for on the shaft carrying the engine"
    ),
    DtcDefinition("P1721", "RailNotInNeutral", "a rail did not reach neutral: its shaft is blocked"),
    DtcDefinition("P1722", "TwoGearsOnShaft", "both rails of one shaft seen out of neutral"),
    DtcDefinition("P1723", "Rail13Position", "rail 1/3 position signal lost or implausible"),
    DtcDefinition("P1724", "Rail57Position", "rail 5/7 position signal lost or implausible"),
    DtcDefinition("P1725", "Rail24Position", "rail 2/4 position signal lost or implausible"),
    DtcDefinition("P1726", "Rail6RPosition", "rail 6/R position signal lost or implausible"),
)
BY_FAULT = {d.fault: d for d in DTCS + GEARBOX_DTCS}
BY_CODE = {d.code: d for d in DTCS + GEARBOX_DTCS}
BY_NUMBER = {d.number: d for d in DTCS + GEARBOX_DTCS}


@dataclass
class DtcRecord:
    """What the memory keeps of one DTC."""

    status: int = CLEARED_STATUS
    occurrences: int = 0
    aging: int = 0  # operation cycles since the last failure (confirmed DTCs age out at AGING_CYCLES)
    failed_cycles: int = 0  # operation cycles with a failure (towards CONFIRM_CYCLES)
    first: dict[str, float] | None = None  # snapshot at the first failure since the last clear
    latest: dict[str, float] | None = None  # snapshot at the most recent failure
    passed_this_cycle: bool = False


@dataclass
class DtcMemory:
    """The DTCs of ``definitions`` (the single synchroniser's TCU's :data:`DTCS` by default) and their
    records, persisted to ``path`` (None: kept in memory only)."""

    path: Path | None = None
    records: dict[int, DtcRecord] = field(default_factory=dict)
    #: why the NVM file was not used (unreadable, corrupt, another layout): reported, and the memory reset
    problem: str | None = None
    #: ControlDTCSetting off: test results are not recorded
    recording: bool = True
    #: calibration values a tester wrote (key → value), kept with the DTCs; applied at the next start
    calibration: dict[str, float] = field(default_factory=dict)
    definitions: tuple[DtcDefinition, ...] = DTCS

    def __post_init__(self) -> None:
        if not self.records:
            self.records = {d.number: DtcRecord() for d in self.definitions}
        if self.path is not None:
            self._load()

    # -- test results ------------------------------------------------------------------------------------
    def report(self, fault: str, failed: bool, snapshot: dict[str, float] | None = None) -> None:
        """A test result for the DTC of TCU fault ``fault`` (a DBC FaultCode name)."""
        if not self.recording:
            return
        record = self.records[BY_FAULT[fault].number]
        before = (record.status, record.occurrences)
        record.status &= ~(NOT_COMPLETED_SINCE_CLEAR | NOT_COMPLETED_THIS_CYCLE)
        if failed:
            newly = not record.status & TEST_FAILED
            record.status |= TEST_FAILED | TEST_FAILED_THIS_CYCLE | PENDING | FAILED_SINCE_CLEAR
            if newly:
                record.occurrences = min(255, record.occurrences + 1)
                record.latest = dict(snapshot or {})
                if record.first is None:
                    record.first = dict(snapshot or {})
            record.aging = 0
            if record.failed_cycles + (0 if before[0] & TEST_FAILED_THIS_CYCLE else 1) >= CONFIRM_CYCLES:
                record.status |= CONFIRMED
        else:
            record.status &= ~TEST_FAILED
            record.passed_this_cycle = True
        if (record.status, record.occurrences) != before:
            self.save()

    def new_operation_cycle(self) -> None:
        """An operation cycle ends and the next begins (a TCU start, an ECUReset)."""
        for record in self.records.values():
            failed = bool(record.status & TEST_FAILED_THIS_CYCLE)
            if failed:
                record.failed_cycles += 1
            elif record.passed_this_cycle:
                record.status &= ~PENDING  # a cycle completed without a failure
            if not failed and record.status & CONFIRMED:
                record.aging += 1
                if record.aging >= AGING_CYCLES:
                    record.status &= ~CONFIRMED
                    record.aging = 0
            record.status = (record.status & ~TEST_FAILED_THIS_CYCLE) | NOT_COMPLETED_THIS_CYCLE
            record.passed_this_cycle = False
        self.save()

    def clear(self, group: int = 0xFFFFFF) -> bool:
        """ClearDiagnosticInformation: every DTC (group 0xFFFFFF) or one; False for a group it has not."""
        if group != 0xFFFFFF and group not in self.records:
            return False
        for number in self.records if group == 0xFFFFFF else (group,):
            self.records[number] = DtcRecord()
        self.save()
        return True

    # -- reading -----------------------------------------------------------------------------------------
    def matching(self, mask: int) -> list[tuple[int, int]]:
        """(DTC, status) of every DTC whose status has a bit of ``mask`` (ReadDTCInformation 0x02)."""
        return [(n, r.status & AVAILABILITY_MASK) for n, r in self.records.items() if r.status & mask]

    def status_of(self, fault: str) -> int:
        return self.records[BY_FAULT[fault].number].status

    def statuses(self) -> dict[str, int]:
        """Each DTC's status byte, by its code (P1712 …): what a run's summary reports."""
        return {d.code: self.records[d.number].status for d in self.definitions}

    def write_calibration(self, key: str, value: float) -> bool:
        """Keep a calibration value a tester wrote; False if the NVM file could not be written (the value
        is then not kept)."""
        before = self.calibration.get(key)
        self.calibration[key] = value
        if self.save():
            return True
        if before is None:
            del self.calibration[key]
        else:
            self.calibration[key] = before
        return False

    # -- NVM -----------------------------------------------------------------------------------------------
    def save(self) -> bool:
        """Write the memory to its NVM file, atomically (a reader sees the old file or the new one); False,
        with ``problem`` saying why, when the file system refuses (the TCU goes on from memory)."""
        if self.path is None:
            return True
        text = json.dumps(
            {
                "version": NVM_VERSION,
                "dtcs": {f"{n:06X}": asdict(r) for n, r in self.records.items()},
                "calibration": self.calibration,
            }
        )
        try:
            write_atomic(self.path, text, fsync=True)
        except OSError as exc:
            self.problem = f"{self.path}: cannot write the NVM file ({exc.strerror or exc})"
            return False
        return True

    def _load(self) -> None:
        assert self.path is not None
        if not self.path.exists():
            return
        try:
            raw: Any = json.loads(self.path.read_text(encoding="utf-8"))
            if not isinstance(raw, dict) or raw.get("version") not in NVM_READABLE:
                raise NvmError(f"not a version-{NVM_VERSION} DTC memory")
            loaded = {}
            for key, fields in raw["dtcs"].items():
                number = int(key, 16)
                if number not in self.records:
                    raise NvmError(f"unknown DTC {key}")
                record = DtcRecord(**fields)
                if not isinstance(record.status, int) or not 0 <= record.status <= 0xFF:
                    raise NvmError(f"DTC {key}: status {record.status!r}")
                loaded[number] = record
            calibration = raw.get("calibration", {})
            if not isinstance(calibration, dict) or not all(
                isinstance(k, str) and isinstance(v, (int, float)) and not isinstance(v, bool)
                for k, v in calibration.items()
            ):
                raise NvmError("calibration values are not key → number")
        except (OSError, ValueError, TypeError, KeyError, AttributeError) as exc:
            self.problem = f"{self.path}: unreadable DTC memory ({exc}); reset to empty"
            self.save()
            return
        self.records.update(loaded)
        self.calibration = dict(calibration)
