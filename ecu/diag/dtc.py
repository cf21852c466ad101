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
import math
import os
import stat
import time
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

from dctsim.ground.errors import NvmError, NvmPathError
from dctsim.ground.files import write_atomic
from dctsim.ground.inputs import MAX_INPUT_BYTES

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
#: a snapshot holds a few plant values; a loaded one with more, or a value beyond this, is not one
MAX_SNAPSHOT_VALUES = 32
MAX_SNAPSHOT_MAGNITUDE = 1e9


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
    DtcDefinition(
        "P1728", "SleevePositionStuck", "sleeve position not following the cylinders (sensor stuck)"
    ),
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
    DtcDefinition("P1727", "PreselectSlipTooHigh", "a gear asked for above its synchronisation slip limit"),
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
        try:
            check_nvm_path(self.path)  # it became a link, a device, a folder: not written onto
        except NvmPathError as exc:
            self.problem = f"{exc}; not written"
            return False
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
        """Read the NVM file: every field checked (a DTC it does not know, a status beyond a byte, an
        occurrence count beyond 255, a snapshot of strings or NaN, deep nesting). A file that fails is
        reported, kept aside beside it (``NAME.unreadable-TIME``) and the memory starts empty."""
        assert self.path is not None
        data = read_nvm(self.path)
        if data is None:
            return
        try:
            raw: Any = json.loads(data)  # not UTF-8: a UnicodeDecodeError, a ValueError
            if not isinstance(raw, dict) or raw.get("version") not in NVM_READABLE:
                raise NvmError(f"not a version-{NVM_VERSION} DTC memory")
            dtcs = raw.get("dtcs")
            if not isinstance(dtcs, dict):
                raise NvmError("no DTC records")
            loaded = {}
            for key, given in dtcs.items():
                number = int(key, 16) if isinstance(key, str) and len(key) == 6 else -1
                if number not in self.records:
                    raise NvmError(f"unknown DTC {key!r:.20}")
                loaded[number] = _record(given, key)
            calibration = raw.get("calibration", {})
            if not isinstance(calibration, dict) or not all(
                isinstance(k, str) and len(k) <= 64 and _finite_number(v) for k, v in calibration.items()
            ):
                raise NvmError("calibration values are not key → finite number")
        except (ValueError, TypeError, RecursionError) as exc:  # NvmError is a ValueError
            self.problem = f"{self.path}: unreadable DTC memory ({str(exc)[:200]}); {self._set_aside()}"
            self.save()
            return
        self.records.update(loaded)
        self.calibration = dict(calibration)

    def _set_aside(self) -> str:
        """Move the unreadable file aside (kept for a look, never overwritten); what became of it."""
        assert self.path is not None
        aside = self.path.with_name(f"{self.path.name}.unreadable-{time.strftime('%Y%m%dT%H%M%S')}")
        try:
            os.rename(self.path, aside)
        except OSError as exc:
            return f"it could not be kept aside ({exc.strerror or exc}), reset to empty"
        return f"kept as {aside.name}, reset to empty"


def _finite_number(value: Any) -> bool:
    return (
        isinstance(value, (int, float))
        and not isinstance(value, bool)
        and math.isfinite(value)
        and abs(value) <= MAX_SNAPSHOT_MAGNITUDE
    )


def _whole(value: Any, what: str, low: int, high: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
        raise NvmError(f"{what} {value!r:.40} is not a whole number in [{low}, {high}]")
    return value


def _snapshot(value: Any, what: str) -> dict[str, float] | None:
    if value is None:
        return None
    if not isinstance(value, dict) or len(value) > MAX_SNAPSHOT_VALUES:
        raise NvmError(f"{what} is not a snapshot of at most {MAX_SNAPSHOT_VALUES} values")
    for k, v in value.items():
        if not isinstance(k, str) or len(k) > 64 or not _finite_number(v):
            raise NvmError(f"{what}: {k!r:.40} = {v!r:.40} is no plant value")
    return {k: float(v) for k, v in value.items()}


_RECORD_FIELDS = {f.name for f in fields(DtcRecord)}


def _record(given: Any, key: str) -> DtcRecord:
    """One DTC's record from the NVM file, each field checked for its type and range."""
    if not isinstance(given, dict) or set(given) - _RECORD_FIELDS:
        raise NvmError(f"DTC {key}: not a record of {', '.join(sorted(_RECORD_FIELDS))}")
    passed = given.get("passed_this_cycle", False)
    if not isinstance(passed, bool):
        raise NvmError(f"DTC {key}: passed_this_cycle {passed!r:.20}")
    return DtcRecord(
        status=_whole(given.get("status", CLEARED_STATUS), f"DTC {key}: status", 0, 0xFF),
        occurrences=_whole(given.get("occurrences", 0), f"DTC {key}: occurrences", 0, 255),
        aging=_whole(given.get("aging", 0), f"DTC {key}: aging", 0, AGING_CYCLES),
        failed_cycles=_whole(given.get("failed_cycles", 0), f"DTC {key}: failed_cycles", 0, 2**31),
        first=_snapshot(given.get("first"), f"DTC {key}: first snapshot"),
        latest=_snapshot(given.get("latest"), f"DTC {key}: latest snapshot"),
        passed_this_cycle=passed,
    )


def check_nvm_path(path: Path) -> None:
    """Raise NvmPathError unless ``path`` is a regular file of an NVM's size, or nothing yet: never a link
    (the memory is written by renaming a new file onto it), a device, a FIFO or a folder."""
    try:
        info = os.lstat(path)
    except (FileNotFoundError, NotADirectoryError):
        return  # nothing there yet (a folder that cannot be made is said when the memory is written)
    except OSError as exc:
        raise NvmPathError(f"{path}: cannot use as the NVM file: {exc.strerror or exc}") from None
    if stat.S_ISLNK(info.st_mode):
        raise NvmPathError(f"{path}: a symbolic link; give the NVM file itself")
    if not stat.S_ISREG(info.st_mode):
        raise NvmPathError(f"{path}: not a regular file; the NVM file must be one (or not exist yet)")
    if info.st_size > MAX_INPUT_BYTES:
        raise NvmPathError(f"{path}: {info.st_size} bytes, more than an NVM file can be ({MAX_INPUT_BYTES})")


def read_nvm(path: Path) -> bytes | None:
    """The NVM file's text (None: no file yet), read without following a link or blocking on a FIFO that
    replaced it since it was checked; NvmPathError for what is no NVM file."""
    check_nvm_path(path)
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK)
    except (FileNotFoundError, NotADirectoryError):
        return None
    except OSError as exc:
        raise NvmPathError(f"{path}: cannot read the NVM file: {exc.strerror or exc}") from None
    with os.fdopen(fd, "rb") as fh:
        if not stat.S_ISREG(os.fstat(fh.fileno()).st_mode):
            raise NvmPathError(f"{path}: not a regular file; the NVM file must be one (or not exist yet)")
        data = fh.read(MAX_INPUT_BYTES + 1)
    if len(data) > MAX_INPUT_BYTES:
        raise NvmPathError(f"{path}: more than an NVM file can be ({MAX_INPUT_BYTES} bytes)")
    return data
