"""The results of a whole-gearbox run, from its node summaries: each rail's engagements (the TCU's request
and verdict, the plant's phases of that gear), the clutch swaps, the faults — and the checks of its
``[expect]``. The same records in batch, lockstep and real time."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from dctsim.dbc.layout import RAIL_OF_GEAR
from dctsim.ecu.controller import RequestRecord
from dctsim.ecu.gearbox.node import GearboxTcuSummary
from dctsim.ecu.monitors import FaultLogEntry
from dctsim.plant.gearbox.node import GearboxPlantSummary
from dctsim.scenarios.format.spec import Drive, Expect, Fault
from dctsim.scenarios.nodes.vehicle import DriveVehicleSummary, Shift
from dctsim.scenarios.results.checks import Check, dtc_checks, fault_checks, vent_check

PHASES = ("cone_contact", "synchronised", "unblocked", "hub_contact", "interlocked", "engaged")


@dataclass
class RailEngagement:
    """One engage request of a rail: its gear, when it was asked (ms of the TCU's clock), how the TCU ended
    it (state and fault by their DBC names; ``Superseded`` when another request came first), the TCU's own
    engagement time (ms), and the plant's phase event times of that gear, ms after the request (``None``:
    not reached; all ``None`` for a gear engaged at the start)."""

    rail: str
    gear: str | None
    requested_ms: float
    state: str
    fault: str
    engagement_time_ms: float | None
    phases: dict[str, float | None] = field(default_factory=dict)
    overrides: int = 0
    #: the cone's slip when the sleeve reached the hub chamfers, rad/s (the plant's, None: not reached)
    slip_at_hub_contact_rad_s: float | None = None

    @property
    def engaged(self) -> bool:
        return self.state == "Engaged"

    def to_json(self) -> dict[str, Any]:
        return {
            "rail": self.rail,
            "gear": self.gear,
            "requested_ms": self.requested_ms,
            "state": self.state,
            "fault": self.fault,
            "engaged": self.engaged,
            "engagement_time_ms": self.engagement_time_ms,
            "phases": self.phases,
            "overrides": self.overrides,
            "slip_at_hub_contact_rad_s": self.slip_at_hub_contact_rad_s,
        }


def _ms(value: float | None) -> float | None:
    return None if value is None else round(value * 1e3, 4)


def rail_engagements(
    gbx: GearboxPlantSummary | None, tcu: GearboxTcuSummary | None, tcu_to_plant_s: float = 0.0
) -> dict[str, list[RailEngagement]]:
    """Each rail's engage requests, matched with the first plant episode of the request's gear that starts
    (cone contact) after it and before the rail's next request; ``tcu_to_plant_s`` maps the TCU's clock onto
    the plant's (0 in batch and lockstep)."""
    out: dict[str, list[RailEngagement]] = {}
    if tcu is None:
        return out
    plant: dict[str, Any] = dict(gbx or {})
    for rail, body in tcu.get("rails", {}).items():
        records: list[RequestRecord] = body["requests"]
        episodes: dict[str, list] = plant.get("rails", {}).get(rail, {}).get("episodes", {})
        rows = []
        for k, rec in enumerate(records):
            if rec["request"] != "engage":
                continue
            start = rec["requested_s"] + tcu_to_plant_s
            later = [r["requested_s"] + tcu_to_plant_s for r in records[k + 1 :]]
            end = min(later, default=math.inf)
            gear = rec.get("gear")
            found = [
                e
                for e in episodes.get(gear or "", [])
                if e["cone_contact"] is not None and start - 1e-9 <= e["cone_contact"] < end
            ]
            phases = {
                p: _ms(found[0][p] - start) if found and found[0][p] is not None else None for p in PHASES
            }
            completed = "completed_s" in rec  # else still running when the run ended: the rail's state then
            time = rec.get("engagement_time_s")
            rows.append(
                RailEngagement(
                    rail,
                    gear,
                    round(rec["requested_s"] * 1e3, 4),
                    rec.get("state", "") if completed else body["state"],
                    rec.get("fault", "None") if completed else body["fault"],
                    _ms(time) if time else None,
                    phases,
                    rec.get("overrides") or 0,
                    found[0].get("slip_at_hub_contact_rad_s") if found else None,
                )
            )
        out[rail] = rows
    return out


def faults_logged(tcu: GearboxTcuSummary | None) -> list[FaultLogEntry]:
    return list((tcu or {}).get("fault_log", []))


def shifts_made(veh: DriveVehicleSummary | None) -> list[Shift]:
    return list((veh or {}).get("shifts", []))


def gearbox_checks(
    expect: Expect | None,
    faults: tuple[Fault, ...],
    drive: Drive | None,
    gbx: GearboxPlantSummary | None,
    tcu: GearboxTcuSummary | None,
    veh: DriveVehicleSummary | None,
    start_s: float,
    offsets: Mapping[str, float],
) -> list[Check]:
    """The ``[expect]`` of a gearbox scenario against its node summaries; ``start_s``: when the first fault
    started (the reference of the detection and venting times), on the TCU's clock; ``offsets``: node →
    its clock start minus the TCU's (real time)."""
    if expect is None:
        return []
    checks: list[Check] = []
    log = faults_logged(tcu)
    plant: dict[str, Any] = dict(gbx or {})
    ecu: dict[str, Any] = dict(tcu or {})
    checks += fault_checks(expect, log, start_s)
    if expect.vented_within_ms is not None:
        checks.append(vent_check(expect, gbx, start_s, offsets.get("GBX", 0.0), "every rail's cylinders"))
    if expect.shifts is not None:
        got = [s["gear"] for s in shifts_made(veh)]
        checks.append(
            Check(
                f"shifts {' → '.join(expect.shifts) or 'none'}",
                got == list(expect.shifts),
                f"shifted {' → '.join(got) or 'never'}",
            )
        )
    for gear, by_ms in (expect.engaged_by_ms or {}).items():
        at = _engaged_at(gear, gbx, drive)
        at_ms = None if at is None else (at + offsets.get("GBX", 0.0)) * 1e3
        checks.append(
            Check(
                f"gear {gear} engaged by {by_ms:g} ms",
                at_ms is not None and at_ms <= by_ms + 1e-6,
                "never engaged" if at_ms is None else f"engaged at {at_ms:.1f} ms",
            )
        )
    for shaft, gear in (expect.final_gears or {}).items():
        engaged = plant.get("engaged", {}).get(shaft) or "none"
        checks.append(
            Check(f"{gear} engaged on the {shaft} shaft at the end", engaged == gear, f"{engaged} engaged")
        )
    if expect.faults is not None:
        seen = list(dict.fromkeys(e["fault"] for e in log))
        logged = ", ".join(f"{e['fault']} ({e.get('where')}) at {e['t'] * 1e3:.0f} ms" for e in log)
        checks.append(
            Check(
                f"faults logged: {', '.join(expect.faults) or 'none'}",
                sorted(seen) == sorted(expect.faults),
                f"logged {logged or 'none'}",
            )
        )
    rails: dict[str, Any] = ecu.get("rails", {})
    for rail, state in (expect.rail_state or {}).items():
        ended = rails.get(rail, {}).get("state")
        checks.append(Check(f"rail {rail} ends in {state}", ended == state, f"ends in {ended}"))
    for rail, (low, high) in (expect.engagement_ms or {}).items():
        times = [
            r["engagement_time_s"] * 1e3
            for r in rails.get(rail, {}).get("requests", [])
            if r["request"] == "engage" and r.get("state") == "Engaged" and r.get("engagement_time_s")
        ]
        ok = bool(times) and all(low - 1e-6 <= t <= high + 1e-6 for t in times)
        detail = ", ".join(f"{t:.1f} ms" for t in times) or "no engagement"
        checks.append(Check(f"rail {rail} engages within {low:g}–{high:g} ms", ok, detail))
    checks += dtc_checks(expect, tcu)
    return checks


def _engaged_at(gear: str, gbx: GearboxPlantSummary | None, drive: Drive | None) -> float | None:
    """When ``gear`` was first engaged (its plant's interlock event, s), 0 if it was at the start."""
    if drive is not None and gear in drive.engaged:
        return 0.0
    plant: dict[str, Any] = dict(gbx or {})
    episodes = plant.get("rails", {}).get(RAIL_OF_GEAR[gear], {}).get("episodes", {}).get(gear, [])
    times = [e["engaged"] for e in episodes if e.get("engaged") is not None]
    return min(times) if times else None
