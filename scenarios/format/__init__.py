"""The scenario format: scenario files (what to run), their sections and validation, and writing one back.

Both configurations' files: the single synchroniser's (``[[sequence]]``) and the whole gearbox's
(``[gearbox]``). The lowest room of :mod:`dctsim.scenarios`: it imports the DBC, the gearbox layout and the
TCU's strategy and DTC names, nothing else of the project.
"""

from dctsim.ground.errors import ScenarioError
from dctsim.scenarios.format.dump import dump_scenario
from dctsim.scenarios.format.scenario import CLOCKS, SCENARIO_DIR, Scenario, load_scenario, shipped_scenarios
from dctsim.scenarios.format.spec import (
    CONFIGURATIONS,
    FAULT_KINDS,
    Drive,
    DriveStep,
    Expect,
    Fault,
    Step,
    Value,
)

__all__ = [
    "CLOCKS",
    "CONFIGURATIONS",
    "FAULT_KINDS",
    "SCENARIO_DIR",
    "Drive",
    "DriveStep",
    "Expect",
    "Fault",
    "Scenario",
    "ScenarioError",
    "Step",
    "Value",
    "dump_scenario",
    "load_scenario",
    "shipped_scenarios",
]
