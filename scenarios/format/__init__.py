"""The scenario format: scenario files (what to run), their sections and validation, and writing one back.

The lowest room of :mod:`dctsim.scenarios`: it imports the DBC and the TCU's strategy names, nothing else
of the project.
"""

from dctsim.ground.errors import ScenarioError
from dctsim.scenarios.format.dump import dump_scenario
from dctsim.scenarios.format.scenario import CLOCKS, SCENARIO_DIR, Scenario, load_scenario, shipped_scenarios
from dctsim.scenarios.format.spec import FAULT_KINDS, Expect, Fault, Step, Value

__all__ = [
    "CLOCKS",
    "FAULT_KINDS",
    "SCENARIO_DIR",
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
