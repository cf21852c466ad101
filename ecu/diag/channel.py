"""The TCU's diagnostic channel: UDS over ISO-TP (ISO 15765-2, the ``can-isotp`` package) on the DBC's
diagnostic messages, its fault memory fed with the TCU's test results every tick, and its data identifiers.

Requests come on ``TST_DiagRequest`` (0x7E1, physical) and ``TST_DiagFunctional`` (0x7DF, functional, single
frames); responses go on ``TCU_DiagResponse`` (0x7E9), padded to 8 bytes with 0xCC. ISO-TP runs inside the
TCU's fast task: frames received during a tick are taken at its start, a complete request is answered in the
same tick (well inside P2 = 50 ms), and a long response's consecutive frames go out as the tester's flow
control allows — in lockstep at the tester's separation time in ticks, so runs stay deterministic.
"""

from __future__ import annotations

import hashlib
import struct
from collections.abc import Callable
from pathlib import Path

from dctsim.dbc import Codec, Decoded
from dctsim.ecu.calibration import Calibration, recalibrated
from dctsim.ecu.diag.caldids import CALIBRATION_DIDS, PENDING_DID, CalibrationDid
from dctsim.ecu.diag.dtc import BY_FAULT, DtcMemory
from dctsim.ecu.diag.transport import IsoTpServer
from dctsim.ecu.diag.uds import (
    CONDITIONS_NOT_CORRECT,
    GENERAL_PROGRAMMING_FAILURE,
    INCORRECT_LENGTH,
    REQUEST_OUT_OF_RANGE,
    REQUEST_SEQUENCE_ERROR,
    SNAPSHOT_DIDS,
    START_ROUTINE,
    Negative,
    UdsServer,
    encode_value,
)
from dctsim.ecu.learn import PositionLearn
from dctsim.ecu.states import FaultCode, SyncRequest, SyncState
from dctsim.ground.errors import CalibrationError

#: the part number and software identification a tester reads (ISO 14229-1 Annex C: 0xF187, 0xF189)
PART_NUMBER = b"DCTSIM-TCU-0001"
SOFTWARE_VERSION = b"dctsim-tcu 1.0"
#: test results: the input monitors (failed while their fault is active, passed while the input is OK)
INPUT_TESTS = {
    FaultCode.SLEEVE_SIGNAL_TIMEOUT: "sleeve",
    FaultCode.SLEEVE_SIGNAL_E2E: "sleeve",
    FaultCode.SLEEVE_IMPLAUSIBLE: "sleeve",
    FaultCode.SLEEVE_POSITION_STUCK: "sleeve",
    FaultCode.PRESSURE_IMPLAUSIBLE: "pressure",
    FaultCode.PRESSURE_SIGNAL_TIMEOUT: "pressure",
    FaultCode.REQUEST_TIMEOUT: "request",
}


#: the TCU's states in which the sleeve moves under its control: no ECUReset then
MOVING = frozenset(
    {SyncState.ENGAGING, SyncState.HUB_ZONE, SyncState.OVERRIDE_RETRACT, SyncState.DISENGAGING}
)


class DiagChannel:
    """ISO-TP + UDS + DTC memory for one :class:`~ecu.tcu.Tcu`; ``fault_name``: a FaultCode's DBC name;
    ``restart``: what an ECUReset does to the TCU (its node starts it again, :meth:`attach` follows)."""

    def __init__(
        self,
        tcu,
        codec: Codec,
        fault_name: Callable[[FaultCode], str],
        nvm: Path | None = None,
        restart: Callable[[], None] = lambda: None,
        random_seeds: bool = False,
    ):
        self.tcu = tcu
        self.codec = codec
        self.fault_name = fault_name
        self.restart = restart
        #: the calibration the TCU was started with; written values apply on top of it
        self.base_calibration: Calibration = tcu.cal
        self.memory = DtcMemory(nvm)
        if nvm is not None and nvm.exists() and self.memory.problem is None:
            self.memory.new_operation_cycle()  # a TCU start: the next operation cycle
        self.uds = UdsServer(
            self.memory,
            self._dids(),
            on_reset=self._reset,
            routines=self._routines(),
            writers={did: self._writer(d) for did, d in CALIBRATION_DIDS.items()},
            random_seeds=random_seeds,
        )
        self.transport = IsoTpServer(self.uds.handle)
        self._last: dict[FaultCode, bool] = {}
        self._fault_before = FaultCode.NONE
        self._state_before = SyncState.IDLE
        self._inputs_before: tuple | None = None  # what the last tick's results were taken from
        self._now = 0.0

    # -- ISO-TP ------------------------------------------------------------------------------------------
    def receive(self, frame: Decoded) -> None:
        self.transport.receive(frame)

    def step(self, t: float) -> list[tuple[str, bytes]]:
        """Take the tick's test results, serve the requests that are complete; the frames to send."""
        self._now = t
        self.uds.expire(t)  # S3 runs on the TCU's clock: a session (and DTC setting off) ends on its own
        self._observe(t)
        return self.transport.step(t)

    @property
    def responses(self) -> int:
        return self.transport.responses

    # -- test results --------------------------------------------------------------------------------------
    def _snapshot(self, t: float) -> dict[str, float]:
        com = self.tcu.com
        return {
            "time_s": t,
            "sleeve_mm": float(com.value("GBX_SleevePosition", "SleevePosition", 0.0)),
            "cylinder1_bar": float(com.value("GBX_Pressures", "Cylinder1Pressure", 0.0)),
            "cylinder2_bar": float(com.value("GBX_Pressures", "Cylinder2Pressure", 0.0)),
            "output_rpm": float(com.value("GBX_Speeds", "OutputShaftSpeed", 0.0)),
            "target_gear_rpm": float(com.value("GBX_Speeds", "TargetGearSpeed", 0.0)),
            "state": int(self.tcu.controller.state),
        }

    def _report(self, code: FaultCode, failed: bool, t: float) -> None:
        if self._last.get(code) is failed:
            return
        self._last[code] = failed
        name = self.fault_name(code)
        if name in BY_FAULT:
            self.memory.report(name, failed, self._snapshot(t) if failed else None)

    def _observe(self, t: float) -> None:
        tcu = self.tcu
        ctl = tcu.controller
        ok = {
            "sleeve": tcu.sleeve_status == "OK",
            "pressure": tcu.pressure_status == "OK",
            "request": tcu.com.status("VEH_ShiftRequest", t) == "OK",
        }
        active = tcu.active_faults
        # every result below is a function of these: a tick that changed none of them reports nothing
        inputs = (*ok.values(), active, ctl.fault, ctl.state)
        if inputs == self._inputs_before:
            return
        self._inputs_before = inputs
        for code, source in INPUT_TESTS.items():
            if code in active:
                self._report(code, True, t)
            elif ok[source]:
                self._report(code, False, t)
        if ctl.fault != self._fault_before and ctl.fault not in (FaultCode.NONE, *INPUT_TESTS):
            self._last.pop(ctl.fault, None)
            self._report(ctl.fault, True, t)
        state = SyncState(ctl.state)
        if state == SyncState.ENGAGED and self._state_before != SyncState.ENGAGED:
            for code in (FaultCode.ENGAGEMENT_TIMEOUT, FaultCode.OVERRIDE_RETRIES_EXHAUSTED):
                self._report(code, False, t)
        if state == SyncState.IDLE and self._state_before == SyncState.DISENGAGING:
            self._report(FaultCode.DISENGAGEMENT_TIMEOUT, False, t)
        self._fault_before, self._state_before = ctl.fault, state

    def _reset(self) -> None:
        if SyncState(self.tcu.controller.state) in MOVING:
            raise Negative(CONDITIONS_NOT_CORRECT)
        self.restart()

    def attach(self, tcu) -> None:
        """Serve ``tcu`` from now on (the TCU started again): its monitors' results are reported afresh."""
        self.tcu = tcu
        self._last.clear()
        self._fault_before = FaultCode.NONE
        self._state_before = SyncState.IDLE
        self._inputs_before = None

    # -- calibration -------------------------------------------------------------------------------------
    def calibration(self) -> Calibration:
        """The calibration a start applies: the base one with the values written to NVM. Values that no
        longer fit (the TCU started with another calibration) are reported in ``memory.problem`` and
        dropped, never a failed start."""
        try:
            return recalibrated(self.base_calibration, self.memory.calibration, "calibration in NVM")
        except CalibrationError as exc:
            self.memory.problem = f"{exc}; the written calibration values are dropped"
            self.memory.calibration.clear()
            self.memory.save()
            return self.base_calibration

    def pending(self) -> int:
        """How many written values are not in effect yet (they apply at the next ECUReset or start)."""
        written = self.memory.calibration
        return sum(
            1
            for d in CALIBRATION_DIDS.values()
            if d.key in written and d.encode(written[d.key]) != d.encode(d.current(self.tcu.cal))
        )

    def _writer(self, d: CalibrationDid) -> Callable[[bytes], None]:
        def write(data: bytes) -> None:
            try:
                value = d.decode(data)
            except ValueError:
                raise Negative(INCORRECT_LENGTH) from None
            try:
                recalibrated(self.base_calibration, {**self.memory.calibration, d.key: value}, "written")
            except CalibrationError:
                raise Negative(REQUEST_OUT_OF_RANGE) from None  # out of range, or breaks a relation
            if not self.memory.write_calibration(d.key, value):
                raise Negative(GENERAL_PROGRAMMING_FAILURE)

        return write

    def _applying(self, d: CalibrationDid) -> Callable[[], bytes]:
        def read() -> bytes:
            written = self.memory.calibration
            return d.encode(written[d.key] if d.key in written else d.current(self.tcu.cal))

        return read

    # -- routines ------------------------------------------------------------------------------------------
    def _routines(self) -> dict[int, Callable[[int, bytes], bytes]]:
        """0x0201 test engagement, 0x0202 test disengagement: started when the sleeve is at rest (neutral,
        engaged, failed) and the vehicle asks for nothing; results: the state and the engagement time."""

        def routine(request: SyncRequest, allowed: tuple[SyncState, ...]) -> Callable[[int, bytes], bytes]:
            def run(sub: int, options: bytes) -> bytes:
                tcu = self.tcu
                ctl = tcu.controller
                if sub == START_ROUTINE:
                    vehicle = int(tcu.com.value("VEH_ShiftRequest", "SyncRequest", 0))
                    if SyncState(ctl.state) not in allowed or vehicle != SyncRequest.NONE:
                        raise Negative(CONDITIONS_NOT_CORRECT)
                    tcu.routine_request = request
                    return b""
                time_ms = (ctl.engagement_time_s or 0.0) * 1e3 if request == SyncRequest.ENGAGE else 0.0
                return bytes([int(ctl.state)]) + encode_value(">H", 1e2, time_ms)  # state, 0.01 ms

            return run

        rest = (SyncState.IDLE, SyncState.FAILED, SyncState.ENGAGED)
        return {
            0x0201: routine(SyncRequest.ENGAGE, (SyncState.IDLE, SyncState.FAILED)),
            0x0202: routine(SyncRequest.DISENGAGE, rest),
            0x0203: self._learn,
        }

    def _learn(self, sub: int, options: bytes) -> bytes:
        """0x0203 hub-contact position learn (:mod:`ecu.learn`): started in neutral (Idle), the sleeve signal
        good and the vehicle asking for nothing; results: status, ring and hub contact (µm), reason."""
        tcu = self.tcu
        if sub == START_ROUTINE:
            vehicle = int(tcu.com.value("VEH_ShiftRequest", "SyncRequest", 0))
            neutral = abs(float(tcu.com.value("GBX_SleevePosition", "SleevePosition", 0.0)))
            if (
                SyncState(tcu.controller.state) != SyncState.IDLE
                or vehicle != SyncRequest.NONE
                or tcu.sleeve_status != "OK"
                or neutral >= tcu.cal.neutral_window_mm
                or (tcu.learn is not None and tcu.learn.running)
            ):
                raise Negative(CONDITIONS_NOT_CORRECT)
            tcu.learn = PositionLearn(tcu.cal, self._now)
            return b""
        if tcu.learn is None:
            raise Negative(REQUEST_SEQUENCE_ERROR)  # results of a learn never started
        return tcu.learn.record()

    # -- data identifiers ------------------------------------------------------------------------------------
    def _dids(self) -> dict[int, Callable[[], bytes]]:
        def cal_id() -> bytes:  # the calibration in effect: 4 bytes of its hash
            return hashlib.sha256(repr(sorted(vars(self.tcu.cal).items())).encode()).digest()[:4]

        def live(key: str, fmt: str, scale: float) -> Callable[[], bytes]:
            return lambda: encode_value(fmt, scale, self._snapshot(self._now)[key])

        dids: dict[int, Callable[[], bytes]] = {
            did: live(key, fmt, scale) for did, key, fmt, scale in SNAPSHOT_DIDS
        }
        dids.update(
            {
                0xF187: lambda: PART_NUMBER,
                0xF189: lambda: SOFTWARE_VERSION,
                0xF1A0: cal_id,
                0x0107: lambda: struct.pack(">B", int(self.tcu.active_fault)),
                0x0108: lambda: struct.pack(
                    ">BBB",
                    min(255, sum(f["count"] for f in self.tcu.faults.values())),
                    min(255, self.tcu.controller.override_count),
                    min(255, self.tcu.controller.retries),
                ),
                PENDING_DID: lambda: struct.pack(">B", self.pending()),
            }
        )
        dids.update({did: self._applying(d) for did, d in CALIBRATION_DIDS.items()})
        return dids


#: every data identifier the TCU serves and its layout (struct formats), for a tester's decoding
DID_FORMATS = {
    **{did: fmt for did, _, fmt, _ in SNAPSHOT_DIDS},
    0xF187: f"{len(PART_NUMBER)}s",
    0xF189: f"{len(SOFTWARE_VERSION)}s",
    0xF1A0: ">I",
    0x0107: ">B",
    0x0108: ">BBB",
    PENDING_DID: ">B",
    **{did: d.fmt for did, d in CALIBRATION_DIDS.items()},
}
