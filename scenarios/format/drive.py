"""Drive sequences of the whole gearbox: what the vehicle does, in a file.

A drive-sequence file (TOML; the shipped ones are ``scenarios/files/drive/*.toml``)::

    description = "1st to 7th, gentle throttle"   # optional
    [drive]
    start_gear = "1"         # the gear driving at the start (1 … 7)
    start_rpm = 400          # output shaft, rpm
    duration_ms = 4000
    preselected = []         # gears already engaged on the idle shaft at the start (at most one)

    [[drive.step]]           # from at_ms on (the first at 0): the output speed's rate, the pedal, a request
    at_ms = 0
    rate_rpm_s = 1500        # rpm/s (negative: slowing down)
    pedal = 0.3              # 0 … 1 (≥ 0.95: a kick-down)
    request = "2"            # optional: a driver's gear to pre-select (else the shift schedule decides)

The name is the file's stem. Every field is checked; a bad one is a one-line error naming the file and the
field. Speeds in rpm, times in the file in ms, in :class:`DriveSequence` in s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

from dctsim.ecu.preselect import CODE_OF_GEAR, FORWARD, SHAFT_OF_GEAR
from dctsim.ground.errors import ScenarioError
from dctsim.ground.inputs import read_toml
from dctsim.scenarios.format.sections import fail, known, name_of_file, section, take

#: the shipped drive sequences' files
DRIVE_FILES = Path(__file__).resolve().parents[1] / "files" / "drive"
MAX_DURATION_MS = 600_000.0
MAX_OUTPUT_RPM = 8000.0


@dataclass(frozen=True)
class DriveStep:
    """From ``at_s`` on: the output speed's rate of change (rpm/s), the pedal (0 … 1), a driver's request."""

    at_s: float
    rate_rpm_s: float
    pedal: float
    request: str | None = None


@dataclass
class DriveSequence:
    name: str
    start_gear: str
    start_rpm: float
    steps: tuple[DriveStep, ...]
    duration_s: float
    preselected: tuple[str, ...] = field(default=())  # gears engaged on the idle shaft at the start
    path: Path | None = None  # the file it was read from
    description: str = ""


def _gear(options: tuple[str, ...]):
    return lambda v: None if v in options else f"{v!r} is not a gear here (one of {', '.join(options)})"


def _within(low: float, high: float):
    def check(v: float) -> str | None:
        return None if math.isfinite(v) and low <= v <= high else f"{v!r} is not within {low:g} … {high:g}"

    return check


def load_drive(path: str | Path) -> DriveSequence:
    """Read and check a drive-sequence file (the format is the module's)."""
    path = Path(path)
    doc = read_toml(path, ScenarioError, "drive sequence")
    known(doc, {"description", "drive"}, path, "")
    description = take(doc, "description", str, path, "", "")
    drive = section(doc, "drive", path)
    if not drive:
        fail(path, "drive", "missing: a [drive] with start_gear, start_rpm, duration_ms and [[drive.step]]")
    known(drive, {"start_gear", "start_rpm", "duration_ms", "preselected", "step"}, path, "drive")
    for key in ("start_gear", "start_rpm", "duration_ms", "step"):
        if key not in drive:
            fail(path, f"drive.{key}", "missing")
    start = take(drive, "start_gear", str, path, "drive", check=_gear(FORWARD))
    start_rpm = take(drive, "start_rpm", float, path, "drive", check=_within(0.0, MAX_OUTPUT_RPM))
    duration_ms = take(drive, "duration_ms", float, path, "drive", check=_within(1.0, MAX_DURATION_MS))
    idle_gears = tuple(g for g in CODE_OF_GEAR if SHAFT_OF_GEAR[g] != SHAFT_OF_GEAR[start])
    preselected = take(drive, "preselected", list, path, "drive", [])
    if len(preselected) > 1:
        fail(path, "drive.preselected", f"{preselected}: at most one gear (the idle shaft carries one)")
    for gear in preselected:
        take({"preselected": gear}, "preselected", str, path, "drive", check=_gear(idle_gears))
    steps_doc = take(drive, "step", list, path, "drive")
    if not steps_doc:
        fail(path, "drive.step", "no [[drive.step]]: the first says what happens from at_ms = 0")
    steps: list[DriveStep] = []
    for k, body in enumerate(steps_doc):
        where = f"drive.step[{k}]"
        if not isinstance(body, dict):
            fail(path, where, "expected a [[drive.step]] table")
        known(body, {"at_ms", "rate_rpm_s", "pedal", "request"}, path, where)
        for key in ("at_ms", "rate_rpm_s", "pedal"):
            if key not in body:
                fail(path, f"{where}.{key}", "missing")
        at_ms = take(body, "at_ms", float, path, where, check=_within(0.0, duration_ms))
        if k == 0 and at_ms != 0.0:
            fail(path, f"{where}.at_ms", f"{at_ms:g}: the first step starts at 0")
        if steps and at_ms / 1000 <= steps[-1].at_s:
            fail(path, f"{where}.at_ms", f"{at_ms:g}: after the step before ({steps[-1].at_s * 1e3:g} ms)")
        steps.append(
            DriveStep(
                at_ms / 1000,
                take(body, "rate_rpm_s", float, path, where, check=_within(-1e5, 1e5)),
                take(body, "pedal", float, path, where, check=_within(0.0, 1.0)),
                take(body, "request", str, path, where, check=_gear(tuple(CODE_OF_GEAR))),
            )
        )
    return DriveSequence(
        name_of_file(path),
        start,
        start_rpm,
        tuple(steps),
        duration_ms / 1000,
        tuple(preselected),
        path,
        description,
    )


def shipped_drives() -> dict[str, DriveSequence]:
    """The shipped drive sequences, by name."""
    return {p.stem: load_drive(p) for p in sorted(DRIVE_FILES.glob("*.toml"))}
