"""The TCU's diagnostics on the bus, in lockstep: udsoncan (``rig.diag``) over can-isotp as the tester, the
TCU serving over its own ISO-TP layer. Every fault scenario leaves its DTC, with the freeze frame of the
moment the TCU detected the fault; clear, re-read; the NVM across a restart; security; and a tester that
polls all the time changes nothing of the control."""

from __future__ import annotations

from pathlib import Path

import pytest
from udsoncan.exceptions import NegativeResponseException

import dctsim
from dctsim.ecu.diag import dtc as d
from dctsim.scenarios.format import load_scenario

ROOT = Path(__file__).resolve().parents[1]
FAULTS = sorted((ROOT / "scenarios" / "files" / "faults").glob("*.toml"))
EXPECTING_A_DTC = [
    p for p in FAULTS if (sc := load_scenario(p)).expect is not None and sc.expect.fault_code in d.BY_FAULT
]


def play(rig, scenario) -> None:
    """The scenario's request sequence, sent at its times, then to its end."""
    for step in scenario.steps:
        rig.step(max(1, round(step.at_s * 1e3) - round(rig.now * 1e3)))
        rig.send("VEH_ShiftRequest", SyncRequest=step.request.capitalize(), TargetGear=4)
    rig.step(round(scenario.max_s * 1e3) - round(rig.now * 1e3))


@pytest.mark.parametrize("path", EXPECTING_A_DTC, ids=lambda p: p.stem)
def test_each_fault_scenario_leaves_its_confirmed_dtc_with_the_freeze_frame_of_its_detection(path):
    scenario = load_scenario(path)
    fault = scenario.expect.fault_code
    number = d.BY_FAULT[fault].number
    with dctsim.Rig(scenario) as rig:
        play(rig, scenario)
        tester = rig.diag
        listed = tester.get_dtc_by_status_mask(d.CONFIRMED).service_data.dtcs
        assert number in {x.id for x in listed}, f"{fault}: {[hex(x.id) for x in listed]}"
        status = next(x for x in listed if x.id == number).status.get_byte_as_int()
        assert status & (d.TEST_FAILED_THIS_CYCLE | d.PENDING | d.CONFIRMED | d.FAILED_SINCE_CLEAR) == 0x2E
        assert not status & (d.NOT_COMPLETED_SINCE_CLEAR | d.NOT_COMPLETED_THIS_CYCLE)
        (record,) = tester.get_dtc_snapshot_by_dtc_number(number, record_number=1).service_data.dtcs
        frame = {s.did: s.data[0] for s in record.snapshots}
        # the TCU sends its status at once when the fault comes: that frame's time is the detection's
        detected = next(f.t for f in rig.frames("TCU_SyncStatus") if f.signals["FaultCode"] == fault)
        assert frame[0x0100] == round(detected * 1e3)  # the TCU's time of detection, ms
        sleeve = [f for f in rig.frames("GBX_SleevePosition") if f.t <= detected + 1e-9]
        if fault != "SleeveSignalE2E" and sleeve:  # the position the TCU last took (E2E: the last good one)
            assert abs(frame[0x0101] - round(sleeve[-1].signals["SleevePosition"] * 1e3)) <= 1
        extended = tester.get_dtc_extended_data_by_dtc_number(number, record_number=1, data_size=1)
        assert extended.service_data.dtcs[0].extended_data[0].raw_data[0] >= 1  # occurrences
        tester.clear_dtc(0xFFFFFF)
        assert tester.get_dtc_by_status_mask(d.CONFIRMED).service_data.dtcs == []


def test_a_restarted_tcu_still_reports_its_confirmed_dtc(tmp_path):
    nvm = tmp_path / "tcu_nvm.json"
    with dctsim.Rig(clutch="wet", shift="up", nvm=nvm) as rig:
        rig.send("VEH_ShiftRequest", SyncRequest="Engage", TargetGear=4)
        rig.step(30)
        rig.inject("drop", "GBX_SleevePosition")
        rig.wait_for("TCU_SyncStatus.SyncState", "SafeState", within_ms=20)
    with dctsim.Rig(clutch="wet", shift="up", nvm=nvm) as restarted:  # a new operation cycle
        listed = restarted.diag.get_dtc_by_status_mask(d.CONFIRMED).service_data.dtcs
        (found,) = [x for x in listed if x.id == d.BY_FAULT["SleeveSignalTimeout"].number]
        status = found.status.get_byte_as_int()
        assert status & d.CONFIRMED and status & d.PENDING and not status & d.TEST_FAILED_THIS_CYCLE
    nvm.write_text("garbage")
    with dctsim.Rig(clutch="wet", shift="up", nvm=nvm) as corrupt:  # reported and reset, no crash
        assert corrupt.diag.get_dtc_by_status_mask(d.CONFIRMED).service_data.dtcs == []


def test_security_unlocks_with_udsoncans_algorithm_and_locks_out_after_three_bad_keys():
    with dctsim.Rig() as rig:
        tester = rig.diag
        tester.change_session(3)
        tester.unlock_security_access(1)
        tester.ecu_reset(1)  # back to default, locked
        tester.change_session(3)
        for expected in (0x35, 0x35, 0x36):
            seed = tester.request_seed(1).service_data.seed
            with pytest.raises(NegativeResponseException) as refused:
                tester.send_key(2, bytes(b ^ 0xFF for b in seed))
            assert refused.value.response.code == expected
        with pytest.raises(NegativeResponseException) as locked:
            tester.request_seed(1)
        assert locked.value.response.code == 0x37


def test_a_tester_polling_every_10_ms_changes_nothing_of_the_control():
    control = ("GBX_SleevePosition", "GBX_Pressures", "TCU_SyncCmd", "TCU_SyncStatus")

    def engagement(polled: bool):
        with dctsim.Rig(clutch="dry", shift="down", alignment=0.5, strategy="sleeve-override") as rig:
            rig.send("VEH_ShiftRequest", SyncRequest="Engage", TargetGear=4)
            while rig.now < 0.15:
                if polled:
                    rig.diag.read_data_by_identifier([0x0101, 0x0102])  # a multi-frame answer
                    rig.diag.get_dtc_by_status_mask(0xFF)
                rig.step(max(1, 10 - round(rig.now * 1e3) % 10))
            return {m: rig.frames(m) for m in control}, rig.plant

    quiet, polled = engagement(False), engagement(True)
    assert polled == quiet


def test_over_the_bus_the_tester_reads_the_tcus_dtc_in_lockstep():
    with dctsim.Rig(clutch="wet", shift="up", clock="lockstep") as rig:
        rig.send("VEH_ShiftRequest", SyncRequest="Engage", TargetGear=4)
        rig.step(30)
        rig.inject("corrupt", "GBX_SleevePosition", byte=1)
        rig.wait_for("TCU_SyncStatus.SyncState", "SafeState", within_ms=20)
        listed = rig.diag.get_dtc_by_status_mask(d.CONFIRMED).service_data.dtcs
        assert {x.id for x in listed} == {d.BY_FAULT["SleeveSignalE2E"].number}
        version = rig.diag.read_data_by_identifier(0xF189).service_data.values[0xF189]
        assert version.startswith("dctsim-tcu")


def test_dctsim_diag_reads_the_tcu_on_a_real_time_bus_and_says_what_it_cannot():
    """The one real-time test of diagnostics (bounded: a few requests of 2 s at most each): the command
    line tester against the TCU of a real-time rig whose vehicle has gone quiet (the test does not step)."""
    import subprocess
    import sys
    import time

    def diag(url, *what):
        return subprocess.run(
            [sys.executable, "-m", "dctsim", "diag", "--bus", url, *what],
            capture_output=True,
            text=True,
            timeout=60,
        )

    # the SIL timing profile: a loaded host's late frames must not time the sleeve input out (the learn
    # routine needs it good to start), nor the gearbox's command (the rig would call the run invalid)
    with dctsim.Rig(clutch="wet", shift="up", clock="realtime", timing="sil") as rig:
        rig.step(20)
        url = rig.engine.url
        time.sleep(0.8)  # the vehicle's frames stop: the TCU times the request out (SIL: after 500 ms)
        listed = diag(url, "dtc", "--mask", "0x08")
        assert listed.returncode == 0 and "P1719 (RequestTimeout)" in listed.stdout
        assert "confirmedDTC" in listed.stdout
        version = diag(url, "read", "0xF189")
        assert (version.returncode, version.stdout.strip()) == (0, "0xF189 = dctsim-tcu 1.0")
        unknown = diag(url, "read", "0x1234")
        assert (
            unknown.returncode == 2
            and unknown.stderr.count("\n") == 1
            and "not a data identifier" in unknown.stderr
        )
        written = diag(url, "write", "override.stop_speed_mm_s", "20")
        assert written.returncode == 0 and "override.stop_speed_mm_s = 20 written (0x0302)" in written.stdout
        assert diag(url, "read", "0x0109").stdout.strip() == "0x0109 = 1"  # pending until the reset
        assert diag(url, "reset").returncode == 0
        assert diag(url, "read", "0x0109", "0x0302").stdout.split("\n")[:2] == [
            "0x0109 = 0",
            "0x0302 = 200  (override.stop_speed_mm_s = 20)",
        ]
        learned = diag(url, "routine", "learn")
        assert learned.returncode == 0 and "results: completed; ring contact 2.5" in learned.stdout
        wrong = diag(url, "write", "override.nothing", "1")
        assert (
            wrong.returncode == 2
            and "not a writable calibration" in wrong.stderr
            and wrong.stderr.count("\n") == 1
        )
    from dctsim.scenarios.run.supervisor import LocalBusServer

    server = LocalBusServer()  # a bus with no TCU on it
    try:
        silent = subprocess.run(
            [sys.executable, "-m", "dctsim", "diag", "--bus", server.url, "--timeout", "0.5", "dtc"],
            capture_output=True,
            text=True,
            timeout=60,
        )
    finally:
        server.stop()
    assert (
        silent.returncode == 1
        and "no answer from the TCU" in silent.stderr
        and silent.stderr.count("\n") == 1
    )


def _engagement(path, polled: bool, clock: str = "inprocess"):
    """A Table 3 case on the rig (the lockstep order): every control frame and the plant at its end, with or
    without a tester reading two data identifiers every 10 ms (an answer of two frames and a flow control);
    and the bus's bits per second (worst-case stuffing, as the DBC's bus-load figure counts them)."""
    from dctsim.dbc import frame_bits

    scenario = load_scenario(path)
    control = ("GBX_SleevePosition", "GBX_Pressures", "GBX_Speeds", "TCU_SyncCmd", "TCU_SyncStatus")
    with dctsim.Rig(scenario, clock=clock) as rig:
        (request,) = scenario.steps
        rig.step(round(request.at_s * 1e3))
        rig.send("VEH_ShiftRequest", SyncRequest="Engage", TargetGear=4)
        while rig.now < scenario.max_s:
            if polled:
                rig.diag.read_data_by_identifier([0x0101, 0x0106])
            rig.step(max(1, 10 - round(rig.now * 1e3) % 10))
        bits = sum(frame_bits(len(data)) for _, _, data in rig.raw_frames()) / (rig.now + rig.period)
        return {m: rig.frames(m) for m in control}, rig.plant, bits


@pytest.mark.slow
def test_the_36_table3_engagements_are_the_same_with_a_tester_polling_every_10_ms():
    for path in sorted((ROOT / "scenarios" / "files" / "table3").glob("*.toml")):
        quiet, polled = _engagement(path, False), _engagement(path, True)
        assert polled[:2] == quiet[:2], path.stem


def test_over_the_bus_a_tester_polling_every_10_ms_changes_nothing_of_a_table3_engagement():
    """The processes on the bus in lockstep, the tester's requests and the TCU's answers on it: the same
    control frames and plant as the quiet engagement in process."""
    path = ROOT / "scenarios" / "files" / "table3" / "dry_down_sleeve_override_a75.toml"
    quiet = _engagement(path, False)
    polled = _engagement(path, True, clock="lockstep")
    assert polled[:2] == quiet[:2]


def test_with_a_tester_polling_every_10_ms_the_bus_load_stays_under_60_percent():
    from dctsim.dbc import Codec

    path = ROOT / "scenarios" / "files" / "table3" / "wet_up_sleeve_override_a25.toml"
    _, _, quiet_bits = _engagement(path, False)
    _, _, polled_bits = _engagement(path, True)
    bitrate = Codec().bitrate()
    assert polled_bits > quiet_bits  # the tester's frames are on the bus
    assert polled_bits / bitrate <= 0.60, f"{quiet_bits / bitrate:.1%} → {polled_bits / bitrate:.1%}"


def test_the_test_engagement_routine_engages_when_conditions_allow_and_reports_its_result():
    from udsoncan.services import RoutineControl

    with dctsim.Rig(clutch="wet", shift="up", alignment=0.25) as rig:
        rig.step(10)
        tester = rig.diag
        with pytest.raises(NegativeResponseException) as refused:
            tester.start_routine(0x0201)
        assert refused.value.response.code == 0x7F  # not in the default session
        tester.change_session(3)
        with pytest.raises(NegativeResponseException) as refused:
            tester.start_routine(0x0201)
        assert refused.value.response.code == 0x33  # not unlocked
        tester.unlock_security_access(1)
        with pytest.raises(NegativeResponseException) as refused:
            tester.start_routine(0x0999)
        assert refused.value.response.code == 0x31
        tester.start_routine(0x0201)
        done = rig.wait_for("TCU_SyncStatus.SyncState", "Engaged", within_ms=150)
        result = tester.get_routine_result(0x0201).service_data.routine_status_record
        assert result[0] == 4 and int.from_bytes(result[1:3], "big") / 100 == pytest.approx(
            done.signals["EngagementTime"], abs=0.01
        )
        assert rig.plant.engaged
        rig.send("VEH_ShiftRequest", SyncRequest="Engage", TargetGear=4)  # the vehicle asks now
        rig.step(20)
        with pytest.raises(NegativeResponseException) as refused:
            tester.start_routine(0x0202)
        assert refused.value.response.code == 0x22  # conditions not correct
        rig.send("VEH_ShiftRequest", SyncRequest="None")
        rig.step(20)
        assert tester.routine_control(0x0202, RoutineControl.ControlType.startRoutine).positive
        rig.wait_for("TCU_SyncStatus.SyncState", "Idle", within_ms=300)
        assert abs(rig.plant.sleeve_mm) < 0.5


def test_dtc_setting_off_ends_with_the_session_5_s_after_the_tester_left_not_at_its_next_request():
    """ControlDTCSetting off, then the tester goes quiet: S3 (5 s) returns the TCU to the default session on
    its own clock, and a fault 10 s later is stored."""
    from udsoncan.services import ControlDTCSetting

    with dctsim.Rig(clutch="wet", shift="up") as rig:
        rig.step(10)
        rig.diag.change_session(3)
        rig.diag.control_dtc_setting(ControlDTCSetting.SettingType.off)
        rig.step(10_000)  # no request for 10 s
        rig.inject("drop", "GBX_SleevePosition")
        rig.send("VEH_ShiftRequest", SyncRequest="Engage", TargetGear=4)
        rig.wait_for("TCU_SyncStatus.FaultCode", "SleeveSignalTimeout", within_ms=200)
        rig.step(20)
        status = rig.diag.get_dtc_by_status_mask(0x08).service_data.dtcs
    assert [dtc.id for dtc in status] == [d.BY_FAULT["SleeveSignalTimeout"].number]


def test_a_tester_reads_the_whole_gearboxs_data_identifiers_and_either_tcus_identification():
    """One tester's table for both TCUs: the gearbox's rail travels (0x0110–0x0113) were refused client-side,
    and each TCU's part number has a length of its own."""
    with dctsim.Rig(configuration="gearbox", clutch="wet", start_gear="3", start_rpm=1200) as rig:
        rig.step(20)
        values = rig.diag.read_data_by_identifier([0x0110, 0xF187]).service_data.values
        assert values[0xF187] == "DCTSIM-TCU-7DCT"
        assert abs(values[0x0110][0]) > 5000  # the 1/3 rail in 3rd, µm
    with dctsim.Rig() as rig:
        rig.step(5)
        assert rig.diag.read_data_by_identifier(0xF189).service_data.values[0xF189].startswith("dctsim-tcu")
