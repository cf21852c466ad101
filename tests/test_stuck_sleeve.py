"""The stuck-sleeve check (ecu.single.stuck): a frozen position sensor sends valid frames; the TCU sees it
by the sleeve not following its cylinders' push where nothing holds it."""

from __future__ import annotations

import pytest

from dctsim.dbc import Codec
from dctsim.ecu import FaultCode, SyncState, load_calibration
from dctsim.ecu.calibration import SIL_TIMING
from dctsim.ecu.single.stuck import StuckSleeveMonitor
from dctsim.ecu.single.tcu import Tcu
from dctsim.ground.errors import CalibrationError

CODEC = Codec()
CAL = load_calibration()


def _frame(name, signals, counter=None):
    return CODEC.decode_message(name, CODEC.encode(name, signals, counter=counter))


def _run(
    tcu, ticks, position, pushed=(15.0, 0.0), request=1, sleeve_until=None, pressure_until=None, start=0
):
    """``ticks`` 1 ms ticks: the request, the sleeve position ``position(k)`` (mm) every 1 ms until
    ``sleeve_until``, the pressures ``pushed`` (active, idle bar) every 5 ms until ``pressure_until``."""
    for k in range(start, start + ticks):
        t = k * 1e-3
        tcu.receive(_frame("VEH_ShiftRequest", {"SyncRequest": request, "TargetGear": 4}), t)
        if sleeve_until is None or k < sleeve_until:
            tcu.receive(_frame("GBX_SleevePosition", {"SleevePosition": position(k)}, counter=k % 15), t)
        if k % 5 == 0 and (pressure_until is None or k < pressure_until):
            active, idle = pushed
            tcu.receive(_frame("GBX_Pressures", {"Cylinder1Pressure": active, "Cylinder2Pressure": idle}), t)
        tcu.tasks(t)
    return start + ticks


def test_a_sensor_frozen_in_neutral_under_the_active_push_is_stuck_after_20_ms():
    tcu = Tcu("open-loop", CAL, CODEC)
    _run(tcu, 20, lambda k: 0.0)  # the first sample is where the sleeve is; 19 pushed ones after it
    assert FaultCode.SLEEVE_POSITION_STUCK not in tcu.active_faults
    _run(tcu, 1, lambda k: 0.0, start=20)
    assert tcu.state == SyncState.SAFE_STATE and tcu.fault == FaultCode.SLEEVE_POSITION_STUCK
    assert tcu.fault_log[0]["fault"] == "SLEEVE_POSITION_STUCK"
    assert tcu.fault_log[0]["t"] == pytest.approx(0.020)  # the 20th pushed sample, 1 ms each
    assert not (tcu.command.active or tcu.command.idle)
    implausible = CODEC.choice_value("TCU_SyncStatus", "SleeveInputStatus", "Implausible")
    assert tcu.status_signals()["SleeveInputStatus"] == implausible


@pytest.mark.parametrize("held_mm", [2.5, 5.8, 8.8], ids=["blocker-ring", "chamfers", "end-stop"])
def test_a_sleeve_the_ring_chamfers_or_end_stop_hold_is_no_stuck_sensor(held_mm):
    """A blocked ring holds the sleeve for the whole engagement timeout (cold oil): no SleevePositionStuck."""
    tcu = Tcu("open-loop", CAL, CODEC)
    _run(tcu, 450, lambda k: min(held_mm, 0.5 * k))
    assert tcu.faults == {} and tcu.state != SyncState.SAFE_STATE


def test_a_push_back_towards_neutral_that_does_not_move_the_sleeve_is_stuck():
    monitor = StuckSleeveMonitor(CAL, 1.0)
    assert not any(monitor.sample(2.5, 0.0, 12.0) for _ in range(20))  # where it is, then 19 pushed
    assert monitor.sample(2.5, 0.0, 12.0)  # the 20th: backwards nothing holds it at the ring


def test_motion_clears_the_count_and_heals_the_fault_a_pause_in_the_push_does_not():
    monitor = StuckSleeveMonitor(CAL, 1.0)
    monitor.sample(4.0, 0.0, 0.0)  # where the sleeve is
    for _ in range(15):
        monitor.sample(4.0, 10.0, 0.0)
    for _ in range(50):
        monitor.sample(4.0, 0.0, 0.0)  # both off: no push, no evidence either way
    assert not any(monitor.sample(4.0, 10.0, 0.0) for _ in range(4))
    assert monitor.sample(4.0, 10.0, 0.0) and monitor.longest_ms == 20.0  # 15 + 5 pushed samples
    assert monitor.sample(4.0 + 0.5 * CAL.stuck_band_mm, 10.0, 0.0)  # within the band: still stuck
    assert not monitor.sample(4.0 + 2 * CAL.stuck_band_mm, 10.0, 0.0)  # moved: healed, counting again


def test_late_sleeve_frames_are_no_standstill():
    """Frames held up by a loaded host (SIL timing: no timeout yet) leave the position unchanged while the
    pressure pushes; only new samples count, so no SleevePositionStuck."""
    from dctsim.ecu.calibration import recalibrated

    tcu = Tcu("open-loop", recalibrated(CAL, SIL_TIMING), CODEC)
    _run(tcu, 40, lambda k: 0.0, sleeve_until=5)  # the sleeve's frames stop after 5 ms, the pressures go on
    assert FaultCode.SLEEVE_POSITION_STUCK not in tcu.active_faults and tcu.faults == {}


def test_a_stale_pressure_is_no_push():
    """Pressure frames older than two of their cycles do not count: 10 ms of push (after the first sample,
    where the sleeve is), then nothing."""
    tcu = Tcu("open-loop", recalibrated_sil(), CODEC)
    _run(tcu, 40, lambda k: 0.0, pressure_until=1)
    assert tcu.stuck.longest_ms == 10.0 and FaultCode.SLEEVE_POSITION_STUCK not in tcu.active_faults


def recalibrated_sil():
    from dctsim.ecu.calibration import recalibrated

    return recalibrated(CAL, SIL_TIMING)  # the pressures' timeout beyond the test: only staleness counts


def test_the_holds_must_come_in_travel_order():
    from dctsim.ecu.calibration import recalibrated

    with pytest.raises(
        CalibrationError, match=r"stuck\.ring_from_mm < stuck\.ring_to_mm < stuck\.chamfer_from_mm"
    ):
        recalibrated(CAL, {"stuck.ring_to_mm": 6.0})
