"""Strategy and state-machine tests on synthetic sensed positions (the TCU sees nothing else)."""

import pytest

from dctsim.ecu import FaultCode, SyncRequest, SyncState, load_calibration
from dctsim.ecu.controller import SyncController
from dctsim.ecu.strategies import make_strategy
from dctsim.ground.errors import StrategyError


def _drive(strategy, positions_mm, cal=None):
    cal = cal or load_calibration()
    ctl = SyncController(make_strategy(strategy, cal), cal)
    out = []
    for k, x in enumerate(positions_mm):
        cmd = ctl.fast_task(k * 1e-3, x, SyncRequest.ENGAGE)
        out.append((ctl.state, cmd))
    return ctl, out


def _ramp(x0, x1, n):
    return [x0 + (x1 - x0) * i / (n - 1) for i in range(n)]


def test_open_loop_holds_active_until_engaged():
    cal = load_calibration()
    path = _ramp(0, 9.0, 40)
    ctl, out = _drive("open-loop", path, cal)
    assert all(
        cmd.active and not cmd.idle for x, (state, cmd) in zip(path, out, strict=True) if x < cal.engaged_mm
    )
    assert ctl.state == SyncState.ENGAGED and not out[-1][1].active
    assert ctl.engagement_time_s is not None


def test_override_not_fired_while_sleeve_keeps_moving_in_zone():
    ctl, out = _drive("sleeve-override", _ramp(0, 8.5, 60))
    assert ctl.override_count == 0 and not any(cmd.idle for _, cmd in out)


def test_override_fires_on_reversal_in_zone_and_retracts_then_reengages():
    cal = load_calibration()
    zone, back = (
        cal.hub_zone_mm,
        cal.hub_zone_mm - cal.retract_margin_mm - 0.1,
    )  # just past the retract target
    path = (
        _ramp(0, zone + 0.8, 30)
        + _ramp(zone + 0.8, zone + 0.5, 4)
        + _ramp(zone + 0.5, back, 10)
        + _ramp(back, 9.0, 20)
    )
    ctl, out = _drive("sleeve-override", path, cal)
    states = [s for s, _ in out]
    first = states.index(SyncState.OVERRIDE_RETRACT)
    assert 30 <= first <= 33  # within a sample or two of the reversal
    assert out[first][1].idle and not out[first][1].active
    assert SyncState.ENGAGING in states[first:] and ctl.override_count == 1
    assert ctl.state == SyncState.ENGAGED


def test_the_retreat_switches_back_on_the_sleeves_predicted_stop():
    """The sleeve goes on back while the valves turn round: the override re-engages when position + velocity ×
    override.retract_lead_ms reaches the target (X_C − 0.6 mm), not when the position does — so a fast retreat
    is turned round early enough to stop near its target, a slow one where it is."""
    cal = load_calibration()
    zone, target = cal.hub_zone_mm, cal.hub_zone_mm - cal.retract_margin_mm
    fast = -350.0  # mm/s, as the ideal push-back throws the sleeve back
    retreat = _crawl(zone + 0.3, fast, 8)
    path = _ramp(0, zone + 0.8, 30) + _ramp(zone + 0.8, zone + 0.3, 4) + retreat
    _, out = _drive("sleeve-override", path, cal)
    states = [s for s, _ in out]
    first = states.index(SyncState.OVERRIDE_RETRACT)
    back = next(k for k in range(first, len(states)) if states[k] == SyncState.ENGAGING)
    lead = cal.retract_lead_ms * 1e-3

    def stop(k):  # the frame's position plus its own velocity × the lead (1 ms frames)
        return path[k] + (path[k] - path[k - 1]) / 1e-3 * lead

    assert out[back][1].active and path[back] > target  # turned round before the target is reached …
    assert stop(back) <= target < stop(back - 1)  # … the first frame whose predicted stop is there
    lazy = load_calibration(overrides={"override.retract_lead_ms": 0.0})  # on position alone
    _, out = _drive("sleeve-override", path, lazy)
    states = [s for s, _ in out]
    assert path[states.index(SyncState.ENGAGING, first)] <= target


def _crawl(x0, speed_mm_s, n):
    """``n`` frames from ``x0`` onwards at ``speed_mm_s`` (1 ms frames)."""
    return [x0 + speed_mm_s * 1e-3 * (k + 1) for k in range(n)]


def test_override_fires_on_stop_in_zone():
    cal = load_calibration()
    x0 = cal.hub_zone_mm + 0.3
    path = _ramp(0, x0, 30) + _crawl(x0, 0.5 * cal.stop_speed_mm_s, cal.stop_hold_ms + 5)
    ctl, out = _drive("sleeve-override", path, cal)
    assert ctl.override_count == 1
    first = [s for s, _ in out].index(SyncState.OVERRIDE_RETRACT)
    assert 30 <= first <= 30 + cal.stop_hold_ms + cal.velocity_span_ms  # the stall's first frames
    assert out[first][1].idle and not out[first][1].active


def test_override_ignores_slowing_above_stop_speed_and_stops_outside_zone():
    cal = load_calibration()
    x0 = cal.hub_zone_mm + 0.1
    slow = _ramp(0, x0, 30) + _crawl(x0, 1.5 * cal.stop_speed_mm_s, 40)  # slowed in the zone, never stopped
    ctl, _ = _drive("sleeve-override", slow, cal)
    assert ctl.override_count == 0
    tips = cal.hub_zone_mm - 0.05  # resting tip-on-tip, short of the zone, then a small bounce
    tip_on_tip = _ramp(0, tips, 30) + [tips] * 20 + _ramp(tips, tips - 0.03, 3) + _ramp(tips - 0.03, 9.0, 20)
    ctl, _ = _drive("sleeve-override", tip_on_tip, cal)
    assert ctl.override_count == 0
    blocked_at_ring = _ramp(0, 2.5, 10) + [2.5] * 50 + _ramp(2.5, 2.3, 5)  # stop and reversal below the zone
    ctl, _ = _drive("sleeve-override", blocked_at_ring, cal)
    assert ctl.override_count == 0


@pytest.mark.parametrize("hold", [2, 4])
def test_a_stop_shorter_than_the_hold_is_ignored_and_one_as_long_fires(hold):
    cal = load_calibration(overrides={"override.stop_hold_ms": hold})
    x0 = cal.hub_zone_mm + 0.4
    for frames_at_rest, fires in ((hold, 0), (hold + 1, 1)):  # n frames at rest span n − 1 ms
        path = _ramp(0, x0, 30) + [x0] * (frames_at_rest - 1) + _ramp(x0, 9, 10)
        ctl, _ = _drive("sleeve-override", path, cal)
        assert ctl.override_count == fires, frames_at_rest


@pytest.mark.parametrize("retries", [None, 3])
def test_override_retries_are_bounded(retries):
    cal = load_calibration(None, {} if retries is None else {"override.max_retries": retries})
    low, high = (
        cal.hub_zone_mm - cal.retract_margin_mm - 0.3,
        cal.hub_zone_mm + 1.0,
    )  # past the retract target
    bounce = _ramp(low, high, 6) + _ramp(high, low, 6)
    ctl, _ = _drive("sleeve-override", _ramp(0, low, 10) + bounce * 10, cal)
    assert ctl.override_count == cal.max_retries == (retries or 1)


def test_excitation_rises_when_sleeve_enters_zone_and_falls_when_engaged():
    cal = load_calibration()
    path = _ramp(0, 9.0, 50)
    _, out = _drive("excitation-trigger", path, cal)
    on = [cmd.excitation for _, cmd in out]
    first = on.index(True)
    assert path[first] >= cal.excitation_trigger_mm > path[first - 1]
    last = max(i for i, value in enumerate(on) if value)
    assert all(on[first : last + 1]) and not any(on[last + 1 :])  # on through the zone, off once engaged
    assert path[last] < cal.engaged_mm <= path[last + 1]


def test_excitation_stays_in_when_the_chamfer_throws_the_sleeve_back_below_the_trigger():
    cal = load_calibration()
    trig = cal.excitation_trigger_mm
    path = _ramp(0, trig + 0.3, 30) + _ramp(trig + 0.3, trig - 0.2, 5) + _ramp(trig - 0.2, 9.0, 20)
    _, out = _drive("excitation-trigger", path, cal)
    on = [cmd.excitation for _, cmd in out]
    first = on.index(True)
    back_below = [i for i in range(first, len(path)) if path[i] < trig]
    assert back_below and all(on[i] for i in back_below)  # latched: no chatter of the inertia step
    assert not on[-1] and out[-1][0] == SyncState.ENGAGED


def test_engagement_timeout_fails_safely():
    cal = load_calibration(overrides={"monitoring.engagement_retries": 0})
    ctl, out = _drive("open-loop", [2.5] * (cal.engagement_timeout_ms + 5), cal)
    assert ctl.state == SyncState.FAILED and not out[-1][1].active and not out[-1][1].idle
    assert ctl.fault == FaultCode.ENGAGEMENT_TIMEOUT


def test_a_timed_out_engagement_is_retried_from_neutral_then_fails_and_says_so():
    cal = load_calibration()
    assert cal.engagement_retries == 1
    ctl = SyncController(make_strategy("open-loop", cal), cal)
    timeout = cal.engagement_timeout_ms
    states = []
    for k in range(3 * timeout):
        x = 7.0 if k <= timeout + 5 else (0.1 if k < timeout + 40 else 7.0)  # stuck in the hub; neutral after
        cmd = ctl.fast_task(k * 1e-3, x, SyncRequest.ENGAGE)
        states.append((ctl.state, cmd))
    first_retract = next(i for i, (s, _) in enumerate(states) if s == SyncState.DISENGAGING)
    assert first_retract == timeout + 1 and states[first_retract][1].idle  # pushed back first
    again = next(i for i, (s, _) in enumerate(states) if i > first_retract and s == SyncState.ENGAGING)
    assert states[again][1].active and ctl.retries == 1
    assert ctl.state == SyncState.FAILED and ctl.fault == FaultCode.ENGAGEMENT_TIMEOUT
    failed_at = next(i for i, (s, _) in enumerate(states) if s == SyncState.FAILED)
    assert failed_at == again + timeout + 1  # the second attempt had its own full timeout
    assert ctl.records[-1]["state"] == "FAILED" and ctl.records[-1]["retries"] == 1


def test_lost_sleeve_signal_goes_to_safe_state():
    cal = load_calibration()
    ctl = SyncController(make_strategy("open-loop", cal), cal)
    ctl.fast_task(0.0, 0.0, SyncRequest.ENGAGE)
    cmd = ctl.fast_task(0.001, None, SyncRequest.ENGAGE, FaultCode.SLEEVE_SIGNAL_TIMEOUT)
    assert (
        ctl.state == SyncState.SAFE_STATE and not cmd.active and ctl.fault == FaultCode.SLEEVE_SIGNAL_TIMEOUT
    )


def test_engage_request_waits_for_a_valid_sleeve_position():
    """At start-up the request can arrive before the first sensor frame: the TCU waits, it does not fault."""
    cal = load_calibration()
    ctl = SyncController(make_strategy("open-loop", cal), cal)
    for k in range(3):
        cmd = ctl.fast_task(k * 1e-3, None, SyncRequest.ENGAGE)
        assert ctl.state == SyncState.IDLE and not cmd.active
    cmd = ctl.fast_task(0.003, 0.0, SyncRequest.ENGAGE)
    assert ctl.state == SyncState.ENGAGING and cmd.active and ctl.request_time == 0.003


def test_unknown_strategy():
    with pytest.raises(StrategyError, match="unknown strategy"):
        make_strategy("magic", load_calibration())


def test_safe_state_is_latched_until_a_new_request_with_the_input_healed():
    cal = load_calibration()
    ctl = SyncController(make_strategy("open-loop", cal), cal)
    ctl.fast_task(0.000, 1.0, SyncRequest.ENGAGE)
    ctl.fast_task(0.001, None, SyncRequest.ENGAGE, FaultCode.SLEEVE_SIGNAL_E2E)
    assert ctl.state == SyncState.SAFE_STATE
    cmd = ctl.fast_task(0.002, 1.0, SyncRequest.ENGAGE)  # input back, same request: stays safe
    assert ctl.state == SyncState.SAFE_STATE and not cmd.active and not cmd.idle
    ctl.fast_task(0.003, None, SyncRequest.DISENGAGE, FaultCode.SLEEVE_SIGNAL_E2E)  # new request, input bad:
    assert ctl.state == SyncState.SAFE_STATE  # waits
    cmd = ctl.fast_task(0.004, 6.0, SyncRequest.DISENGAGE)  # healed: the pending request is served
    assert ctl.state == SyncState.DISENGAGING and cmd.idle
