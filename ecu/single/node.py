"""The TCU as a bus node: wraps :class:`ecu.tcu.Tcu` with the alive counters of the frames it sends.

Pure and time-stepped (the node contract of :mod:`dbc.lockstep`): the same object runs in batch, lockstep
and real time.
"""

from __future__ import annotations

from pathlib import Path
from typing import cast

from dctsim.dbc import Codec, Decoded
from dctsim.dbc.lockstep import NodeSummary
from dctsim.ecu.calibration import Calibration
from dctsim.ecu.com import STATUS
from dctsim.ecu.controller import RequestRecord
from dctsim.ecu.diag.channel import DiagChannel
from dctsim.ecu.monitors import FaultCount, FaultLogEntry
from dctsim.ecu.single.tcu import INPUTS, Tcu
from dctsim.ecu.states import FaultCode, SyncState


class SynchroniserTcuSummary(NodeSummary, total=False):
    """What the TCU node reports when it stops (``TCU.json`` of a run). Times in s of its own clock; states,
    faults and input statuses by their DBC choice names (``TCU_SyncStatus``: ``Engaged``, ``SafeState``,
    ``SleeveSignalTimeout``, ``Ok`` …), as a tester reading the bus sees them."""

    node: str
    strategy: str
    sync_state: str
    fault_code: str
    overrides: int
    engagement_time_s: float | None
    requests: list[RequestRecord]
    faults: dict[str, FaultCount]
    fault_log: list[FaultLogEntry]
    e2e: dict[str, dict[str, int]]
    sleeve_input: str
    pressure_input: str
    dtcs: dict[str, int]  # DTC code → its ISO 14229 status byte at the end
    calibration_written: dict[str, float]  # calibration values a tester wrote (in NVM)
    restarts: int  # ECUResets
    nvm_problem: str  # why the NVM file was reset or not written
    requests_total: int  # when more requests came than ``requests`` keeps (its latest)


#: the diagnostic requests the TCU serves (its response is TCU_DiagResponse)
DIAG_REQUESTS = frozenset({"TST_DiagRequest", "TST_DiagFunctional"})


class SynchroniserTcuNode:
    name = "TCU"
    phase = 1  # control: runs after the sensor frames of the same tick have arrived

    def __init__(
        self,
        strategy: str,
        cal: Calibration,
        codec: Codec,
        nvm: Path | None = None,
        random_seeds: bool = False,
    ):
        self.codec = codec
        self.tcu = Tcu(strategy, cal, codec)
        self.restarts = 0
        self.strategy = strategy
        self.counters: dict[str, int] = {}
        self.done = False  # the TCU runs until stopped
        self.nvm = nvm
        #: UDS over ISO-TP and the fault memory (persisted to ``nvm``), if the DBC has the diagnostic messages
        self.diag = (
            DiagChannel(
                self.tcu,
                codec,
                lambda code: self._label("FaultCode", code),
                nvm,
                self.restart,
                random_seeds=random_seeds,
            )
            if codec.diagnostic >= DIAG_REQUESTS
            else None
        )
        if self.diag is not None and self.diag.memory.calibration:  # a tester wrote values: they apply now
            self.tcu = Tcu(strategy, self.diag.calibration(), codec)
            self.diag.attach(self.tcu)
        self.receives = INPUTS + (tuple(sorted(DIAG_REQUESTS)) if self.diag is not None else ())

    def restart(self) -> None:
        """ECUReset: the TCU's software starts again — controller, monitors and inputs from their initial
        states, with the calibration values written to its NVM. What the rig has recorded (requests, fault
        log) and the frames' alive counters go on."""
        assert self.diag is not None
        before = self.tcu
        self.tcu = Tcu(self.strategy, self.diag.calibration(), self.codec)
        self.tcu.carry_history(before)
        self.diag.attach(self.tcu)
        self.restarts += 1

    def warm_up(self) -> None:
        """Run every code path of the tasks once on a scratch TCU, so the first real-time tick is not late."""
        scratch = SynchroniserTcuNode(
            self.strategy, self.tcu.cal, self.codec
        )  # no NVM: its memory is thrown away
        sleeve = self.codec.encode("GBX_SleevePosition", {"SleevePosition": 1.0}, counter=0)
        request = self.codec.encode("VEH_ShiftRequest", {"SyncRequest": 1, "TargetGear": 4})
        for k in range(12):
            t = k * 1e-3
            scratch.on_frame(self.codec.decode_message("GBX_SleevePosition", sleeve), t)
            scratch.on_frame(self.codec.decode_message("VEH_ShiftRequest", request), t)
            scratch.step(t)

    def on_frame(self, frame: Decoded, t: float) -> None:
        if frame.name in DIAG_REQUESTS and self.diag is not None:
            self.diag.receive(frame)
        else:
            self.tcu.receive(frame, t)

    def step(self, t: float) -> list[tuple[str, bytes]]:
        """Fast task (and slow task when due) at ``t`` (s); the frames they send."""
        out = []
        for name, signals in self.tcu.tasks(t):
            counter = None
            if self.codec.is_protected(name):
                counter = self.counters.get(name, 0)
                self.counters[name] = counter + 1
            out.append((name, self.codec.encode(name, signals, counter)))
        if self.diag is not None:
            out += self.diag.step(t)
        return out

    def _label(self, signal: str, value: int) -> str:
        """The DBC's name for ``value`` of ``TCU_SyncStatus.signal``."""
        return self.codec.choices("TCU_SyncStatus", signal).get(int(value), str(value))

    def _state(self, name: str) -> str:
        """A record's state by its DBC name; a record's own state (``Superseded``) as it is."""
        return self._label("SyncState", SyncState[name]) if name in SyncState.__members__ else name

    def _fault(self, name: str) -> str:
        return self._label("FaultCode", FaultCode[name])

    def summary(self) -> SynchroniserTcuSummary:
        ctl = self.tcu.controller
        requests = [
            cast(
                RequestRecord,
                {
                    **r,
                    **({"state": self._state(r["state"])} if "state" in r else {}),
                    **({"fault": self._fault(r["fault"])} if "fault" in r else {}),
                },
            )
            for r in ctl.records
        ]
        log = [
            cast(FaultLogEntry, {**e, "fault": self._fault(e["fault"]), "state": self._state(e["state"])})
            for e in self.tcu.fault_log
        ]
        return {
            "node": self.name,
            "strategy": self.strategy,
            "sync_state": self._label("SyncState", ctl.state),
            "fault_code": self._label("FaultCode", self.tcu.fault),
            "overrides": ctl.override_count,
            "engagement_time_s": ctl.engagement_time_s,
            "requests": requests,
            "faults": {self._fault(k): v for k, v in self.tcu.faults.items()},
            "fault_log": log,
            "e2e": self.tcu.com.counters(),
            "sleeve_input": self._label("SleeveInputStatus", STATUS[self.tcu.sleeve_status]),
            "pressure_input": self._label("PressureInputStatus", STATUS[self.tcu.pressure_status]),
            **(self._diag_summary() if self.diag is not None else {}),
            **({"requests_total": ctl.records.total} if ctl.records.dropped else {}),
        }

    def _diag_summary(self) -> dict:
        assert self.diag is not None
        memory = self.diag.memory
        return {
            "dtcs": memory.statuses(),
            "calibration_written": dict(memory.calibration),
            "restarts": self.restarts,
            **({"nvm_problem": memory.problem} if memory.problem else {}),
        }
