"""The gearbox node's state after a tick as a fixed-size record — what ``rig.plant`` reads, in process as
it is, over the bus through the node's control pipe (:mod:`scenarios.process.control`) — for either
configuration."""

from __future__ import annotations

import math
import struct
from typing import Any

from dctsim.dbc.layout import CODE_OF_GEAR, GEAR_OF_CODE, RAILS
from dctsim.plant import state as st
from dctsim.plant.model import RPM
from dctsim.plant.state import PHASE_NAMES

#: the single synchroniser: time s, sleeve travel mm (as its sensor reads it), sleeve speed mm/s, cylinder
#: pressures bar (1, 2), cone slip rad/s, the time the current engagement engaged s (NaN: not yet), phase
#: code, engaged — the fields of :class:`~scenarios.rig.records.PlantState`
SINGLE = struct.Struct("<7dB?")
#: the whole gearbox: time s, each rail's travel mm, the gear engaged on the odd and the even shaft (codes),
#: the odd and even input shafts' and the output shaft's speeds rpm — the fields of
#: :class:`~scenarios.rig.records.GearboxState`
GEARBOX = struct.Struct("<5d2B3d")
RECORDS = {"single": SINGLE, "gearbox": GEARBOX}


def configuration_of(node: Any) -> str:
    """The configuration of a gearbox node (the whole gearbox's has a ``box``)."""
    return "gearbox" if hasattr(node, "box") else "single"


def snapshot(node: Any) -> bytes:
    """The state of gearbox node ``node`` now as its configuration's record."""
    if configuration_of(node) == "gearbox":
        box = node.box
        engaged = box.engaged_gears()
        return GEARBOX.pack(
            box.time,
            *(box.position_mm(rail) for rail in RAILS),
            CODE_OF_GEAR.get(engaged["odd"] or "", 0),
            CODE_OF_GEAR.get(engaged["even"] or "", 0),
            box.shaft_speed("odd") * RPM,
            box.shaft_speed("even") * RPM,
            box.output_speed * RPM,
        )
    plant = node.plant
    s = plant.sensors()
    return SINGLE.pack(
        plant.time,
        float(s.sleeve_position_mm),
        float(plant.S[st.VELOCITY] * 1e3),
        float(s.cylinder1_bar),
        float(s.cylinder2_bar),
        float(plant.S[st.SLIP]),
        float(plant.E[st.EV_ENGAGED]),
        PHASE_NAMES.index(plant.phase),
        bool(plant.engaged),
    )


def read_snapshot(record: bytes, configuration: str = "single") -> dict[str, Any]:
    """A record as the fields of the configuration's state record."""
    if configuration == "gearbox":
        t, *rest = GEARBOX.unpack(record)
        positions, (odd, even), (odd_rpm, even_rpm, output_rpm) = rest[:4], rest[4:6], rest[6:]
        return {
            "time_s": t,
            "rails_mm": dict(zip(RAILS, positions, strict=True)),
            "engaged": {"odd": GEAR_OF_CODE.get(odd), "even": GEAR_OF_CODE.get(even)},
            "shaft_rpm": {"odd": odd_rpm, "even": even_rpm},
            "output_rpm": output_rpm,
        }
    t, sleeve, speed, p1, p2, slip, engaged_at, phase, engaged = SINGLE.unpack(record)
    return {
        "time_s": t,
        "sleeve_mm": sleeve,
        "sleeve_speed_mm_s": speed,
        "cylinder1_bar": p1,
        "cylinder2_bar": p2,
        "slip_rad_s": slip,
        "engaged_at_s": None if math.isnan(engaged_at) else engaged_at,
        "phase": PHASE_NAMES[phase],
        "engaged": engaged,
    }


def snapshot_values(node: Any) -> dict[str, Any]:
    """The node's state now, exactly as a rig over the bus reads it from the record."""
    return read_snapshot(snapshot(node), configuration_of(node))
