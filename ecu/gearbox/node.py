"""The TCU of the whole gearbox as a bus node (``TCU`` of the whole-gearbox configuration): the
pre-selection layer (:mod:`ecu.preselect`) on ``GBX_RailPositions`` and ``VEH_GearboxDrive``, commanding
``TCU_RailCmd`` every fast tick and reporting ``TCU_GearboxStatus`` (cyclic, and at once on a change).

Input monitoring as the single synchroniser's TCU does it (:class:`~ecu.com.ComLayer`: E2E profile 1
receive checks, timeouts in DBC cycles): the rail positions lost or failing E2E take every rail that is
moving to its SafeState; one rail's sensor reading its invalid value (the signal's minimum, −10.24 mm, a
sensor's own diagnosis) or outside the plausible range takes that rail alone (SleeveImplausible), and the
others go on.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, TypedDict, cast

from dctsim.dbc import Codec, Decoded
from dctsim.dbc.layout import (
    CODE_OF_GEAR,
    COMMAND_SIGNALS,
    GEAR_OF_CODE,
    INVALID_POSITION_MM,
    POSITION_SIGNAL,
    RAILS,
    SHAFT_OF_RAIL,
    STATE_SIGNAL,
)
from dctsim.dbc.lockstep import NodeSummary
from dctsim.ecu.calibration import Calibration
from dctsim.ecu.com import ComLayer
from dctsim.ecu.controller import RequestRecord
from dctsim.ecu.diag.gearbox import GearboxDiag
from dctsim.ecu.gearbox.preselect import Drive, PreselectFault, PreselectionManager
from dctsim.ecu.monitors import POSITION_LOST, FaultCount, FaultLogEntry, FaultRecord
from dctsim.ecu.states import FaultCode, SyncState

INPUTS = ("GBX_RailPositions", "VEH_GearboxDrive", "GBX_ShaftSpeeds")
DIAG_REQUESTS = frozenset({"TST_DiagRequest", "TST_DiagFunctional"})


class RailTcuSummary(TypedDict):
    """One rail as the TCU ends: the gear its controller's frame points to, its strategy, state and fault
    (names), and its requests (one record each, as the single synchroniser's)."""

    side: str | None
    strategy: str
    state: str
    fault: str
    requests: list[RequestRecord]


class GearboxTcuSummary(NodeSummary, total=False):
    """What the whole gearbox's TCU reports when it stops (``TCU.json`` of a run). Times in s of its own
    clock. ``faults`` are the pre-selection layer's, as it logged them; ``fault_log`` has every fault
    occurrence — the layer's and each rail controller's — by its DBC name (``TCU_GearboxStatus.Fault``),
    with where it happened."""

    node: str
    configuration: str  # "gearbox"
    target: str | None
    faults: list[dict]
    fault_counts: dict[str, FaultCount]
    fault_log: list[FaultLogEntry]
    rails: dict[str, RailTcuSummary]
    e2e: dict[str, dict[str, int]]
    dtcs: dict[str, int]


class GearboxTcuNode:
    name = "TCU"
    phase = 1
    receives: tuple[str, ...] = INPUTS

    def __init__(
        self,
        cal: Calibration,
        codec: Codec,
        strategies: dict[str, str] | None = None,
        engaged: tuple[str, ...] = (),
        nvm: Path | None = None,
        random_seeds: bool = False,
    ):
        self.codec = codec
        self.cal = cal
        self.manager = PreselectionManager(cal, strategies or {})
        for gear in engaged:
            self.manager.start_in(gear, preselected=gear != engaged[0])  # the first drives
        self.com = ComLayer.for_inputs(codec, INPUTS, cal)
        self._positions_sample: float | None = None  # s: arrival of the rail positions the rails last took
        self.counter = 0
        self._fast_tick = 0
        self._ticks_per_slow = cal.slow_period_ms // cal.fast_period_ms
        self._sent: tuple | None = None  # the last TCU_GearboxStatus's values
        self._status_from: tuple | None = None  # what the status below was made of
        self._status: dict[str, int] = {}
        self._status_values: tuple = ()
        self._command_signals: dict[tuple, dict[str, int]] = {}  # TCU_RailCmd's signals by command
        self.commands: dict[str, tuple[bool, bool]] = dict.fromkeys(RAILS, (False, False))
        self._drive_held = Drive(0.0, engaged[0] if engaged else None)  # until the vehicle is heard
        self._drive_from: Any = None  # the VEH_GearboxDrive signals _drive_held was made from
        self.done = False
        #: every fault occurrence: the layer's and each rail controller's (rising edges), by DBC name
        self.record = FaultRecord()
        self._layer_faults_seen = 0
        self._rail_faults_seen = 0
        self._fault_names = codec.choices("TCU_GearboxStatus", "Fault")
        #: UDS over ISO-TP and the fault memory, if the DBC has the diagnostic messages
        self.diag = GearboxDiag(self, nvm, random_seeds) if codec.diagnostic >= DIAG_REQUESTS else None
        self.receives = INPUTS + (tuple(sorted(DIAG_REQUESTS)) if self.diag is not None else ())

    def warm_up(self) -> None:
        """Nothing to compile ahead: a lockstep node is never late."""

    def on_frame(self, frame: Decoded, t: float) -> None:
        if frame.name in DIAG_REQUESTS and self.diag is not None:
            self.diag.receive(frame)
        else:
            self.com.receive(frame, t)

    def _positions(self, t: float) -> tuple[dict[str, float | None], dict[str, FaultCode | None]]:
        status = self.com.status("GBX_RailPositions", t)
        positions: dict[str, float | None] = {}
        faults: dict[str, FaultCode | None] = {}
        cal = self.cal
        signals = self.com.signals("GBX_RailPositions")
        for rail in RAILS:
            if status != "OK":
                positions[rail], faults[rail] = None, POSITION_LOST.get(status)
                continue
            x = float(signals.get(POSITION_SIGNAL[rail], 0.0))
            if x <= INVALID_POSITION_MM or not cal.position_min_mm <= x <= cal.position_max_mm:
                positions[rail], faults[rail] = None, FaultCode.SLEEVE_IMPLAUSIBLE
            else:
                positions[rail], faults[rail] = x, None
        return positions, faults

    def _drive(self, t: float) -> Drive:
        """The vehicle's drive; while it is not heard (at the start, or lost) the last one, without a
        request: nothing new starts on a guess about which shaft carries the engine."""
        if self.com.status("VEH_GearboxDrive", t) != "OK":
            held = self._drive_held
            return Drive(held.output_rpm, held.driving_gear, held.pedal, None)
        signals = self.com.signals("VEH_GearboxDrive")
        if signals is not self._drive_from:  # a frame with other values (the codec hands out one per payload)
            self._drive_from = signals
            self._drive_held = Drive(
                float(signals.get("OutputShaftSpeed", 0.0)),
                GEAR_OF_CODE.get(int(signals.get("DrivingGear", 0))),
                float(signals.get("Pedal", 0.0)) / 100.0,
                GEAR_OF_CODE.get(int(signals.get("GearRequest", 0))),
                float(signals["EngineSpeed"]) if "EngineSpeed" in signals else None,
            )
        return self._drive_held

    def step(self, t: float) -> list[tuple[str, bytes]]:
        positions, faults = self._positions(t)
        arrived = self.com.inputs["GBX_RailPositions"].last_valid_s
        fresh, self._positions_sample = arrived != self._positions_sample, arrived
        self.commands = self.manager.step(t, positions, self._drive(t), faults, fresh)
        self._record_faults()
        held = tuple(self.commands.values())
        signals = self._command_signals.get(held)
        if signals is None:  # a command not sent before (the rails' solenoids take few combinations)
            signals = {}
            for rail, (minus, plus) in self.commands.items():
                low, high = COMMAND_SIGNALS[rail]
                signals[low] = int(minus)
                signals[high] = int(plus)
            self._command_signals[held] = signals
        out = [("TCU_RailCmd", self.codec.encode("TCU_RailCmd", signals, self.counter))]
        self.counter += 1
        m = self.manager
        made_of = (m.target, len(m.faults), *(rc.controller.state for rc in m.rails.values()))
        made_of += tuple(rc.side for rc in m.rails.values())
        if made_of != self._status_from:  # the status is made of these alone: built again when they change
            self._status_from = made_of
            self._status = self.status_signals(positions)
            self._status_values = tuple(self._status.values())
        if self._fast_tick % self._ticks_per_slow == 0 or self._status_values != self._sent:
            out.append(("TCU_GearboxStatus", self.codec.encode("TCU_GearboxStatus", self._status)))
            self._sent = self._status_values
        self._fast_tick += 1
        if self.diag is not None:
            out += self.diag.step(t, positions, faults)
        return out

    def _record_faults(self) -> None:
        """The tick's new fault occurrences, by their DBC names: the layer's, and each rail controller's as it
        changed to one."""
        m = self.manager
        if m.faults.total != self._layer_faults_seen:
            for at, layer_fault, where in m.faults.since(self._layer_faults_seen):
                self.record.occurred(at, self._fault_names[int(PreselectFault[layer_fault])], where=where)
            self._layer_faults_seen = m.faults.total
        if m.rail_faults.total != self._rail_faults_seen:
            for at, rail, fault, state in m.rail_faults.since(self._rail_faults_seen):
                states = self.codec.choices("TCU_GearboxStatus", STATE_SIGNAL[rail])
                self.record.occurred(at, self._fault_names[int(fault)], states[int(state)], rail)
            self._rail_faults_seen = m.rail_faults.total

    def status_signals(self, positions: dict[str, float | None]) -> dict[str, int]:
        m = self.manager
        engaged = {"odd": 0, "even": 0}
        for rail, rc in m.rails.items():
            if rc.controller.state == SyncState.ENGAGED and rc.side is not None:
                engaged[SHAFT_OF_RAIL[rail]] = CODE_OF_GEAR[rc.side]
        fault = m.faults[-1][1] if m.faults else None
        out = {STATE_SIGNAL[r]: int(rc.controller.state) for r, rc in m.rails.items()}
        out["TargetGear"] = CODE_OF_GEAR.get(m.target, 0) if m.target is not None else 0
        out["OddGear"] = engaged["odd"]
        out["EvenGear"] = engaged["even"]
        out["Fault"] = int(PreselectFault[fault]) if fault is not None else 0
        out["FaultOccurrences"] = min(255, len(m.faults))
        return out

    def _rail_summary(self, rail: str) -> RailTcuSummary:
        """A rail's controller at the end, states and faults by their DBC names (as the bus shows them)."""
        rc = self.manager.rails[rail]
        ctl = rc.controller
        states = self.codec.choices("TCU_GearboxStatus", STATE_SIGNAL[rail])
        names = {s.name: states[int(s)] for s in SyncState}
        faults = {f.name: self._fault_names[int(f)] for f in FaultCode}
        requests = [
            cast(
                RequestRecord,
                {
                    **r,
                    **({"state": names.get(r["state"], r["state"])} if "state" in r else {}),
                    **({"fault": faults.get(r["fault"], r["fault"])} if "fault" in r else {}),
                },
            )
            for r in ctl.records
        ]
        return {
            "side": rc.side,
            "strategy": ctl.strategy.name,
            "state": states[int(ctl.state)],
            "fault": self._fault_names[int(ctl.fault)],
            "requests": requests,
        }

    def summary(self) -> GearboxTcuSummary:
        m = self.manager
        return {
            "node": self.name,
            "configuration": "gearbox",
            "target": m.target,
            "faults": [{"t": t, "fault": f, "where": w} for t, f, w in m.faults],
            "fault_counts": self.record.counts,
            "fault_log": list(self.record.log),
            "rails": {rail: self._rail_summary(rail) for rail in m.rails},
            "e2e": self.com.counters(),
            **({"dtcs": self.diag.memory.statuses()} if self.diag is not None else {}),
        }
