"""The three nodes of a scenario — GBX, VEH, TCU — with their parameters, calibration and faults."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from dctsim.dbc import Codec
from dctsim.dbc.lockstep import Node
from dctsim.ecu import SIL_CALIBRATION, Calibration, load_calibration
from dctsim.ecu.node import TcuNode
from dctsim.plant import PlantParams, load_params
from dctsim.plant.model import RPM
from dctsim.plant.node import COMMAND_TIMEOUT_CYCLES, SIL_COMMAND_TIMEOUT_CYCLES, GearboxNode
from dctsim.plant.params import fit_tool_for
from dctsim.scenarios.format.scenario import Scenario
from dctsim.scenarios.nodes.faults import wrap
from dctsim.scenarios.nodes.requester import RequesterNode


@dataclass(frozen=True)
class RigNodes:
    """The nodes of a scenario as the wirings step them (``gbx``, ``veh``, ``tcu``: wrapped in their faults,
    if the scenario has any; iterating gives these three), and the nodes themselves underneath."""

    gbx: Node
    veh: Node
    tcu: Node
    gearbox: GearboxNode
    requester: RequesterNode
    ecu: TcuNode
    period_s: float  # the tick: the TCU's fast task period

    def __iter__(self) -> Iterator[Node]:
        return iter((self.gbx, self.veh, self.tcu))

    def by_name(self, name: str) -> Node:
        return {"GBX": self.gbx, "VEH": self.veh, "TCU": self.tcu}[name]


def calibration_file(scenario: Scenario) -> Path | None:
    """The TCU calibration a scenario runs with: its own, else the SIL profile's or the shipped one."""
    if scenario.calibration is not None:
        return scenario.calibration
    return SIL_CALIBRATION if scenario.timing == "sil" else None


def command_timeout_cycles(scenario: Scenario) -> int:
    """How many TCU_SyncCmd cycles the gearbox waits before it vents, for the scenario's timing profile."""
    return SIL_COMMAND_TIMEOUT_CYCLES if scenario.timing == "sil" else COMMAND_TIMEOUT_CYCLES


def build_nodes(
    scenario: Scenario,
    codec: Codec,
    *,
    params: PlantParams | None = None,
    cal: Calibration | None = None,
    trace: bool = False,
    self_kill: bool = False,
    nvm: Path | None = None,
) -> RigNodes:
    """The GBX, VEH and TCU nodes of a scenario (parameters and calibration loaded and validated), each with
    the scenario's faults that live in it (``self_kill``: a kill fault SIGKILLs this process); ``nvm``: the
    file the TCU keeps its fault memory in (None: in memory only)."""
    if params is None:
        params = load_params(
            scenario.params, scenario.param_set, clutch=None if scenario.params else scenario.clutch
        )
    params = fit_tool_for(params, scenario.strategy)
    if cal is None:
        cal = load_calibration(calibration_file(scenario), scenario.calibration_set)
    period = cal.fast_period_ms * 1e-3
    first, *later = scenario.alignments()
    assert first is not None  # the first engagement's defaults to the scenario's
    gbx = GearboxNode(
        params,
        scenario.shift,
        first,
        codec,
        trace=trace,
        period_s=period,
        expected_duration_s=scenario.max_s,
        later_alignments=tuple(later),
        command_timeout_cycles=command_timeout_cycles(scenario),
    )
    drive = (params.output_speed * RPM, 3 if scenario.shift == "up" else 5)
    veh = RequesterNode(
        list(scenario.steps),
        codec,
        max_s=scenario.max_s,
        settle_s=scenario.settle_s,
        period_s=period,
        drive=drive,
    )
    tcu = TcuNode(scenario.strategy, cal, codec, nvm)
    return RigNodes(
        wrap(gbx, scenario.faults, codec, self_kill),
        wrap(veh, scenario.faults, codec, self_kill),
        wrap(tcu, scenario.faults, codec, self_kill),
        gbx,
        veh,
        tcu,
        period,
    )
