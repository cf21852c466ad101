"""What the documentation promises of the shipped calibration and DBC, checked against numbers written here
(from the README, docs/calibration.md and the DBC), never against the code's own constants."""

import math

import pytest

from dctsim.dbc import Codec
from dctsim.dbc.e2e import OK_SOME_LOST, WRONG_SEQUENCE
from dctsim.ecu import FaultCode, SyncRequest, SyncState, load_calibration
from dctsim.ecu.controller import SyncController
from dctsim.ecu.single.tcu import Tcu
from dctsim.ecu.strategies import make_strategy

CODEC = Codec()

#: the shipped calibration as the README and docs/calibration.md state it
DOCUMENTED = {
    "fast_period_ms": 1,
    "slow_period_ms": 10,
    "hub_zone_mm": 5.9,  # X_C + 0.1 mm, past the chamfer tips
    "excitation_trigger_mm": 5.7,  # X_C − 0.1 mm
    "engaged_mm": 8.6,  # full travel − 0.2 mm
    "velocity_span_ms": 1,
    "stop_speed_mm_s": 25.0,
    "stop_hold_ms": 0,
    "reversal_speed_mm_s": 2.0,
    "retract_margin_mm": 0.7,
    "max_retries": 1,
    "disengage_release_mm": 5.0,
    "engagement_timeout_ms": 500,
    "engagement_retries": 1,
    "disengagement_timeout_ms": 300,
    "input_timeout_cycles": 5,
    "e2e_max_delta": 2,
    "e2e_error_debounce": 3,
    "e2e_ok_debounce": 3,
    "position_min_mm": -10.0,
    "position_max_mm": 10.0,
    "max_speed_mm_s": 3000.0,
    "pressure_min_bar": -1.05,
    "pressure_max_bar": 100.5,
    "plausibility_debounce": 2,
}


@pytest.mark.parametrize("name, value", sorted(DOCUMENTED.items()))
def test_the_shipped_calibration_is_the_documented_one(name, value):
    assert getattr(load_calibration(), name) == pytest.approx(value, abs=1e-12)


def _sleeve(counter, t, tcu, position=1.0):
    data = CODEC.encode("GBX_SleevePosition", {"SleevePosition": position}, counter=counter)
    tcu.receive(CODEC.decode_message("GBX_SleevePosition", data), t)


def test_a_counter_jump_of_two_is_accepted_and_of_three_is_a_wrong_sequence():
    """One lost frame is tolerated (jump of 2), two lost are not (jump of 3): README, Faults."""
    tcu = Tcu("open-loop", load_calibration(), CODEC)
    for k in range(4):
        _sleeve(k, k * 1e-3, tcu)
    _sleeve(5, 4e-3, tcu)  # 3 → 5: one frame lost
    _sleeve(8, 5e-3, tcu)  # 5 → 8: two frames lost
    counts = tcu.com.counters()["GBX_SleevePosition"]
    assert counts[OK_SOME_LOST] == 1 and counts[WRONG_SEQUENCE] == 1


def test_the_sleeve_input_times_out_after_exactly_five_of_its_cycles():
    """5 × the DBC's 1 ms: still OK 5 ms after the last frame, timed out just after."""
    assert CODEC.period_s("GBX_SleevePosition") == 1e-3
    tcu = Tcu("open-loop", load_calibration(), CODEC)
    for k in range(10):
        _sleeve(k, k * 1e-3, tcu)
    last = 9e-3
    assert tcu.com.status("GBX_SleevePosition", last + 5e-3) == "OK"
    assert tcu.com.status("GBX_SleevePosition", last + 5e-3 + 1e-6) == "TIMEOUT"


def _stuck_engagement(x_mm, ms):
    cal = load_calibration()
    ctl = SyncController(make_strategy("open-loop", cal), cal)
    states = []
    for k in range(ms):
        ctl.fast_task(k * 1e-3, x_mm, SyncRequest.ENGAGE)
        states.append(ctl.state)
    return ctl, states


def test_an_engagement_is_given_up_500_ms_after_the_request_then_retried_once():
    ctl, states = _stuck_engagement(7.0, 520)  # stuck in the hub zone
    first_retry = states.index(SyncState.DISENGAGING)
    assert first_retry == 501  # the first tick past 500 ms
    assert ctl.retries == 1 and ctl.fault == FaultCode.ENGAGEMENT_TIMEOUT


def test_a_disengagement_without_neutral_fails_after_300_ms():
    cal = load_calibration()
    ctl = SyncController(make_strategy("open-loop", cal), cal)
    ctl.state = SyncState.ENGAGED
    failed_at = None
    for k in range(400):
        ctl.fast_task(k * 1e-3, 8.9, SyncRequest.DISENGAGE)  # jammed in the gear
        if failed_at is None and ctl.state == SyncState.FAILED:
            failed_at = k
    assert failed_at == 301 and ctl.fault == FaultCode.DISENGAGEMENT_TIMEOUT


def _davis_bits(dlc):
    """Worst-case bits of a classic standard frame with stuffing (Davis et al. 2007), written out here."""
    return 47 + 8 * dlc + math.floor((34 + 8 * dlc - 1) / 4)


def _configuration(m):
    attrs = m.dbc.attributes
    return (
        ("single", "gearbox", "both")[int(attrs["Configuration"].value)]
        if "Configuration" in attrs
        else "single"
    )


def test_the_bus_load_is_the_documented_47_1_percent():
    """Σ bits/cycle over the DBC's cyclic messages of the single-synchroniser bus at 500 kbit/s, computed here
    from the DBC's lengths and cycle times: the README's 47.1 %; the whole gearbox's bus stays under 60 %."""
    for config, documented in (("single", 0.471), ("gearbox", 0.524)):
        total = sum(
            _davis_bits(m.length) * 1000.0 / m.cycle_time
            for m in CODEC.db.messages
            if m.cycle_time and _configuration(m) in (config, "both")
        )
        assert total / 500_000 == pytest.approx(documented, abs=5e-4)
        assert CODEC.bus_load(config)["total"] == pytest.approx(total / 500_000, rel=1e-12)
