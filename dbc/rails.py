"""The whole gearbox's rails as the DBC names their signals: ``TCU_RailCmd`` (a solenoid towards each of a
rail's gears), ``GBX_RailPositions`` (its travel, mm, + towards its second gear) and ``TCU_GearboxStatus``
(its synchroniser controller's state). Keyed by the rail's name, its gears in the order of the names."""

#: rail → (signal stem, the gear at −travel, the gear at +travel)
RAIL_SIGNALS = {
    "1/3": ("Rail13", "1", "3"),
    "5/7": ("Rail57", "5", "7"),
    "2/4": ("Rail24", "2", "4"),
    "6/R": ("Rail6R", "6", "R"),
}
STEMS = {rail: stem for rail, (stem, _, _) in RAIL_SIGNALS.items()}
#: GBX_RailPositions: the rail's travel
POSITION_SIGNAL = {rail: f"{stem}Position" for rail, stem in STEMS.items()}
#: TCU_RailCmd: the solenoid towards the −travel gear, towards the +travel gear
COMMAND_SIGNALS = {
    rail: (f"{stem}Gear{minus}", f"{stem}Gear{plus}") for rail, (stem, minus, plus) in RAIL_SIGNALS.items()
}
#: TCU_GearboxStatus: the rail's controller state
STATE_SIGNAL = {rail: f"{stem}State" for rail, stem in STEMS.items()}
