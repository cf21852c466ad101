"""The whole gearbox's layout as the bus contract names it: its gears, rails and input shafts, the DBC's gear
and clutch codes, the rails' signal names, and the reading a rail's position sensor sends when it is invalid.

The one place both sides take it from: the gearbox plant (``plant.gearbox``) and the TCU
(``ecu.gearbox``) describe the same transmission, as a supplier's TCU and gearbox share one interface
specification. A rail is written "gear at −travel / gear at +travel" (``2/4``: 4th at +travel, as the
paper's synchroniser has its target gear).
"""

from __future__ import annotations

#: every gear, and the forward ones in order
GEARS = ("1", "2", "3", "4", "5", "6", "7", "R")
FORWARD = ("1", "2", "3", "4", "5", "6", "7")
#: rail → (gear at −travel, gear at +travel)
RAILS = {"1/3": ("1", "3"), "5/7": ("5", "7"), "2/4": ("2", "4"), "6/R": ("6", "R")}
#: input shaft → its rails: the odd shaft carries 1st, 3rd, 5th, 7th, the even one 2nd, 4th, 6th, R
SHAFTS = {"odd": ("1/3", "5/7"), "even": ("2/4", "6/R")}
SHAFT_OF_RAIL = {rail: shaft for shaft, rails in SHAFTS.items() for rail in rails}
RAIL_OF_GEAR = {gear: rail for rail, pair in RAILS.items() for gear in pair}
SHAFT_OF_GEAR = {gear: SHAFT_OF_RAIL[rail] for gear, rail in RAIL_OF_GEAR.items()}
PLUS_GEAR = {rail: pair[1] for rail, pair in RAILS.items()}

#: the DBC's gear codes (DrivingGear, GearRequest, TargetGear, OddGear, EvenGear): 0 none, 8 reverse
GEAR_OF_CODE: dict[int, str | None] = {0: None, **{k: str(k) for k in range(1, 8)}, 8: "R"}
CODE_OF_GEAR = {gear: code for code, gear in GEAR_OF_CODE.items() if gear is not None}
#: VEH_GearboxDrive.ClosedClutch: the shaft whose clutch is closed (0: both open)
SHAFT_OF_CLUTCH: dict[int, str | None] = {0: None, 1: "odd", 2: "even"}
CLUTCH_OF_SHAFT = {shaft: code for code, shaft in SHAFT_OF_CLUTCH.items() if shaft is not None}

#: rail → (signal stem, the gear at −travel, the gear at +travel)
RAIL_SIGNALS = {rail: (f"Rail{rail.replace('/', '')}", minus, plus) for rail, (minus, plus) in RAILS.items()}
STEMS = {rail: stem for rail, (stem, _, _) in RAIL_SIGNALS.items()}
#: GBX_RailPositions: the rail's travel, mm, + towards its +travel gear
POSITION_SIGNAL = {rail: f"{stem}Position" for rail, stem in STEMS.items()}
#: TCU_RailCmd: the solenoid towards the −travel gear, towards the +travel gear
COMMAND_SIGNALS = {
    rail: (f"{stem}Gear{minus}", f"{stem}Gear{plus}") for rail, (stem, minus, plus) in RAIL_SIGNALS.items()
}
#: TCU_GearboxStatus: the rail's controller state
STATE_SIGNAL = {rail: f"{stem}State" for rail, stem in STEMS.items()}
#: GBX_RailPositions: a position sensor's own "invalid", the signal's raw minimum (−2048 × 0.005 mm)
INVALID_POSITION_MM = -10.24
