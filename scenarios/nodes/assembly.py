"""The three nodes of a scenario — GBX, VEH, TCU — of either configuration, with their parameters,
calibration and faults: the one place a scenario becomes nodes (batch, a node process, the rig)."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from dctsim.dbc import Codec
from dctsim.dbc.layout import CLUTCH_OF_SHAFT, CODE_OF_GEAR, COMMAND_SIGNALS, FORWARD, RAILS, SHAFT_OF_GEAR
from dctsim.dbc.lockstep import Node
from dctsim.ecu import SIL_TIMING, Calibration, load_calibration
from dctsim.ecu.gearbox.node import GearboxTcuNode
from dctsim.ecu.gearbox.schedule import ShiftSchedule
from dctsim.ecu.single.node import SynchroniserTcuNode
from dctsim.plant import PlantParams, load_params
from dctsim.plant.gearbox.gears import ratio
from dctsim.plant.gearbox.node import GearboxPlantNode
from dctsim.plant.model import RPM
from dctsim.plant.params import fit_tool_for
from dctsim.plant.single.node import SynchroniserPlantNode
from dctsim.plant.supervision import COMMAND_TIMEOUT_CYCLES, SIL_COMMAND_TIMEOUT_CYCLES
from dctsim.scenarios.format.scenario import Scenario
from dctsim.scenarios.nodes.faults import wrap
from dctsim.scenarios.nodes.requester import ShiftRequesterNode
from dctsim.scenarios.nodes.vehicle import DriveVehicleNode

PlantNode = SynchroniserPlantNode | GearboxPlantNode
VehicleNode = ShiftRequesterNode | DriveVehicleNode
TcuNode = SynchroniserTcuNode | GearboxTcuNode


@dataclass(frozen=True)
class RigNodes:
    """The nodes of a scenario as the wirings step them (``gbx``, ``veh``, ``tcu``: wrapped in their faults,
    if the scenario has any; iterating gives these three), and the nodes themselves underneath."""

    gbx: Node
    veh: Node
    tcu: Node
    gearbox: PlantNode
    requester: VehicleNode
    ecu: TcuNode
    period_s: float  # the tick: the TCU's fast task period
    configuration: str = "single"

    def __iter__(self) -> Iterator[Node]:
        return iter((self.gbx, self.veh, self.tcu))

    def by_name(self, name: str) -> Node:
        return {"GBX": self.gbx, "VEH": self.veh, "TCU": self.tcu}[name]


def scenario_calibration(scenario: Scenario, where: str = "calibration override") -> Calibration:
    """The TCU calibration a scenario runs with: its own file (else the shipped one), the SIL timing
    profile's overlay if its timing is ``sil``, then its own ``[ecu] set`` — loaded and validated (an
    override's error names ``where``)."""
    overrides = {**(SIL_TIMING if scenario.timing == "sil" else {}), **scenario.calibration_set}
    return load_calibration(scenario.calibration, overrides, where)


def command_timeout_cycles(scenario: Scenario) -> int:
    """How many command cycles the gearbox waits before it vents, for the scenario's timing profile."""
    return SIL_COMMAND_TIMEOUT_CYCLES if scenario.timing == "sil" else COMMAND_TIMEOUT_CYCLES


def command_message(scenario: Scenario) -> str:
    """The message the scenario's gearbox takes its solenoid commands from."""
    return "TCU_RailCmd" if scenario.gearbox else "TCU_SyncCmd"


def build_nodes(
    scenario: Scenario,
    codec: Codec,
    *,
    params: PlantParams | None = None,
    cal: Calibration | None = None,
    trace: bool = False,
    self_kill: bool = False,
    nvm: Path | None = None,
    random_seeds: bool = False,
) -> RigNodes:
    """The GBX, VEH and TCU nodes of a scenario (parameters and calibration loaded and validated), each with
    the scenario's faults that live in it (``self_kill``: a kill fault SIGKILLs this process); ``nvm``: the
    file the TCU keeps its fault memory in (None: in memory only); ``random_seeds``: the TCU's SecurityAccess
    seeds differ at every start (real time; a fixed sequence keeps other runs deterministic). ``params``
    (the single synchroniser's parameter set) and ``cal`` replace what the scenario names."""
    cal = cal or scenario_calibration(scenario)
    period = cal.fast_period_ms * 1e-3
    gbx: PlantNode
    veh: VehicleNode
    tcu: TcuNode
    if scenario.gearbox:
        codec.require_gearbox()
        gbx, veh, tcu = _gearbox_nodes(scenario, codec, cal, period, nvm, random_seeds)
    else:
        gbx, veh, tcu = _single_nodes(scenario, codec, cal, period, params, trace, nvm, random_seeds)
    return RigNodes(
        wrap(gbx, scenario.faults, codec, self_kill),
        wrap(veh, scenario.faults, codec, self_kill),
        wrap(tcu, scenario.faults, codec, self_kill),
        gbx,
        veh,
        tcu,
        period,
        scenario.configuration,
    )


def _single_nodes(
    scenario: Scenario,
    codec: Codec,
    cal: Calibration,
    period: float,
    params: PlantParams | None,
    trace: bool,
    nvm: Path | None,
    random_seeds: bool = False,
) -> tuple[SynchroniserPlantNode, ShiftRequesterNode, SynchroniserTcuNode]:
    if params is None:
        params = load_params(
            scenario.params, scenario.param_set, clutch=None if scenario.params else scenario.clutch
        )
    params = fit_tool_for(params, scenario.strategy)
    first, *later = scenario.alignments()
    assert first is not None  # the first engagement's defaults to the scenario's
    gbx = SynchroniserPlantNode(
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
    veh = ShiftRequesterNode(
        list(scenario.steps),
        codec,
        max_s=scenario.max_s,
        settle_s=scenario.settle_s,
        period_s=period,
        drive=drive,
    )
    return gbx, veh, SynchroniserTcuNode(scenario.strategy, cal, codec, nvm, random_seeds)


def _gearbox_nodes(
    scenario: Scenario,
    codec: Codec,
    cal: Calibration,
    period: float,
    nvm: Path | None,
    random_seeds: bool = False,
) -> tuple[GearboxPlantNode, DriveVehicleNode, GearboxTcuNode]:
    drive = scenario.drive
    assert drive is not None  # a gearbox scenario has its drive
    base = load_params(
        scenario.params, scenario.param_set, clutch=None if scenario.params else scenario.clutch
    )
    ratios = {gear: ratio(base, gear) for gear in FORWARD}  # the gearbox's own: engine = ratio × output
    output = drive.start_rpm / RPM
    start = drive.start_gear
    gbx = GearboxPlantNode(
        codec,
        scenario.clutch,
        drive.engaged,
        (output, ratios[start] * output, SHAFT_OF_GEAR[start]),
        period_s=period,
        command_timeout_cycles=command_timeout_cycles(scenario),
        alignment=scenario.alignment,
        params=str(scenario.params) if scenario.params else None,
        overrides=dict(scenario.param_set),
    )
    strategies = {rail: drive.strategies.get(rail, scenario.strategy) for rail in RAILS}
    tcu = GearboxTcuNode(cal, codec, strategies, engaged=drive.engaged, nvm=nvm, random_seeds=random_seeds)
    schedule = ShiftSchedule.of(cal).gear  # the TCU's, handed over: the vehicle imports no ECU code
    veh = DriveVehicleNode(codec, drive, scenario.max_s, schedule, ratios, period_s=period)
    return gbx, veh, tcu


def played_messages(scenario: Scenario, with_ecu: bool = True) -> dict[str, dict[str, float]]:
    """What a test that plays the vehicle (a rig) sends from t = 0, message → signals: the single
    synchroniser's shift request (none) and drive state, or the whole gearbox's drive at its start — as
    the scenario's own vehicle would send them; without an ECU (``with_ecu`` False) the solenoid command
    too, every solenoid off."""
    params = load_params(
        scenario.params, scenario.param_set, clutch=None if scenario.params else scenario.clutch
    )
    if scenario.gearbox:
        drive = scenario.drive
        assert drive is not None  # a gearbox scenario has its drive
        out: dict[str, dict[str, float]] = {
            "VEH_GearboxDrive": drive_signals(drive.start_gear, drive.start_rpm, drive.steps[0].pedal, params)
        }
        if not with_ecu:
            out["TCU_RailCmd"] = dict.fromkeys((s for pair in COMMAND_SIGNALS.values() for s in pair), 0)
        return out
    out = {
        "VEH_ShiftRequest": {"SyncRequest": 0, "TargetGear": 4},
        "VEH_DriveState": {
            "OutputShaftSpeed": params.output_speed * RPM,
            "EngagedGear": 3 if scenario.shift == "up" else 5,
        },
    }
    if not with_ecu:
        out["TCU_SyncCmd"] = {"ActiveSolenoid": 0, "IdleSolenoid": 0, "ExcitationEngage": 0}
    return out


def drive_signals(gear: str, output_rpm: float, pedal: float, params: PlantParams) -> dict[str, float]:
    """``VEH_GearboxDrive``'s signals for driving in ``gear`` at ``output_rpm`` with ``pedal`` (0 … 1):
    the engine at the gear's ratio × the output speed, its shaft's clutch closed, no request."""
    return {
        "OutputShaftSpeed": output_rpm,
        "EngineSpeed": ratio(params, gear) * output_rpm,
        "ClosedClutch": CLUTCH_OF_SHAFT[SHAFT_OF_GEAR[gear]],
        "DrivingGear": CODE_OF_GEAR[gear],
        "Pedal": round(pedal * 100),
        "GearRequest": 0,
    }
