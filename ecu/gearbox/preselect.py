"""The TCU's pre-selection layer for the whole gearbox: which gear to engage on the idle input shaft, and
the interlocks around it. Pure and time-stepped like the rest of the ECU; one synchroniser controller per
rail, the very :class:`~ecu.controller.SyncController` of the single synchroniser.

Each tick, from the vehicle's drive (output speed, pedal, the gear carrying the engine, a driver's request
if any) the manager picks the target on the idle shaft — the driver's request, else the shift schedule's
next gear (up while the vehicle gains speed, down while it loses it; a kick-down goes straight to the gear
the schedule wants at full pedal, the nearest one on the idle shaft) — then:

1. anything else engaged on the idle shaft is disengaged first (back to neutral);
2. once both rails of that shaft rest in neutral, the target's rail engages it with its strategy;
3. rails on the shaft that carries the engine are never commanded (their controllers only follow).

Interlocks, each a fault in :attr:`PreselectionManager.faults` (time, fault, rail or gear):
``PreselectOnDrivenShaft`` — a request for a gear on the shaft that carries the engine is refused;
``PreselectSlipTooHigh`` — the open clutch would slip more, once the target is synchronised, than the gear's
limit allows (its drag, ×γ_g at the gear, would hold the ring blocked): not engaged until it comes down;
``RailNotInNeutral`` — a rail that does not reach neutral (its controller fails the disengagement) blocks
every engagement on its shaft; ``TwoGearsOnShaft`` — both rails of a shaft seen out of neutral at once (the
gearbox's own gate should make it impossible): every rail of that shaft is released; a rail whose position
signal is lost goes to its SafeState (its controller's sleeve-signal faults) and blocks its shaft, the
other shaft goes on.

Positions are each rail's travel as its sensor reads it, mm, + towards its +travel gear (``plant.gearbox``).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from enum import IntEnum

from dctsim.dbc.layout import FORWARD, PLUS_GEAR, RAIL_OF_GEAR, RAILS, SHAFT_OF_GEAR, SHAFT_OF_RAIL, SHAFTS
from dctsim.ecu.calibration import Calibration
from dctsim.ecu.controller import SyncController
from dctsim.ecu.gearbox.schedule import ShiftSchedule
from dctsim.ecu.monitors import BoundedLog
from dctsim.ecu.states import FaultCode, SyncRequest, SyncState
from dctsim.ecu.strategies import make_strategy

RAILS_OF_SHAFT = SHAFTS
OFF = (False, False)
#: a controller in these states has finished with its rail (the next engagement on the shaft may start)
DONE = frozenset({SyncState.IDLE, SyncState.FAILED})


class PreselectFault(IntEnum):
    """The pre-selection layer's faults (numbered after the synchroniser controller's FaultCode)."""

    PRESELECT_ON_DRIVEN_SHAFT = 16
    RAIL_NOT_IN_NEUTRAL = 17
    TWO_GEARS_ON_SHAFT = 18
    PRESELECT_SLIP_TOO_HIGH = 19


@dataclass
class Drive:
    """What the vehicle says this tick."""

    output_rpm: float
    driving_gear: str | None  # the gear carrying the engine (its clutch closed); None: neither clutch
    pedal: float = 0.0
    request: str | None = None  # a driver's explicit gear to pre-select, else the schedule decides
    #: the engine's speed, rpm: the open clutch's drum on the idle shaft (None: not known)
    engine_rpm: float | None = None


@dataclass
class RailControl:
    """One rail: its controller, which of its gears the controller's frame points to (its travel + towards
    ``side``), its request."""

    name: str
    controller: SyncController
    side: str | None = None
    request: SyncRequest = SyncRequest.NONE
    fault: FaultCode = FaultCode.NONE  # the controller's fault as the layer last saw it


@dataclass
class PreselectionManager:
    cal: Calibration
    strategies: Mapping[str, str] = field(default_factory=dict)  # rail → strategy (default open loop)
    schedule: ShiftSchedule = field(init=False)
    rails: dict[str, RailControl] = field(init=False)
    target: str | None = field(default=None, init=False)
    faults: BoundedLog[tuple[float, str, str]] = field(default_factory=BoundedLog, init=False)
    #: each rail controller's fault as it changed to one: (time s, rail, fault, the controller's state)
    rail_faults: BoundedLog[tuple[float, str, FaultCode, SyncState]] = field(
        default_factory=BoundedLog, init=False
    )
    _blocked: set[str] = field(default_factory=set, init=False)  # shafts no engagement may start on
    _last_output_rpm: float | None = field(default=None, init=False)
    _trend: float = field(default=0.0, init=False)
    _chosen_for: tuple | None = field(default=None, init=False)  # what the schedule's last choice was made of
    _chosen: str | None = field(default=None, init=False)

    def __post_init__(self) -> None:
        self.schedule = ShiftSchedule.of(self.cal)
        self.rails = {}
        for name in RAILS:
            strategy = make_strategy(self.strategies.get(name, "open-loop"), self.cal)
            self.rails[name] = RailControl(name, SyncController(strategy, self.cal))

    # -- the target ------------------------------------------------------------------------------------
    def _choose(self, t: float, drive: Drive) -> str | None:
        driving = drive.driving_gear
        if drive.request is not None:
            if driving is not None and SHAFT_OF_GEAR[drive.request] == SHAFT_OF_GEAR[driving]:
                self._fault(t, PreselectFault.PRESELECT_ON_DRIVEN_SHAFT, drive.request)
                return self.target  # refused: what was pre-selected stays
            return drive.request
        if driving is None or driving not in FORWARD:
            return self.target
        wanted = self.schedule.gear(driving, drive.output_rpm, drive.pedal)
        if wanted == driving:  # the next gear the drive is heading for
            k = FORWARD.index(driving) + (1 if self._trend >= 0 else -1)
            wanted = FORWARD[min(max(k, 0), len(FORWARD) - 1)]
        if SHAFT_OF_GEAR[wanted] == SHAFT_OF_GEAR[driving]:  # a kick-down past the idle shaft's gears
            k = FORWARD.index(wanted)
            wanted = FORWARD[k + 1] if k + 1 < FORWARD.index(driving) else FORWARD[max(k - 1, 0)]
        return wanted if SHAFT_OF_GEAR[wanted] != SHAFT_OF_GEAR[driving] else self.target

    def _fault(self, t: float, fault: PreselectFault, where: str) -> None:
        if not self.faults or self.faults[-1][1:] != (fault.name, where):
            self.faults.append((t, fault.name, where))

    # -- the tick --------------------------------------------------------------------------------------
    def step(
        self,
        t: float,
        positions: Mapping[str, float | None],
        drive: Drive,
        input_faults: Mapping[str, FaultCode | None] | None = None,
        fresh: bool = True,
    ) -> dict[str, tuple[bool, bool]]:
        """One fast-task tick at ``t`` (s): each rail's solenoids (towards its −gear, towards its +gear);
        ``fresh``: the positions are a sample that arrived since the last tick."""
        rpm = drive.output_rpm
        if self._last_output_rpm is not None:
            self._trend = 0.9 * self._trend + 0.1 * (rpm - self._last_output_rpm)
        self._last_output_rpm = rpm
        if drive.request is None:  # the schedule's choice: a pure function of these, the same for 10 ms
            key = (rpm, drive.driving_gear, drive.pedal, self._trend >= 0, self.target)
            if key != self._chosen_for:
                self._chosen_for, self._chosen = key, self._choose(t, drive)
            self.target = self._chosen
        else:  # a driver's request: checked every tick (a refusal is a fault)
            self.target = self._choose(t, drive)
        driven = SHAFT_OF_GEAR[drive.driving_gear] if drive.driving_gear is not None else None
        faults = input_faults or {}
        self._watch(t, positions)
        for shaft in RAILS_OF_SHAFT:
            if shaft != driven:
                self._plan(t, shaft, positions, drive)
        out = {}
        for name, rail in self.rails.items():
            ctl = rail.controller
            side = rail.side
            x = positions.get(name)
            if x is not None and side is not None and side != PLUS_GEAR[name]:
                x = -x  # the controller's frame: + towards the rail's side
            requests = ctl.records.total
            cmd = ctl.fast_task(t, x, rail.request, faults.get(name), fresh)
            if ctl.records.total != requests and side is not None:
                ctl.records[-1]["gear"] = side  # which of the rail's gears the request is for
            if ctl.fault is not rail.fault:
                rail.fault = ctl.fault
                if ctl.fault != FaultCode.NONE:
                    self.rail_faults.append((t, name, ctl.fault, ctl.state))
            state = ctl.state
            if state == SyncState.FAILED and ctl.fault == FaultCode.DISENGAGEMENT_TIMEOUT:
                self._blocked.add(SHAFT_OF_RAIL[name])
                self._fault(t, PreselectFault.RAIL_NOT_IN_NEUTRAL, name)
            elif state == SyncState.SAFE_STATE:
                self._blocked.add(SHAFT_OF_RAIL[name])
            if side is None or SHAFT_OF_RAIL[name] == driven:
                out[name] = OFF  # the shaft behind the closed clutch: never commanded
            elif side == PLUS_GEAR[name]:
                out[name] = (cmd.idle, cmd.active)
            else:
                out[name] = (cmd.active, cmd.idle)
        return out

    def _watch(self, t: float, positions: Mapping[str, float | None]) -> None:
        """Never two gears on one shaft: both rails seen out of neutral release the shaft."""
        window = self.cal.neutral_window_mm
        for shaft, (a, b) in RAILS_OF_SHAFT.items():
            xa, xb = positions.get(a), positions.get(b)
            if xa is not None and xb is not None and abs(xa) >= window and abs(xb) >= window:
                self._fault(t, PreselectFault.TWO_GEARS_ON_SHAFT, shaft)
                self._blocked.add(shaft)
                self.rails[a].request = self.rails[b].request = SyncRequest.DISENGAGE

    def sync_slip_rpm(self, gear: str, drive: Drive) -> float | None:
        """The slip the open clutch would have once ``gear`` is synchronised, rpm at its input shaft: the
        engine (the drum) against the speed the shaft turns at with ``gear`` engaged — γ_g·ω_out, reverse's
        −γ_R·ω_out (its idler). Its drag then reaches the gear ×γ_g and holds the ring blocked beyond the
        gear's limit. None while the engine's speed is not known."""
        if drive.engine_rpm is None:
            return None
        engaged_at = self.cal.ratio(gear) * drive.output_rpm * (-1.0 if gear == "R" else 1.0)
        return abs(drive.engine_rpm - engaged_at)

    def _plan(self, t: float, shaft: str, positions: Mapping[str, float | None], drive: Drive) -> None:
        """The idle shaft: disengage what is not the target, then engage the target — unless its slip is
        above the gear's limit (``PreselectSlipTooHigh``: tried again each tick, as the slip comes down)."""
        names = RAILS_OF_SHAFT[shaft]
        target = self.target if self.target is not None and SHAFT_OF_GEAR.get(self.target) == shaft else None
        target_rail = RAIL_OF_GEAR[target] if target is not None else None
        window = self.cal.neutral_window_mm
        at_rest = True  # both rails of the shaft in neutral, their controllers done
        for n in names:
            rail = self.rails[n]
            x = positions.get(n)
            out_of_neutral = x is not None and abs(x) >= window
            if at_rest and (x is None or out_of_neutral or rail.controller.state not in DONE):
                at_rest = False
            if n == target_rail and rail.side == target:
                continue  # it keeps its request
            if (
                out_of_neutral
                and rail.request == SyncRequest.DISENGAGE
                and rail.controller.state == SyncState.IDLE
            ):
                # out of neutral again after its disengagement ended (carried on past it: a late frame in real
                # time made the sleeve look still): no request this tick, so the next is an edge, a fresh one
                rail.request = SyncRequest.NONE
            elif out_of_neutral or rail.request == SyncRequest.ENGAGE:
                rail.request = SyncRequest.DISENGAGE  # not the target: back to neutral
        if target_rail is None or shaft in self._blocked:
            return
        rail = self.rails[target_rail]
        if (rail.side == target and rail.request == SyncRequest.ENGAGE) or not at_rest:
            return
        assert target is not None  # a target rail is the target's
        slip = self.sync_slip_rpm(target, drive)
        if slip is not None and slip > self.cal.sync_slip_limit_rpm(target):
            self._fault(t, PreselectFault.PRESELECT_SLIP_TOO_HIGH, target)
            return
        if rail.side != target:
            rail.side = target
            rail.controller.reframe()
        rail.request = SyncRequest.ENGAGE

    def start_in(self, gear: str, preselected: bool = False) -> None:
        """The gearbox starts with ``gear`` engaged: its rail's controller is told so (it confirms it from
        the position in its first ticks); ``preselected``: on the idle shaft, the pre-selection target until
        the schedule or the driver choose another (a request refused at the start keeps it)."""
        rail = self.rails[RAIL_OF_GEAR[gear]]
        rail.side = gear
        rail.request = SyncRequest.ENGAGE
        if preselected:
            self.target = gear
