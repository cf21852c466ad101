"""The TCU as the DBC and the documentation specify it: its enumerations are the DBC's value tables, its
frames carry the E2E counter sequence, its status is cyclic at the slow period and sent at once on a change,
its monitoring judges what it receives, and every calibration key has the range docs/calibration.md states.
Expected values come from the DBC, the docs and numbers written here, never from the code's own tables."""

import re
from pathlib import Path

import pytest

from dctsim.dbc import Codec
from dctsim.ecu import FaultCode, SyncRequest, SyncState, load_calibration
from dctsim.ecu.calibration import KEYS
from dctsim.ecu.controller import SyncController
from dctsim.ecu.single.node import SynchroniserTcuNode
from dctsim.ecu.single.tcu import Tcu
from dctsim.ecu.strategies import make_strategy
from dctsim.ground.errors import CalibrationError

ROOT = Path(__file__).resolve().parents[1]
CODEC = Codec()
STRATEGIES = ("open-loop", "sleeve-override", "excitation-trigger")


def _frame(name, signals, counter=None, codec=CODEC):
    return codec.decode_message(name, codec.encode(name, signals, counter=counter))


# -- the DBC's value tables ---------------------------------------------------------------------------
@pytest.mark.parametrize(
    "enum, signal",
    [
        (SyncState, ("TCU_SyncStatus", "SyncState")),
        (FaultCode, ("TCU_SyncStatus", "FaultCode")),
        (SyncRequest, ("VEH_ShiftRequest", "SyncRequest")),
        (SyncRequest, ("TCU_SyncStatus", "ServedRequest")),
    ],
)
def test_the_ecu_enumerations_are_the_dbc_value_tables(enum, signal):
    """``SleeveSignalE2E`` ↔ ``SLEEVE_SIGNAL_E2E``: the same words, the same number."""
    table = CODEC.choices(*signal)
    assert {label.upper(): value for value, label in table.items()} == {
        member.name.replace("_", ""): int(member) for member in enum
    }


def test_each_strategy_reports_the_dbc_code_of_its_name():
    table = {label: value for value, label in CODEC.choices("TCU_SyncStatus", "Strategy").items()}
    shown = {}
    for name in STRATEGIES:
        tcu = Tcu(name, load_calibration(), CODEC)
        shown[name] = tcu.status_signals()["Strategy"]
    assert shown == {
        "open-loop": table["OpenLoop"],
        "sleeve-override": table["SleeveOverride"],
        "excitation-trigger": table["ExcitationTrigger"],
    }


# -- what the TCU sends -------------------------------------------------------------------------------
def test_the_command_frames_count_0_to_14_and_wrap_as_e2e_profile_1():
    node = SynchroniserTcuNode("open-loop", load_calibration(), CODEC)
    counters = []
    for k in range(32):
        for name, data in node.step(k * 1e-3):
            if name == "TCU_SyncCmd":
                counters.append(CODEC.decode_message(name, data).counter)
    assert counters == [k % 15 for k in range(32)]


def _status_ticks(cal, ticks):
    """Ticks at which an idle TCU with a healthy sleeve input sends TCU_SyncStatus."""
    tcu = Tcu("open-loop", cal, CODEC)
    sent = []
    for k in range(ticks):
        tcu.receive(_frame("GBX_SleevePosition", {"SleevePosition": 0.0}, counter=k % 15), k * 1e-3)
        if any(name == "TCU_SyncStatus" for name, _ in tcu.tasks(k * 1e-3)):
            sent.append(k)
    assert tcu.state == SyncState.IDLE  # nothing changed: what was sent is the cyclic part
    return sent


def test_the_status_is_sent_every_slow_period_from_the_first_tick():
    assert _status_ticks(load_calibration(), 45) == [0, 10, 20, 30, 40]  # DBC: TCU_SyncStatus 10 ms
    assert CODEC.period_s("TCU_SyncStatus") == 10e-3
    every_tick = load_calibration(overrides={"task.slow_period_ms": 1})
    assert _status_ticks(every_tick, 6) == [0, 1, 2, 3, 4, 5]
    three = load_calibration(overrides={"task.slow_period_ms": 3})
    assert _status_ticks(three, 10) == [0, 3, 6, 9]


# -- monitoring ---------------------------------------------------------------------------------------
def _controller_in(state_name):
    """A controller brought to a state by the inputs that lead there; returns (controller, next tick)."""
    cal = load_calibration()
    ctl = SyncController(make_strategy("open-loop", cal), cal)
    k = 0
    if state_name == "IDLE":
        for k in range(5):
            ctl.fast_task(k * 1e-3, 0.0, SyncRequest.NONE)
    elif state_name in ("ENGAGED", "DISENGAGING"):
        for k in range(40):
            ctl.fast_task(k * 1e-3, 9.0 * k / 39, SyncRequest.ENGAGE)
        if state_name == "DISENGAGING":
            k += 1
            ctl.fast_task(k * 1e-3, 9.0, SyncRequest.DISENGAGE)
    elif state_name == "FAILED":
        for k in range(1200):  # stuck in the hub zone: 500 ms, neutral, retry, 500 ms
            ctl.fast_task(k * 1e-3, 7.0 if k < 501 or k > 520 else 0.0, SyncRequest.ENGAGE)
    assert ctl.state == SyncState[state_name], (state_name, ctl.state)
    return ctl, k + 1


@pytest.mark.parametrize("state_name", ["IDLE", "ENGAGED", "FAILED"])
def test_a_lost_sleeve_input_while_not_actuating_is_no_safe_state(state_name):
    """README: a failed sleeve input *while actuating* → SafeState. Idle, engaged or failed, nothing is
    actuated: the state stays (the fault is reported by the monitoring, not latched by the controller)."""
    ctl, k = _controller_in(state_name)
    fault_before = ctl.fault
    request = SyncRequest.NONE if state_name == "IDLE" else SyncRequest.ENGAGE
    for j in range(k, k + 10):
        cmd = ctl.fast_task(j * 1e-3, None, request, FaultCode.SLEEVE_SIGNAL_TIMEOUT)
        assert not cmd.active and not cmd.idle
    assert ctl.state == SyncState[state_name] and ctl.fault == fault_before


def test_a_lost_sleeve_input_while_disengaging_is_a_safe_state():
    ctl, k = _controller_in("DISENGAGING")
    cmd = ctl.fast_task(k * 1e-3, None, SyncRequest.DISENGAGE, FaultCode.SLEEVE_SIGNAL_E2E)
    assert ctl.state == SyncState.SAFE_STATE and ctl.fault == FaultCode.SLEEVE_SIGNAL_E2E
    assert not cmd.active and not cmd.idle


def test_a_request_overtaken_by_the_next_is_recorded_as_superseded():
    cal = load_calibration()
    ctl = SyncController(make_strategy("open-loop", cal), cal)
    path = (
        [(9.0 * k / 39, SyncRequest.ENGAGE) for k in range(40)]  # engage: reaches 9 mm
        + [(9.0 - 9.0 * k / 29, SyncRequest.DISENGAGE) for k in range(30)]  # back to neutral …
        + [(0.0, SyncRequest.DISENGAGE)] * 10  # … and at rest
        + [(3.0 * k / 19, SyncRequest.ENGAGE) for k in range(20)]  # engage again, half-way …
        + [(3.0, SyncRequest.DISENGAGE)]  # … when a disengage request comes
    )
    for k, (x, request) in enumerate(path):
        ctl.fast_task(k * 1e-3, x, request)
    assert [(r["request"], r.get("state")) for r in ctl.records] == [
        ("engage", "ENGAGED"),
        ("disengage", "IDLE"),
        ("engage", "Superseded"),
        ("disengage", None),  # still open
    ]
    assert ctl.records[2]["completed_s"] == pytest.approx((len(path) - 1) * 1e-3)


def _sleeve_after(frames, codec=CODEC):
    """Feed (tick, counter, x_mm) sleeve frames to a TCU with an Engage request; the position it controls
    with after the last one."""
    tcu = Tcu("open-loop", load_calibration(), codec)
    request = _frame("VEH_ShiftRequest", {"SyncRequest": 0, "TargetGear": 4})
    for k, counter, x in frames:
        tcu.receive(request, k * 1e-3)
        tcu.receive(
            _frame("GBX_SleevePosition", {"SleevePosition": x}, counter=counter, codec=codec), k * 1e-3
        )
        tcu.tasks(k * 1e-3)
    return tcu.controller.position_mm


@pytest.mark.parametrize("lost_counter", [4, 14], ids=["mid-range", "at-the-wrap"])
def test_a_jump_over_a_lost_frame_is_judged_over_two_sensor_cycles(lost_counter):
    """4 mm in 2 ms (2 m/s, under the 3 m/s limit) is plausible, whether or not the lost frame was the one
    where the 4-bit counter wraps from 14 to 0; the same 4 mm in 1 ms would not be."""
    first = (lost_counter - 4) % 15
    frames = [(k, (first + k) % 15, 1.0) for k in range(4)]  # counters up to lost_counter − 1
    frames.append((5, (lost_counter + 1) % 15, 5.0))  # lost_counter's frame lost
    assert _sleeve_after(frames) == pytest.approx(5.0, abs=1e-3)
    jump = [*frames[:4], (4, lost_counter, 5.0)]  # nothing lost: 4 mm in one cycle
    assert _sleeve_after(jump) == pytest.approx(1.0, abs=1e-3)  # the last plausible sample is used


def test_a_sleeve_frame_without_alive_counter_counts_as_one_cycle_after_the_last(tmp_path):
    """A user DBC without E2E on the sleeve frame: the gradient check takes each frame as one DBC cycle."""
    text = (ROOT / "dbc" / "dctsim.dbc").read_text()
    text = text.replace('BA_ "E2E_DataID" BO_ 176 4273;\n', "")
    text = re.sub(
        r"(BO_ 176 GBX_SleevePosition: 4 GBX\n) SG_ CRC [^\n]*\n SG_ AliveCounter [^\n]*\n", r"\1", text
    )
    path = tmp_path / "unprotected.dbc"
    path.write_text(text)
    codec = Codec(path)
    assert not codec.is_protected("GBX_SleevePosition")
    frames = [(k, None, 2.0 * k) for k in range(5)]  # 2 mm per 1 ms frame: 2 m/s
    assert _sleeve_after(frames, codec) == pytest.approx(8.0, abs=1e-3)
    assert _sleeve_after([*frames[:4], (4, None, 9.5)], codec) == pytest.approx(6.0, abs=1e-3)  # 3.5 m/s


def test_a_pressure_input_never_heard_is_init_not_a_timeout():
    """Nothing valid yet is INIT (README: TCU_SyncStatus input status), not a lost signal: no fault."""
    tcu = Tcu("open-loop", load_calibration(), CODEC)
    for k in range(60):  # well past 5 pressure cycles
        tcu.receive(_frame("GBX_SleevePosition", {"SleevePosition": 0.0}, counter=k % 15), k * 1e-3)
        tcu.tasks(k * 1e-3)
    init = CODEC.choice_value("TCU_SyncStatus", "PressureInputStatus", "Init")
    assert tcu.status_signals()["PressureInputStatus"] == init
    assert tcu.faults == {} and tcu.active_fault == FaultCode.NONE


def test_a_failed_engagement_is_one_fault_occurrence_and_a_second_one_two():
    """Timed out, retried from neutral, timed out again: one occurrence of EngagementTimeout (it is one
    request's fault); a new request that fails the same way makes two."""
    tcu = Tcu("open-loop", load_calibration(), CODEC)
    x = 0.0

    def serve(start, ticks, request):
        nonlocal x
        for k in range(start, start + ticks):
            t = k * 1e-3
            tcu.receive(_frame("VEH_ShiftRequest", {"SyncRequest": request, "TargetGear": 4}), t)
            # 1 m/s into the hub zone, where it sticks; back to neutral when told
            x = (
                max(0.0, x - 1.0)
                if tcu.state in (SyncState.DISENGAGING, SyncState.IDLE)
                else min(7.0, x + 1.0)
            )
            tcu.receive(_frame("GBX_SleevePosition", {"SleevePosition": x}, counter=k % 15), t)
            tcu.receive(_frame("GBX_Pressures", {"Cylinder1Pressure": 10.0, "Cylinder2Pressure": 0.0}), t)
            tcu.tasks(t)
        return start + ticks

    k = serve(0, 1200, 1)
    assert tcu.state == SyncState.FAILED
    assert tcu.faults["ENGAGEMENT_TIMEOUT"]["count"] == 1 and tcu.status_signals()["FaultOccurrences"] == 1
    k = serve(k, 20, 2)  # Disengage (to neutral) …
    serve(k, 1200, 1)  # … and Engage again: fails again
    assert tcu.state == SyncState.FAILED
    assert tcu.faults["ENGAGEMENT_TIMEOUT"]["count"] == 2 and tcu.status_signals()["FaultOccurrences"] == 2
    assert [e["fault"] for e in tcu.fault_log] == ["ENGAGEMENT_TIMEOUT"] * 2


# -- the calibration ranges docs/calibration.md states ----------------------------------------------------
def _documented_ranges():
    text = (ROOT / "docs" / "calibration.md").read_text()
    row = r"^\| `([A-Za-z0-9_.]+)` \| ([-\d.]+) \| ([-\d.]+) … ([-\d.]+) \| (yes|no) \|"
    rows = re.findall(row, text, re.M)
    return {
        key: (float(shipped), float(lo), float(hi), whole == "yes") for key, shipped, lo, hi, whole in rows
    }


DOCUMENTED_RANGES = _documented_ranges()
#: the relations the docs state, kept true while one key is at an edge
PARTNER = {
    "task.fast_period_ms": {"task.slow_period_ms": 100, "position.velocity_span_ms": 100},
    "position.hub_zone_mm": {"position.engaged_mm": 40.0},
    "position.engaged_mm": {"position.hub_zone_mm": 0.1},
    "position.neutral_window_mm": {"disengage.release_mm": 40.0},
    "disengage.release_mm": {"position.neutral_window_mm": 0.01},
    "stuck.ring_from_mm": {"stuck.ring_to_mm": 39.9, "stuck.chamfer_from_mm": 40.0},
    "stuck.ring_to_mm": {"stuck.ring_from_mm": 0.0, "stuck.chamfer_from_mm": 40.0},
    "stuck.chamfer_from_mm": {"stuck.ring_from_mm": 0.0, "stuck.ring_to_mm": 0.05},
}


def test_the_documented_table_names_every_key_with_its_shipped_value():
    shipped = load_calibration()
    assert len(DOCUMENTED_RANGES) == len(KEYS) == 54
    for key, (value, lo, hi, _whole) in DOCUMENTED_RANGES.items():
        assert lo <= value <= hi, key
        cal = load_calibration(overrides={key: value})
        assert cal == shipped, key  # the value shown is the one shipped (setting it changes nothing)


@pytest.mark.parametrize("key", sorted(DOCUMENTED_RANGES))
def test_each_calibration_key_accepts_its_documented_range_and_nothing_beyond(key):
    _, lo, hi, whole = DOCUMENTED_RANGES[key]
    partner = PARTNER.get(key, {})
    step = 1 if whole else 1e-6 * max(1.0, abs(lo), abs(hi))
    for edge in (lo, hi):
        value = int(edge) if whole else edge
        load_calibration(overrides={**partner, key: value})  # the edges are accepted
    for beyond in (lo - step, hi + step):
        value = int(beyond) if whole else beyond
        with pytest.raises(CalibrationError, match=re.escape(key) + r" = .*: outside \["):
            load_calibration(overrides={**partner, key: value})
    half = int((lo + hi) // 2) + 0.5 if whole else lo + 0.37 * (hi - lo)  # a fraction, for whole and not
    if whole:
        with pytest.raises(CalibrationError, match="whole number"):
            load_calibration(overrides={**partner, key: half})
    else:
        load_calibration(overrides={**partner, key: half})  # a fraction is a value like any other


@pytest.mark.parametrize("key", ["task.slow_period_ms", "position.velocity_span_ms"])
def test_a_period_counted_in_fast_ticks_must_be_a_whole_multiple_of_the_fast_one(key):
    fast_2 = {"task.fast_period_ms": 2, "task.slow_period_ms": 10, "position.velocity_span_ms": 4}
    with pytest.raises(CalibrationError, match=re.escape(key) + " must be a whole multiple"):
        load_calibration(overrides={**fast_2, key: 5})
    load_calibration(overrides={**fast_2, key: 6})


# -- the state machine's timing, from the documented calibration (README, docs/calibration.md) ----------
def _open_loop(**overrides):
    cal = load_calibration(overrides=overrides or None)
    return SyncController(make_strategy("open-loop", cal), cal)


def test_the_engagement_time_counts_from_the_request_not_from_zero():
    ctl = _open_loop()
    for k in range(50):
        ctl.fast_task(k * 1e-3, 0.0, SyncRequest.NONE)
    for k in range(50, 90):  # Engage at 50 ms; the engaged travel, 8.6 mm, reached at 89 ms
        ctl.fast_task(k * 1e-3, 8.6 * (k - 50) / 39, SyncRequest.ENGAGE)
    assert ctl.state == SyncState.ENGAGED
    assert ctl.engagement_time_s == pytest.approx(39e-3)


def test_the_velocity_is_the_difference_over_the_calibrated_span():
    ctl = _open_loop(**{"position.velocity_span_ms": 3})
    seen = []
    for k in range(6):  # 0.1 mm per ms: 100 mm/s
        ctl.fast_task(k * 1e-3, 0.1 * k, SyncRequest.NONE)
        seen.append(ctl.velocity_mm_s)
    assert seen[0] is None  # one sample: no velocity yet
    assert seen[1:] == pytest.approx([100.0] * 5)  # over 1, 2, then 3 ms
    ctl.fast_task(6e-3, 0.6 + 0.9, SyncRequest.NONE)  # a 0.9 mm step at 6 ms: (1.5 − 0.3) mm over 3 ms
    assert ctl.velocity_mm_s == pytest.approx(400.0)


def test_a_disengagement_ends_only_once_the_sleeve_rests_in_neutral():
    """Neutral = inside ±0.5 mm *and* slower than 5 mm/s: a sleeve sweeping through the window is not."""
    ctl = _open_loop()
    ctl.state = SyncState.ENGAGED
    path = [4.0 - 0.4 * k for k in range(21)]  # 400 mm/s, through the window from +0.4 to −4 mm …
    path += [-4.0 + 0.4 * k for k in range(1, 11)] + [0.0] * 3  # … back, and at rest at 0
    states = []
    for k, x in enumerate(path):
        ctl.fast_task(k * 1e-3, x, SyncRequest.DISENGAGE)
        states.append(ctl.state)
    rest = len(path) - 3  # the second 0.0 mm: the first tick at rest in the window
    assert SyncState.IDLE not in states[:rest]  # in the window twice before, but moving
    assert states[rest] == SyncState.IDLE


@pytest.mark.parametrize("x_mm, by_active", [(2.0, False), (-2.0, True)])
def test_a_sleeve_stuck_outside_neutral_is_kicked_for_10_ms_after_resting_4_ms(x_mm, by_active):
    """Stopped since tick 1 (the first velocity): 4 ms at rest → kicked at 5 ms for 10 ms, towards neutral;
    then at rest again 4 ms → the next kick."""
    ctl = _open_loop()
    ctl.state = SyncState.ENGAGED
    commands = [ctl.fast_task(k * 1e-3, x_mm, SyncRequest.DISENGAGE) for k in range(35)]
    kicked = [k for k, c in enumerate(commands) if c.active or c.idle]
    assert kicked == [*range(5, 15), *range(19, 29), 33, 34]
    assert all(commands[k].active == by_active and commands[k].idle != by_active for k in kicked)


def test_with_a_2_ms_fast_task_the_spans_and_the_status_cycle_count_its_ticks():
    """fast 2 ms, velocity span 4 ms = 2 ticks, slow 10 ms = every 5th tick."""
    cal = load_calibration(
        overrides={"task.fast_period_ms": 2, "position.velocity_span_ms": 4, "task.slow_period_ms": 10}
    )
    ctl = SyncController(make_strategy("open-loop", cal), cal)
    seen = []
    for k in range(5):  # 0.2 mm per 2 ms tick: 100 mm/s
        ctl.fast_task(k * 2e-3, 0.2 * k, SyncRequest.NONE)
        seen.append(ctl.velocity_mm_s)
    ctl.fast_task(10e-3, 0.8 + 0.6, SyncRequest.NONE)  # +0.6 mm: (1.4 − 0.6) mm over the last 4 ms
    assert seen[1:] == pytest.approx([100.0] * 4) and ctl.velocity_mm_s == pytest.approx(200.0)
    tcu = Tcu("open-loop", cal, CODEC)
    sent = []
    for k in range(16):
        tcu.receive(_frame("GBX_SleevePosition", {"SleevePosition": 0.0}, counter=k % 15), k * 2e-3)
        if any(name == "TCU_SyncStatus" for name, _ in tcu.tasks(k * 2e-3)):
            sent.append(k)
    assert sent == [0, 5, 10, 15]


def test_the_hub_zone_begins_at_its_documented_travel_and_holds_there():
    """docs/calibration.md: the hub-contact zone *from* 5.9 mm — a sleeve resting exactly there is in it."""
    ctl = _open_loop()
    for k in range(30):
        ctl.fast_task(k * 1e-3, 5.9 * k / 29, SyncRequest.ENGAGE)
    assert ctl.state == SyncState.HUB_ZONE
    for k in range(30, 35):
        ctl.fast_task(k * 1e-3, 5.9, SyncRequest.ENGAGE)
        assert ctl.state == SyncState.HUB_ZONE
    ctl.fast_task(35e-3, 5.899, SyncRequest.ENGAGE)
    assert ctl.state == SyncState.ENGAGING  # 1 µm short of it: out


def test_the_status_shows_the_engagement_time_in_ms_as_the_dbc_scales_it():
    tcu = Tcu("open-loop", load_calibration(), CODEC)
    for k in range(60):  # Engage from 10 ms; the engaged travel, 8.6 mm, at 49 ms
        t = k * 1e-3
        x = 0.0 if k < 10 else min(8.6, 8.6 * (k - 10) / 39)
        tcu.receive(_frame("VEH_ShiftRequest", {"SyncRequest": 0 if k < 10 else 1, "TargetGear": 4}), t)
        tcu.receive(_frame("GBX_SleevePosition", {"SleevePosition": x}, counter=k % 15), t)
        tcu.tasks(t)
    assert tcu.state == SyncState.ENGAGED
    # 8.6 mm is first reached at 49 ms (8.38 mm at 48 ms): 39 ms after the request at 10 ms
    assert tcu.status_signals()["EngagementTime"] == pytest.approx(39.0)


def test_an_engaged_travel_below_the_hub_zone_is_refused():
    with pytest.raises(CalibrationError, match="hub_zone_mm must be below"):
        load_calibration(overrides={"position.hub_zone_mm": 9.0})  # above the shipped 8.6 mm


def test_a_command_is_a_value_not_a_shared_object():
    import dataclasses

    from dctsim.ecu.controller import Command

    with pytest.raises(dataclasses.FrozenInstanceError):
        Command(active=True).active = False


def _sleeve_status_after(positions):
    """sleeve_status of a TCU after one sleeve frame per ms at each of ``positions`` (mm)."""
    tcu = Tcu("open-loop", load_calibration(), CODEC)
    for k, x in enumerate(positions):
        tcu.receive(_frame("GBX_SleevePosition", {"SleevePosition": x}, counter=k % 15), k * 1e-3)
        tcu.tasks(k * 1e-3)
    return tcu.sleeve_status


def test_the_plausible_travel_includes_its_limits_and_nothing_beyond():
    """docs/calibration.md: travel outside [−10, 10] mm is implausible — ±10 mm itself is not."""
    assert _sleeve_status_after([10.0] * 6) == "OK"
    assert _sleeve_status_after([-10.0] * 6) == "OK"
    assert _sleeve_status_after([10.001] * 6) == "IMPLAUSIBLE"
    assert _sleeve_status_after([-10.001] * 6) == "IMPLAUSIBLE"


def test_an_implausible_sleeve_heals_after_as_many_plausible_samples_as_set_it():
    """plausibility.debounce = 2: two implausible samples in a row set it, two plausible ones clear it."""
    rest = [0.0] * 5
    assert _sleeve_status_after([*rest, 20.0]) == "OK"
    assert _sleeve_status_after([*rest, 20.0, 20.0]) == "IMPLAUSIBLE"
    assert _sleeve_status_after([*rest, 20.0, 20.0, 0.0]) == "IMPLAUSIBLE"
    assert _sleeve_status_after([*rest, 20.0, 20.0, 0.0, 0.0]) == "OK"


def test_a_frame_that_is_no_input_of_the_com_layer_is_not_taken():
    from dctsim.ecu.com import ComLayer

    com = ComLayer(
        {"GBX_SleevePosition": 1e-3},
        5,
        protected=(),
        e2e_max_delta=2,
        e2e_error_debounce=3,
        e2e_ok_debounce=3,
    )
    drive = _frame("VEH_DriveState", {"OutputShaftSpeed": 1000.0, "EngagedGear": 3})
    assert com.receive(drive, 0.0) is False
    sleeve = _frame("GBX_SleevePosition", {"SleevePosition": 1.0}, counter=0)
    assert com.receive(sleeve, 0.0) is True


def test_the_values_of_a_frame_failing_its_crc_are_never_judged():
    """Two corrupt sleeve frames reading 20 mm (out of the plausible range) are E2E errors, not samples: the
    input stays OK (the E2E error needs three in a row) and is not implausible."""
    tcu = Tcu("open-loop", load_calibration(), CODEC)
    for k in range(7):
        data = bytearray(CODEC.encode("GBX_SleevePosition", {"SleevePosition": 0.0 if k < 5 else 20.0}, k))
        if k >= 5:
            data[0] ^= 0xFF  # the CRC byte
        frame = CODEC.decode(CODEC.frame_id("GBX_SleevePosition"), bytes(data))
        assert frame is not None and frame.e2e_ok is (k < 5)
        tcu.receive(frame, k * 1e-3)
        tcu.tasks(k * 1e-3)
    assert tcu.sleeve_status == "OK"


def test_an_engage_request_records_its_engagement_time_and_a_disengage_none():
    ctl = _open_loop()
    for k in range(40):  # Engage at 0; the engaged travel, 8.6 mm, at 39 ms
        ctl.fast_task(k * 1e-3, 8.6 * k / 39, SyncRequest.ENGAGE)
    for k in range(40, 80):  # back to rest in neutral
        ctl.fast_task(k * 1e-3, max(0.0, 8.6 - 0.5 * (k - 40)), SyncRequest.DISENGAGE)
    engage, disengage = ctl.records
    assert (engage["state"], disengage["state"]) == ("ENGAGED", "IDLE")
    assert engage["engagement_time_s"] == pytest.approx(39e-3)
    assert disengage["engagement_time_s"] is None


def test_a_long_disengagement_timeout_fires_on_the_first_tick_past_it():
    """5 s: Failed at 5001 ms, not a few ms later (the timer counts whole µs)."""
    ctl = _open_loop(**{"monitoring.disengagement_timeout_ms": 5000})
    ctl.state = SyncState.ENGAGED
    failed_at = None
    for k in range(5020):
        ctl.fast_task(k * 1e-3, 8.9, SyncRequest.DISENGAGE)  # jammed in the gear
        if ctl.state == SyncState.FAILED:
            failed_at = k
            break
    assert failed_at == 5001


def test_whole_microseconds_are_the_seconds_times_a_million_rounded():
    """The TCU's timers (ecu/clock.py) count whole µs: 5 s is 5 000 000 µs, not a µs more or less."""
    from dctsim.ecu.clock import elapsed_us, us

    assert [us(1.0), us(5.0), us(2.5e-3), us(1e-3 * 7)] == [1_000_000, 5_000_000, 2_500, 7_000]
    assert elapsed_us(3600.0, 0.0) == 3_600_000_000
    assert elapsed_us(0.0105, 0.0100) == 500  # the float difference rounded, not truncated


def test_each_loss_of_an_input_is_one_more_occurrence_of_its_fault():
    tcu = Tcu("open-loop", load_calibration(), CODEC)
    counter = 0
    for k in range(60):  # sleeve frames for 10 ms, none for 10 ms (> 5 cycles), again, and none again
        t = k * 1e-3
        if (k // 10) % 2 == 0 and k < 40:
            tcu.receive(_frame("GBX_SleevePosition", {"SleevePosition": 0.0}, counter=counter % 15), t)
            counter += 1
        tcu.tasks(t)
    assert tcu.faults["SLEEVE_SIGNAL_TIMEOUT"]["count"] == 2
    assert [e["fault"] for e in tcu.fault_log].count("SLEEVE_SIGNAL_TIMEOUT") == 2


def test_the_tcu_reports_a_change_of_mind_at_its_stop_over_the_bus():
    """Engage, then disengage before Engaged: the engage record is Superseded, which is no SyncState of the
    DBC; the TCU's summary keeps it by that name and the node stops cleanly (its report written)."""
    import dctsim

    with dctsim.Rig(clutch="wet", clock="lockstep") as rig:
        rig.step(5)
        rig.send("VEH_ShiftRequest", SyncRequest="Engage", TargetGear=4)
        rig.step(10)
        rig.send("VEH_ShiftRequest", SyncRequest="Disengage", TargetGear=4)
        rig.wait_for("TCU_SyncStatus.SyncState", "Disengaging", within_ms=50)
        rig.step(20)
        errors = rig.close()
    assert errors == []
    node = SynchroniserTcuNode("open-loop", load_calibration(), CODEC)
    node.tcu.controller.records.append(
        {"request": "engage", "requested_s": 0.0, "completed_s": 0.01, "state": "Superseded"}
    )
    assert node.summary()["requests"][0]["state"] == "Superseded"


def test_requests_toggled_every_tick_for_long_keep_the_tcus_memory_bounded():
    """A bus that flips the request every tick (hostile, or a broken vehicle) for 30 000 ticks: the TCU keeps
    its latest 10 000 request records and counts them all; the gearbox's change detection still sees each."""
    from dctsim.ecu.monitors import MAX_LOG_ENTRIES, FaultRecord

    cal = load_calibration()
    ctl = SyncController(make_strategy("open-loop", cal), cal)
    for k in range(30_000):
        ctl.fast_task(k * 1e-3, 0.0, SyncRequest.ENGAGE if k % 2 else SyncRequest.DISENGAGE)
    assert len(ctl.records) == MAX_LOG_ENTRIES and ctl.records.total == 30_000
    assert ctl.records[-1]["request"] == "engage" and ctl.records.since(29_998)[-1] is ctl.records[-1]
    record = FaultRecord()
    for k in range(25_000):
        record.occurred(k * 1e-3, "SleeveSignalTimeout")
    assert len(record.log) == MAX_LOG_ENTRIES and record.counts["SleeveSignalTimeout"]["count"] == 25_000
