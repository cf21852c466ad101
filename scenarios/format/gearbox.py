"""The whole gearbox's part of a scenario file: the ``[gearbox]`` section (the drive) and the
``[expect]`` fields of a gearbox run. :mod:`scenarios.format.scenario` reads the file; the format is
documented there.

::

    [gearbox]
    start_gear = "3"          # the gear driving at the start (1 … 7), its clutch closed
    start_rpm = 1200          # output shaft, rpm
    preselected = ["4"]       # a gear already engaged on the idle shaft (at most one)
    strategies = { "2/4" = "sleeve-override" }   # a rail's strategy (the others: [ecu] strategy)
    [[gearbox.step]]          # from at_ms on (the first at 0): the output speed's rate, the pedal, a request
    at_ms = 0
    rate_rpm_s = 0            # rpm/s (negative: slowing down)
    pedal = 0.3               # 0 … 1 (≥ the schedule's kick-down pedal: a kick-down)
    request = "2"             # optional: a driver's gear to pre-select (else the shift schedule decides)
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from dctsim.dbc import Codec
from dctsim.dbc.layout import CODE_OF_GEAR, FORWARD, RAILS, SHAFT_OF_GEAR, SHAFTS, STATE_SIGNAL
from dctsim.ecu.strategies import STRATEGIES
from dctsim.scenarios.format.checks import fail, known, listed, one_of, section, take, within
from dctsim.scenarios.format.spec import Drive, DriveStep

#: the longest drive a scenario runs, and the fastest output shaft it starts from
MAX_DRIVE_MS = 600_000.0
MAX_OUTPUT_RPM = 8000.0
GEARBOX_FIELDS = {"start_gear", "start_rpm", "preselected", "strategies", "step"}
STEP_FIELDS = {"at_ms", "rate_rpm_s", "pedal", "request"}
#: the [expect] fields only a gearbox run has
GEARBOX_EXPECT_FIELDS = {"shifts", "engaged_by_ms", "final_gears", "faults", "rail_state", "engagement_ms"}


def _gear(options: tuple[str, ...]):
    return lambda v: None if v in options else f"{v!r} is not a gear here (one of {', '.join(options)})"


def parse_drive(doc: dict, path: Path, max_ms: float) -> Drive:
    """The ``[gearbox]`` section of ``doc`` (its steps within ``max_ms``)."""
    body = section(doc, "gearbox", path)
    known(body, GEARBOX_FIELDS, path, "gearbox")
    for key in ("start_gear", "start_rpm", "step"):
        if key not in body:
            fail(path, f"gearbox.{key}", "missing")
    start = take(body, "start_gear", str, path, "gearbox", check=_gear(FORWARD))
    start_rpm = take(body, "start_rpm", float, path, "gearbox", check=within(0.0, MAX_OUTPUT_RPM))
    idle_gears = tuple(g for g in CODE_OF_GEAR if SHAFT_OF_GEAR[g] != SHAFT_OF_GEAR[start])
    preselected = take(body, "preselected", list, path, "gearbox", [])
    if len(preselected) > 1:
        fail(path, "gearbox.preselected", f"{preselected}: at most one gear (the idle shaft carries one)")
    for gear in preselected:
        take({"preselected": gear}, "preselected", str, path, "gearbox", check=_gear(idle_gears))
    strategies = take(body, "strategies", dict, path, "gearbox", {})
    for rail in strategies:
        _rail(path, "gearbox.strategies", rail)
        take(strategies, rail, str, path, "gearbox.strategies", check=one_of(STRATEGIES))
    steps_doc = take(body, "step", list, path, "gearbox")
    if not steps_doc:
        fail(path, "gearbox.step", "no [[gearbox.step]]: the first says what happens from at_ms = 0")
    steps: list[DriveStep] = []
    for k, item in enumerate(steps_doc):
        where = f"gearbox.step[{k}]"
        if not isinstance(item, dict):
            fail(path, where, "expected a [[gearbox.step]] table")
        known(item, STEP_FIELDS, path, where)
        for key in ("at_ms", "rate_rpm_s", "pedal"):
            if key not in item:
                fail(path, f"{where}.{key}", "missing")
        at_ms = take(item, "at_ms", float, path, where, check=within(0.0, max_ms))
        if k == 0 and at_ms != 0.0:
            fail(path, f"{where}.at_ms", f"{at_ms:g}: the first step starts at 0")
        if steps and at_ms / 1000 <= steps[-1].at_s:
            fail(path, f"{where}.at_ms", f"{at_ms:g}: after the step before ({steps[-1].at_s * 1e3:g} ms)")
        steps.append(
            DriveStep(
                at_ms / 1000,
                take(item, "rate_rpm_s", float, path, where, check=within(-1e5, 1e5)),
                take(item, "pedal", float, path, where, check=within(0.0, 1.0)),
                take(item, "request", str, path, where, check=_gear(tuple(CODE_OF_GEAR))),
            )
        )
    return Drive(start, start_rpm, tuple(steps), tuple(preselected), dict(strategies))


def _rail(path: Path, where: str, rail: str) -> None:
    if rail not in RAILS:
        fail(path, f"{where}.{rail}", f"no rail {rail!r} (the rails are {', '.join(RAILS)})")


def parse_gearbox_expect(raw: dict, path: Path, codec: Codec) -> dict[str, Any]:
    """The gearbox fields of an ``[expect]`` table, checked (the names as :class:`~.spec.Expect` has them)."""
    out: dict[str, Any] = {}
    gears = tuple(CODE_OF_GEAR)
    if "shifts" in raw:
        out["shifts"] = listed(raw, "shifts", _gear(FORWARD), path)
    if "engaged_by_ms" in raw:
        table = take(raw, "engaged_by_ms", dict, path, "expect")
        for gear in table:
            problem = _gear(gears)(gear)
            if problem:
                fail(path, f"expect.engaged_by_ms.{gear}", problem)
            take(table, gear, float, path, "expect.engaged_by_ms", check=within(0.0, MAX_DRIVE_MS))
        out["engaged_by_ms"] = {g: float(v) for g, v in table.items()}
    if "final_gears" in raw:
        table = take(raw, "final_gears", dict, path, "expect")
        for shaft in table:
            if shaft not in SHAFTS:
                fail(path, f"expect.final_gears.{shaft}", f"no shaft {shaft!r} (odd, even)")
            options = (*(g for g in gears if SHAFT_OF_GEAR[g] == shaft), "none")
            take(table, shaft, str, path, "expect.final_gears", check=_gear(options))
        out["final_gears"] = dict(table)
    if "faults" in raw:
        names = tuple(v for k, v in codec.choices("TCU_GearboxStatus", "Fault").items() if k)
        out["faults"] = listed(raw, "faults", one_of(names), path)
    if "rail_state" in raw:
        table = take(raw, "rail_state", dict, path, "expect")
        for rail in table:
            _rail(path, "expect.rail_state", rail)
            states = tuple(codec.choices("TCU_GearboxStatus", STATE_SIGNAL[rail]).values())
            take(table, rail, str, path, "expect.rail_state", check=one_of(states))
        out["rail_state"] = dict(table)
    if "engagement_ms" in raw:
        table = take(raw, "engagement_ms", dict, path, "expect")
        bounds = {}
        for rail, value in table.items():
            _rail(path, "expect.engagement_ms", rail)
            ok = (
                isinstance(value, list)
                and len(value) == 2
                and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)
                and 0 <= value[0] <= value[1]
            )
            if not ok:
                fail(
                    path,
                    f"expect.engagement_ms.{rail}",
                    f"expected [low, high] ms, 0 ≤ low ≤ high, got {value!r}",
                )
            bounds[rail] = (float(value[0]), float(value[1]))
        out["engagement_ms"] = bounds
    return out


def check_drive(drive: Drive) -> None:
    """A drive made in code (a rig's), checked as a file's would be; :class:`ScenarioError` naming the
    field."""
    where = Path("Drive")
    _check = {
        "start_gear": _gear(FORWARD)(drive.start_gear),
        "start_rpm": within(0.0, MAX_OUTPUT_RPM)(drive.start_rpm),
    }
    for key, problem in _check.items():
        if problem:
            fail(where, key, problem)
    idle = tuple(g for g in CODE_OF_GEAR if SHAFT_OF_GEAR[g] != SHAFT_OF_GEAR[drive.start_gear])
    if len(drive.preselected) > 1:
        fail(
            where, "preselected", f"{list(drive.preselected)}: at most one gear (the idle shaft carries one)"
        )
    for gear in drive.preselected:
        problem = _gear(idle)(gear)
        if problem:
            fail(where, "preselected", problem)
    for rail, name in drive.strategies.items():
        if rail not in RAILS:
            fail(where, "strategies", f"no rail {rail!r} (the rails are {', '.join(RAILS)})")
        problem = one_of(STRATEGIES)(name)
        if problem:
            fail(where, f"strategies.{rail}", problem)
