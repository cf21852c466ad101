"""The simulated gearbox: a DCT synchroniser with its on/off solenoids and opposed cylinders (the shared
model, ``physics/`` its equations), the paper's single synchroniser as a bus node (``single/``) and the
whole 7-speed gearbox of four double-sided synchronisers (``gearbox/``).

Physics after Walker, Zhang et al., "Engagement and control of synchroniser mechanisms in dual
clutch transmissions" (the seed paper), with the corrections of ``shared/reference/model-notes.md``.
Pure and stepped with explicit time: no wall-clock reads, no I/O.
"""

from dctsim.ground.errors import ParamError, PlantDiverged
from dctsim.plant.model import SHIFTS, Plant, Sensors, initial_speeds
from dctsim.plant.params import CLUTCH_FILES, PlantParams, load_params

__all__ = [
    "CLUTCH_FILES",
    "SHIFTS",
    "ParamError",
    "Plant",
    "PlantDiverged",
    "PlantParams",
    "Sensors",
    "initial_speeds",
    "load_params",
]
