"""The synchroniser state machine of the TCU's 1 ms fast task.

Input: the sensed sleeve position (mm) and the shift request; output: the solenoid and excitation
command. The strategy (ecu.strategies) decides what happens in the hub-contact zone.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import TypedDict

from dctsim.ecu.calibration import Calibration
from dctsim.ecu.clock import elapsed_us
from dctsim.ecu.monitors import BoundedLog
from dctsim.ecu.states import FaultCode, SyncRequest, SyncState


@dataclass(frozen=True)
class Command:
    active: bool = False
    idle: bool = False
    excitation: bool = False


RELEASED = Command()  # both solenoids off, no excitation
#: the states in which, with no new request and no request open, a tick changes nothing
RESTING = frozenset({SyncState.IDLE, SyncState.ENGAGED, SyncState.FAILED, SyncState.SAFE_STATE})


class RequestRecord(TypedDict, total=False):
    """One request the TCU served: what, when (s), and how it ended (state and fault names, overrides and
    retries of an engagement, the TCU's own engagement time in s). ``completed_s`` is absent while open."""

    request: str
    requested_s: float
    completed_s: float
    state: str
    fault: str
    overrides: int | None
    retries: int | None
    engagement_time_s: float | None
    gear: str  # the whole gearbox: the gear the rail's request was for


class SyncController:
    def __init__(self, strategy, cal: Calibration):
        self.strategy = strategy
        self.cal = cal
        self.state = SyncState.IDLE
        self.fault = FaultCode.NONE
        self.override_count = 0
        self.position_mm: float | None = None
        self.velocity_mm_s: float | None = None
        self.request_time: float | None = None
        self.engagement_time_s: float | None = None
        self._last_request = SyncRequest.NONE
        span = cal.velocity_span_ms // cal.fast_period_ms  # a whole multiple (calibration)
        self._history: deque = deque(maxlen=span + 1)
        #: one record per request served: request, requested_s, completed_s, state, fault, overrides, …
        self.records: BoundedLog[RequestRecord] = BoundedLog()
        self._disengage_time = 0.0  # s: when the current disengagement began (set before DISENGAGING)
        self._stopped_since: float | None = None  # disengaging: sleeve standing still since (s)
        self._kick: tuple[float, bool] | None = None  # a push towards neutral: (since s, by the active side)
        self.retries = 0  # engagement attempts repeated after a timeout, this request
        self._attempt_start = 0.0  # s: when the current engagement attempt began (set before ENGAGING)

    def reframe(self) -> None:
        """The position's frame has turned round (a double-sided rail now works towards its other gear):
        the velocity estimate starts afresh."""
        self._history.clear()
        self.velocity_mm_s = None

    @property
    def last_request(self) -> SyncRequest:
        """The request last acted on (held as it is when the requester's frames are lost)."""
        return self._last_request

    def _estimate_velocity(self, t: float, position_mm: float | None, fresh: bool = True) -> None:
        """Sleeve velocity, mm/s, as a finite difference over ``velocity_span_ms`` of sensed positions, each
        taken when it arrived (``fresh``: a new sample this tick). A tick without a new sample keeps the
        estimate: in real time a late frame is no stop of the sleeve (its position repeated would read 0)."""
        self.position_mm = position_mm
        if position_mm is None:
            self._history.clear()
            self.velocity_mm_s = None
            return
        if not fresh and self._history:
            return
        self._history.append((t, position_mm))
        if len(self._history) < 2:
            self.velocity_mm_s = None
            return
        (t0, x0), (t1, x1) = self._history[0], self._history[-1]
        self.velocity_mm_s = (x1 - x0) / (t1 - t0)

    def _start_engagement(self, t: float) -> None:
        self.state = SyncState.ENGAGING
        self.fault = FaultCode.NONE
        self.override_count = 0
        self.request_time = t
        self._attempt_start = t
        self.retries = 0
        self.engagement_time_s = None
        self.strategy.reset()
        self._open_record("engage", t)

    def _retry_engagement(self, t: float) -> None:
        """After a timed-out attempt: back to neutral first (DISENGAGING), then engage again. The fault is
        reported from now on (a retried engagement is a diagnosed event). The engage request's record stays
        open: disengaging under it is what makes the return to neutral a retry."""
        self.retries += 1
        self.fault = FaultCode.ENGAGEMENT_TIMEOUT
        self.state = SyncState.DISENGAGING
        self._disengage_time = t
        self._stopped_since = None
        self._kick = None

    def _start_disengagement(self, t: float) -> None:
        self.state = SyncState.DISENGAGING
        self.fault = FaultCode.NONE
        self._disengage_time = t
        self._stopped_since = None
        self._kick = None
        self._open_record("disengage", t)

    def _serving_engage(self) -> bool:
        """True while the request being served (the open record) is an engagement."""
        return (
            bool(self.records)
            and "completed_s" not in self.records[-1]
            and self.records[-1]["request"] == "engage"
        )

    def _open_record(self, request: str, t: float) -> None:
        if self.records and "completed_s" not in self.records[-1]:
            self.records[-1]["completed_s"] = t
            self.records[-1]["state"] = "Superseded"
        self.records.append({"request": request, "requested_s": t})

    def _close_record(self, t: float) -> None:
        """Close the open record once its request has reached an end state."""
        if not self.records or "completed_s" in self.records[-1]:
            return
        rec = self.records[-1]
        ends = (SyncState.ENGAGED,) if rec["request"] == "engage" else (SyncState.IDLE,)
        if self.state in ends or self.state in (SyncState.FAILED, SyncState.SAFE_STATE):
            engage = rec["request"] == "engage"
            rec["completed_s"] = t
            rec["state"] = SyncState(self.state).name
            rec["fault"] = FaultCode(self.fault).name
            rec["overrides"] = self.override_count if engage else None
            rec["retries"] = self.retries if engage else None
            rec["engagement_time_s"] = self.engagement_time_s if engage else None

    def _disengage_command(self, t: float, x: float) -> Command:
        """Back to neutral (production practice): idle cylinder on until the sleeve is out of the gear
        (``release_mm``), then both off so the detent catches it; a sleeve standing still outside the
        neutral window gets a ``kick_ms`` push towards neutral."""
        cal = self.cal
        if x > cal.disengage_release_mm:
            return Command(idle=True)
        if self._kick is not None and elapsed_us(t, self._kick[0]) < cal.disengage_kick_ms * 1000:
            by_active = self._kick[1]
            return Command(active=by_active, idle=not by_active)
        v = self.velocity_mm_s
        if abs(x) >= cal.neutral_window_mm and v is not None and abs(v) < cal.rest_speed_mm_s:
            if self._stopped_since is None:
                self._stopped_since = t
            if elapsed_us(t, self._stopped_since) >= cal.rest_hold_ms * 1000:
                self._stopped_since = None
                by_active = x < 0.0  # short of neutral on the idle side: the active cylinder pushes
                self._kick = (t, by_active)
                return Command(active=by_active, idle=not by_active)
        else:
            self._stopped_since = None
        return Command()

    def fast_task(
        self,
        t: float,
        position_mm: float | None,
        request: SyncRequest,
        input_fault: FaultCode | None = None,
        fresh: bool = True,
    ) -> Command:
        """One 1 ms step at time ``t`` (s). ``position_mm`` None = no valid sleeve position; ``input_fault``:
        why not, once the sleeve input has failed (timeout, E2E, implausible) rather than not yet arrived;
        ``fresh``: the position is a sample that arrived since the last step (else the last one, held)."""
        cal = self.cal
        self._estimate_velocity(t, position_mm, fresh)
        if (
            request == self._last_request
            and self.state in RESTING
            and (not self.records or "completed_s" in self.records[-1])
        ):
            return RELEASED  # nothing to act on, nothing to time, nothing to close: what the steps below give
        if request != self._last_request:  # act on request edges
            pending = False
            # a new request also leaves SafeState/Failed, once the sleeve input is valid again (healed)
            if request == SyncRequest.ENGAGE and self.state in (
                SyncState.IDLE,
                SyncState.FAILED,
                SyncState.DISENGAGING,
                SyncState.SAFE_STATE,
            ):
                if position_mm is None:
                    pending = True  # precondition: a valid sleeve position (e.g. at start-up); wait for it
                else:
                    self._start_engagement(t)
            elif request == SyncRequest.DISENGAGE:
                if position_mm is None:
                    pending = True
                else:
                    self._start_disengagement(t)
            if not pending:
                self._last_request = request

        engaging = self.state in (SyncState.ENGAGING, SyncState.HUB_ZONE, SyncState.OVERRIDE_RETRACT)
        if (engaging or self.state == SyncState.DISENGAGING) and input_fault is not None:
            # the sleeve input failed while actuating: both solenoids off, until a new request
            self.state, self.fault = SyncState.SAFE_STATE, input_fault
        elif engaging and elapsed_us(t, self._attempt_start) > cal.engagement_timeout_ms * 1000:
            if self.retries < cal.engagement_retries:
                self._retry_engagement(t)
            else:
                self.state, self.fault = SyncState.FAILED, FaultCode.ENGAGEMENT_TIMEOUT
        elif (
            self.state == SyncState.DISENGAGING
            and elapsed_us(t, self._disengage_time) > cal.disengagement_timeout_ms * 1000
        ):
            self.state, self.fault = SyncState.FAILED, FaultCode.DISENGAGEMENT_TIMEOUT

        x = position_mm
        state = self.state
        if state == SyncState.ENGAGING and x is not None and x >= cal.hub_zone_mm:
            state = SyncState.HUB_ZONE
        if state == SyncState.HUB_ZONE and x is not None:
            if x >= cal.engaged_mm:
                state = SyncState.ENGAGED
                assert self.request_time is not None  # set with ENGAGING
                self.engagement_time_s = t - self.request_time
            elif x < cal.hub_zone_mm:
                state = SyncState.ENGAGING
            else:
                state = self.strategy.in_hub_zone(self, t)
        elif state == SyncState.OVERRIDE_RETRACT and x is not None:
            backward = min(self.velocity_mm_s or 0.0, 0.0)  # mm/s
            # where the sleeve stops: it goes on back while the valves turn round (override.retract_lead_ms)
            if x + backward * cal.retract_lead_ms * 1e-3 <= cal.hub_zone_mm - cal.retract_margin_mm:
                state = SyncState.ENGAGING  # hub clear: re-engage
        elif (
            state == SyncState.DISENGAGING
            and x is not None
            and abs(x) < cal.neutral_window_mm
            and self.velocity_mm_s is not None
            and abs(self.velocity_mm_s) < cal.rest_speed_mm_s
        ):
            state = SyncState.IDLE  # in neutral and at rest: the detent holds it
            if self._serving_engage():  # back in neutral after a timed-out attempt: the next attempt
                state = SyncState.ENGAGING
                self._attempt_start = t
                self.strategy.reset()
        self.state = state
        self._close_record(t)

        if state in (SyncState.ENGAGING, SyncState.HUB_ZONE):
            return Command(active=True, excitation=self.strategy.excitation(self))
        if state == SyncState.OVERRIDE_RETRACT:
            return Command(idle=True)
        if state == SyncState.DISENGAGING and x is not None:
            return self._disengage_command(t, x)
        return Command()
