"""The virtual TCU: COM layer + input monitoring + synchroniser state machine + strategy, with its tasks.

Pure and stepped with explicit time: the caller delivers decoded frames (``receive``) and calls
``tasks(t)`` on the fast-task grid; it gets back the frames to send as (message, signals) pairs.
The TCU knows the gearbox only through the bus signals of the DBC.

Input monitoring (fast task, every 1 ms): the sleeve position's E2E state and timeout (COM layer) and its
plausibility (range, and a jump faster than the sleeve can move), debounced, and against its cylinders (a
push where nothing holds the sleeve must move it: :mod:`ecu.single.stuck`); the cylinder pressures'
timeout and range; the shift request's timeout. A failed sleeve input while actuating → SafeState (both
solenoids off) until a new request. Pressure and request faults are reported, the engagement goes on.
Every fault is logged with its time, counted, and shown in TCU_SyncStatus.FaultCode while active.
"""

from __future__ import annotations

from dctsim.dbc import Codec, Decoded
from dctsim.dbc.codec import E2E_COUNTER_MODULO
from dctsim.ecu.calibration import Calibration
from dctsim.ecu.com import STATUS, ComLayer
from dctsim.ecu.controller import Command, SyncController
from dctsim.ecu.learn import PositionLearn
from dctsim.ecu.monitors import POSITION_LOST, Debounce, FaultCount, FaultLogEntry, FaultRecord
from dctsim.ecu.single.stuck import StuckSleeveMonitor
from dctsim.ecu.states import FaultCode, SyncRequest, SyncState
from dctsim.ecu.strategies import make_strategy

REQUESTS = frozenset(int(r) for r in SyncRequest)
INPUTS = ("GBX_SleevePosition", "GBX_Pressures", "GBX_Speeds", "VEH_ShiftRequest")
SLEEVE_FAULT = {
    **POSITION_LOST,
    "IMPLAUSIBLE": FaultCode.SLEEVE_IMPLAUSIBLE,
    "STUCK": FaultCode.SLEEVE_POSITION_STUCK,
}


class Tcu:
    def __init__(self, strategy: str, cal: Calibration, codec: Codec):
        self.cal = cal
        self.codec = codec
        self.strategy = make_strategy(strategy, cal)
        self.controller = SyncController(self.strategy, cal)
        self.com = ComLayer.for_inputs(codec, INPUTS, cal)
        self.command = Command()
        self._fast_tick = 0
        self._sent: tuple | None = None  # (SyncState, FaultCode) of the last status sent
        self._ticks_per_slow = cal.slow_period_ms // cal.fast_period_ms  # a whole multiple (calibration)
        self._sleeve_implausible = Debounce(cal.plausibility_debounce)
        self._pressure_implausible = Debounce(cal.plausibility_debounce)
        self.stuck = StuckSleeveMonitor(cal, codec.period_s("GBX_SleevePosition") * 1e3)
        self._position_seen: float | None = None  # mm, the position the input monitors passed this tick
        self._seen_sleeve: float | None = None  # s: arrival of the sleeve sample the stuck check last judged
        self._velocity_sample: float | None = None  # s: arrival of the sample the controller last took
        self._pressure_fresh_s = 2 * codec.period_s("GBX_Pressures")
        self._last_plausible: float | None = None  # mm, the last plausible sleeve sample
        self._sample_plausible = True
        self._cycles_since_plausible = 0
        self._last_counter: int | None = None
        self._sleeve_cycle_s = codec.period_s("GBX_SleevePosition")
        self._seen_pressure: float | None = None
        self.sleeve_status = "INIT"
        self.pressure_status = "INIT"
        #: every fault occurrence (rising edge): counted per fault, and logged
        self.record = FaultRecord()
        self._active: set[FaultCode] = set()
        #: a request from a diagnostic routine, in place of the vehicle's until the controller has taken it
        self.routine_request: SyncRequest | None = None
        #: the position learn a tester started (the latest; it commands the solenoids while it runs)
        self.learn: PositionLearn | None = None

    def carry_history(self, before: Tcu) -> None:
        """After a restart: what the TCU ``before`` recorded (requests, faults, fault log) goes on here — the
        rig's record of the run, not the ECU's memory."""
        self.record = before.record
        self.controller.records = before.controller.records

    def receive(self, frame: Decoded, t: float) -> None:
        if self.com.receive(frame, t) and frame.name == "GBX_SleevePosition":
            self._judge_sleeve(frame)

    def _judge_sleeve(self, frame: Decoded) -> None:
        """Plausibility of one accepted sleeve sample: in range, and no farther from the last plausible sample
        than the sleeve can move in the time between them — counted in sensor cycles from the alive counter,
        so that frames bunched or spread by the bus do not look like jumps."""
        cal = self.cal
        x = frame.signals["SleevePosition"]
        if self._last_counter is not None and frame.counter is not None:
            self._cycles_since_plausible += (frame.counter - self._last_counter) % E2E_COUNTER_MODULO
        self._last_counter = frame.counter
        bad = not cal.position_min_mm <= x <= cal.position_max_mm
        if not bad and self._last_plausible is not None:
            elapsed = max(1, self._cycles_since_plausible) * self._sleeve_cycle_s
            bad = abs(x - self._last_plausible) / elapsed > cal.max_speed_mm_s
        self._sleeve_implausible.sample(bad)
        self._sample_plausible = not bad
        if not bad:
            self._last_plausible = x
            self._cycles_since_plausible = 0

    # -- input monitoring ---------------------------------------------------------------------------
    def _sleeve_position(self, t: float) -> float | None:
        """The sleeve position to control with (mm), or None; sets ``sleeve_status``."""
        self._position_seen = None
        status = self.com.status("GBX_SleevePosition", t)
        if status != "OK":
            self.sleeve_status = status
            return None
        if self._sleeve_implausible.active:
            self.sleeve_status = "IMPLAUSIBLE"
            return None
        self.sleeve_status = "OK"
        # while an implausible sample is being debounced, control with the last plausible one
        self._position_seen = (
            self.com.value("GBX_SleevePosition", "SleevePosition")
            if self._sample_plausible
            else self._last_plausible
        )
        return self._position_seen

    def _monitor(self, t: float) -> None:
        """The input faults active this tick; the stuck-sleeve check turns ``sleeve_status`` to STUCK."""
        cal = self.cal
        active = set()
        status = self.com.status("GBX_Pressures", t)
        if status == "OK":
            arrived = self.com.inputs["GBX_Pressures"].last_valid_s
            if arrived != self._seen_pressure:  # judge each new sample once
                self._seen_pressure = arrived
                p1 = self.com.value("GBX_Pressures", "Cylinder1Pressure")
                p2 = self.com.value("GBX_Pressures", "Cylinder2Pressure")
                self._pressure_implausible.sample(
                    not all(cal.pressure_min_bar <= p <= cal.pressure_max_bar for p in (p1, p2))
                )
            if self._pressure_implausible.active:
                status = "IMPLAUSIBLE"
                active.add(FaultCode.PRESSURE_IMPLAUSIBLE)
        elif status == "TIMEOUT":
            active.add(FaultCode.PRESSURE_SIGNAL_TIMEOUT)
        self.pressure_status = status
        self._check_stuck(t, status == "OK")
        if self.stuck.active and self.sleeve_status == "OK":
            self.sleeve_status = "STUCK"
        if self.sleeve_status in SLEEVE_FAULT:
            active.add(SLEEVE_FAULT[self.sleeve_status])
        if self.com.status("VEH_ShiftRequest", t) == "TIMEOUT":
            active.add(FaultCode.REQUEST_TIMEOUT)
        for code in active - self._active:  # rising edges: one occurrence each
            self.record.occurred(t, code.name, SyncState(self.controller.state).name)
        self._active = active

    def _check_stuck(self, t: float, pressures_ok: bool) -> None:
        """The stuck-sleeve check, on each new sleeve sample, with the pressures if fresh."""
        arrived = self.com.inputs["GBX_SleevePosition"].last_valid_s
        if arrived is None or arrived == self._seen_sleeve:
            return
        self._seen_sleeve = arrived
        pressure_at = self.com.inputs["GBX_Pressures"].last_valid_s
        if pressures_ok and pressure_at is not None and t - pressure_at <= self._pressure_fresh_s:
            active = self.com.value("GBX_Pressures", "Cylinder1Pressure")
            idle = self.com.value("GBX_Pressures", "Cylinder2Pressure")
            self.stuck.sample(self._position_seen, active, idle)
        else:
            self.stuck.sample(self._position_seen, None, None)

    def _log_controller_fault(self, before: FaultCode, t: float) -> None:
        ctl = self.controller
        if ctl.fault != before and ctl.fault not in (FaultCode.NONE,) and ctl.fault not in self._active:
            self.record.occurred(t, ctl.fault.name, SyncState(ctl.state).name)

    # -- tasks --------------------------------------------------------------------------------------
    def tasks(self, t: float) -> list[tuple[str, dict]]:
        """Run the tasks due at ``t`` (s): the fast task always, the slow task every slow period."""
        out = []
        position = self._sleeve_position(t)
        self._monitor(t)
        if self.sleeve_status == "STUCK":
            position = None  # a position that does not follow the cylinders is no position to control with
        raw_request = int(self.com.value("VEH_ShiftRequest", "SyncRequest", 0))
        # a DBC whose value table is wider than the TCU's requests: an unknown one asks for nothing
        request = SyncRequest(raw_request) if raw_request in REQUESTS else SyncRequest.NONE
        if FaultCode.REQUEST_TIMEOUT in self._active:
            request = self.controller.last_request  # the requester is gone: no new request edge
        if self.routine_request is not None:  # a tester's routine (test engagement, disengagement)
            request = self.routine_request
        ctl = self.controller
        before = ctl.fault
        if self.learn is not None and self.learn.running:  # a workshop routine drives the sleeve
            if request != SyncRequest.NONE:
                self.learn.abort("vehicle request")  # back to neutral first, then the request is served
            self.command = self.learn.step(t, position)
        else:
            arrived = self.com.inputs["GBX_SleevePosition"].last_valid_s
            fresh, self._velocity_sample = arrived != self._velocity_sample, arrived
            self.command = ctl.fast_task(t, position, request, SLEEVE_FAULT.get(self.sleeve_status), fresh)
        if self.routine_request is not None and ctl.last_request == self.routine_request:
            self.routine_request = None  # taken (an edge): the vehicle's request applies again
        self._log_controller_fault(before, t)
        out.append(
            (
                "TCU_SyncCmd",
                {
                    "ActiveSolenoid": int(self.command.active),
                    "IdleSolenoid": int(self.command.idle),
                    "ExcitationEngage": int(self.command.excitation),
                },
            )
        )
        # cyclic in the slow task, and at once when the state or the fault changes (production "cyclic and
        # on change"): the requester hears of Engaged / Failed within the tick, not up to 10 ms later
        now = (ctl.state, self.active_fault)
        if self._fast_tick % self._ticks_per_slow == 0 or now != self._sent:
            out.append(("TCU_SyncStatus", self.status_signals()))
            self._sent = now
        self._fast_tick += 1
        return out

    @property
    def faults(self) -> dict[str, FaultCount]:
        """Fault → {"count", "first_s", "last_s"}."""
        return self.record.counts

    @property
    def fault_log(self) -> list[FaultLogEntry]:
        """One entry per fault occurrence (rising edge)."""
        return list(self.record.log)

    @property
    def active_faults(self) -> frozenset[FaultCode]:
        """The input faults active now (the monitors' latest results)."""
        return frozenset(self._active)

    @property
    def active_fault(self) -> FaultCode:
        """The fault shown in FaultCode: an active input fault, else what ended the last request."""
        if self._active:
            return min(self._active)
        return self.controller.fault

    def status_signals(self) -> dict:
        ctl = self.controller
        eng_ms = (ctl.engagement_time_s or 0.0) * 1e3
        return {
            "SyncState": int(ctl.state),
            "OverrideCount": min(ctl.override_count, 15),
            "EngagementTime": min(round(eng_ms, 2), 655.35),
            "FaultCode": int(self.active_fault),
            "Strategy": self.strategy.code,
            "SleeveInputStatus": STATUS[self.sleeve_status],
            "PressureInputStatus": STATUS[self.pressure_status],
            "RetryCount": min(ctl.retries, 15),
            "ServedRequest": int(ctl.last_request),
            "FaultOccurrences": min(self.record.total, 255),
        }

    @property
    def state(self) -> SyncState:
        return self.controller.state

    @property
    def fault(self) -> FaultCode:
        return self.controller.fault
