"""An ECU test suite as an engineer writes it against the rig: each test reads as a line of a test
specification (the README's "Testing your ECU" points here). The suite names no wiring: the command line
chooses it for the whole run — in process (the default, deterministic), ``--dctsim-clock lockstep`` (over
the local bus, the gearbox and our TCU as processes), or a user's ECU with ``--dctsim-ecu`` (here
``tests/clients/dbc_only_tcu.py``, written from the DBC alone; ``tests/test_suite_wirings.py`` runs this file
in each). Tests of what only our TCU does (its strategies, faults injected into its own frames) are marked
``dctsim_own_tcu`` and are skipped against another ECU.
"""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

import dctsim
from dctsim.ecu import load_calibration
from dctsim.ecu.calibration import SIL_TIMING
from dctsim.ground.errors import RigError

USER_ECU = [sys.executable, str(Path(__file__).resolve().parent / "clients" / "dbc_only_tcu.py"), "{bus}"]


def engage(rig, gear=4):
    rig.send("VEH_ShiftRequest", SyncRequest="Engage", TargetGear=gear)


def timeout_ms(rig) -> float:
    """The sleeve input's and the solenoid command's timeout in the rig's timing profile, ms: 5 cycles of
    1 ms in production, 50 in the SIL profile."""
    sil = rig.scenario.timing == "sil"
    return load_calibration(overrides=SIL_TIMING if sil else None).input_timeout_cycles * 1.0


def slack_ms(rig) -> float:
    """What real time adds between a cause and the frame of its effect the rig sees, ms: the nodes' own
    clocks (an injection reaches the gearbox's process at its next tick), their task offsets and the bus;
    none in lockstep or in process."""
    return 5.0 if rig.clock == "realtime" else 0.0


def test_an_engage_request_engages_within_150_ms_and_reports_its_time(rig):
    r = rig(clutch="wet", shift="up", alignment=0.25)
    engage(r)
    done = r.wait_for("TCU_SyncStatus.SyncState", "Engaged", within_ms=150)
    assert r.signal("TCU_SyncStatus.FaultCode") == "None"
    # from the request at 0 (real time: as the TCU received it)
    assert done.signals["EngagementTime"] == pytest.approx(done.t * 1e3, abs=1.0 + slack_ms(r))
    r.step(5)
    assert r.plant.engaged and r.plant.sleeve_mm > 8.5


def test_the_tcu_goes_to_safe_state_within_its_timeout_and_a_frame_of_losing_the_sleeve_signal(rig):
    """5 missed 1 ms frames make the timeout (50 in the SIL profile); the status goes out at once on the
    change: SafeState 6 ms after the loss in production lockstep."""
    r = rig(clutch="wet", shift="up")
    engage(r)
    r.wait_for("GBX_SleevePosition.SleevePosition", predicate=lambda mm: mm > 3.0, within_ms=100)
    lost_at = r.now
    r.inject("drop", "GBX_SleevePosition")
    safe = r.wait_for("TCU_SyncStatus.SyncState", "SafeState", within_ms=timeout_ms(r) + 15 + slack_ms(r))
    assert safe.t - lost_at <= (timeout_ms(r) + 1 + slack_ms(r)) * 1e-3 + 1e-9
    assert r.signal("TCU_SyncStatus.FaultCode") == "SleeveSignalTimeout"
    cmd = r.frames("TCU_SyncCmd")[-1].signals
    assert (cmd["ActiveSolenoid"], cmd["IdleSolenoid"]) == (0, 0)  # both solenoids off


def test_a_corrupt_sleeve_signal_is_an_e2e_fault_not_a_timeout(rig):
    r = rig(clutch="wet", shift="up")
    engage(r)
    r.step(30)
    r.inject("corrupt", "GBX_SleevePosition", byte=1)
    r.wait_for("TCU_SyncStatus.SyncState", "SafeState", within_ms=10 + slack_ms(r))
    assert r.signal("TCU_SyncStatus.FaultCode") == "SleeveSignalE2E"


def test_disengage_returns_the_sleeve_to_neutral(rig):
    r = rig(clutch="dry", shift="down", alignment=0.5)
    engage(r)
    r.wait_for("TCU_SyncStatus.SyncState", "Engaged", within_ms=150)
    r.send("VEH_ShiftRequest", SyncRequest="Disengage")
    r.wait_for("TCU_SyncStatus.SyncState", "Idle", within_ms=300)
    assert abs(r.plant.sleeve_mm) < 0.5 and not r.plant.engaged


def test_the_status_echoes_the_request_it_serves(rig):
    r = rig()
    r.step(20)
    assert r.signal("TCU_SyncStatus.ServedRequest") == "None"
    engage(r)
    r.wait_for("TCU_SyncStatus.ServedRequest", "Engage", within_ms=20)


@pytest.mark.dctsim_own_tcu
@pytest.mark.dctsim_deterministic  # real time: a millisecond's jitter at the valves can make a stall
def test_the_override_fires_on_a_detrimental_alignment_and_not_on_a_favourable_one(rig):
    for alignment, overrides in ((0.25, 1), (0.75, 0)):
        r = rig(clutch="wet", shift="up", alignment=alignment, strategy="sleeve-override")
        engage(r)
        r.wait_for("TCU_SyncStatus.SyncState", "Engaged", within_ms=300)
        assert r.signal("TCU_SyncStatus.OverrideCount") == overrides, alignment
        r.close()


@pytest.mark.dctsim_own_tcu
def test_the_gearbox_vents_when_the_command_frames_stop(rig):
    r = rig(clutch="wet", shift="up")
    engage(r)
    r.step(30)
    r.inject("drop", "TCU_SyncCmd", for_ms=timeout_ms(r) + 45)
    # the timeout, then GBX_Status every 10 ms
    r.wait_for("GBX_Status.Vented", 1, within_ms=timeout_ms(r) + 15 + slack_ms(r))
    assert r.signal("GBX_Status.CommandStatus") == "Timeout"
    r.wait_for("GBX_Status.Vented", 0, within_ms=70)  # the commands are back: taken again


@pytest.mark.dctsim_own_tcu
def test_the_excitation_trigger_switches_the_tool_in_near_the_hub_and_out_when_engaged(rig):
    r = rig(clutch="dry", shift="up", alignment=0.25, strategy="excitation-trigger")
    engage(r)
    switched = r.wait_for("TCU_SyncCmd.ExcitationEngage", 1, within_ms=150)
    position = [f for f in r.frames("GBX_SleevePosition") if f.t <= switched.t][-1]
    assert position.signals["SleevePosition"] >= load_calibration().excitation_trigger_mm
    r.wait_for("TCU_SyncStatus.SyncState", "Engaged", within_ms=150)
    r.wait_for("TCU_SyncCmd.ExcitationEngage", 0, within_ms=5)


@pytest.mark.dctsim_own_tcu
def test_with_no_ecu_the_test_drives_the_solenoids_itself(rig):
    r = rig(clutch="wet", shift="down", alignment=0.5, ecu=None)
    r.send("TCU_SyncCmd", ActiveSolenoid=1)
    r.wait_for("GBX_SleevePosition.SleevePosition", predicate=lambda mm: mm > 8.7, within_ms=200)
    r.step(5)
    assert r.plant.engaged and r.plant.phase == "engaged"


@pytest.mark.dctsim_own_tcu
def test_in_lockstep_over_the_bus_the_rig_gives_simulates_engagement_to_the_last_digit(rig):
    expected = dctsim.simulate("dry", "down", 0.5, "sleeve-override")
    r = rig(clutch="dry", shift="down", alignment=0.5, strategy="sleeve-override", clock="lockstep")
    engage(r)
    r.wait_for("TCU_SyncStatus.SyncState", "Engaged", within_ms=300)
    r.step(15)
    assert r.plant.engaged_at_s * 1e3 == pytest.approx(expected.duration_ms, abs=1e-4)
    assert r.signal("TCU_SyncStatus.EngagementTime") == pytest.approx(
        expected.ecu_engagement_time_ms, abs=1e-9
    )
    same = rig(clutch="dry", shift="down", alignment=0.5, strategy="sleeve-override", clock="inprocess")
    engage(same)
    same.step(round(r.now * 1e3) + 1)
    assert same.plant == r.plant  # every value of the plant's state, to the bit
    for message in ("GBX_SleevePosition", "GBX_Pressures", "TCU_SyncCmd", "TCU_SyncStatus"):
        assert same.frames(message) == r.frames(message), message


def test_a_users_ecu_that_keeps_its_own_time_runs_with_the_rig_in_real_time(rig):
    """The one real-time test of the suite: an ECU that does not answer SIM_Tick (bounded: 1 s). Its sleeve
    timeout is a tolerant 200 ms, and the gearbox's command timeout the SIL profile's, so that a loaded host
    does not make the test's verdict (nor the run invalid)."""
    ecu = [*USER_ECU, "--realtime", "--timeout-ms", "200"]
    r = rig(clutch="wet", shift="up", alignment=0.25, ecu=ecu, clock="realtime", timing="sil")
    assert r.clock == "realtime"
    engage(r)
    done = r.wait_for("TCU_SyncStatus.SyncState", "Engaged", within_ms=1000)
    assert 0.05 < done.t < 1.0 and r.plant.sleeve_mm > 8.5


def test_an_ecu_that_never_announces_itself_in_lockstep_is_one_clear_error_not_a_change_of_clock(rig):
    ecu = [*USER_ECU, "--realtime", "--timeout-ms", "200"]  # on its own clock: no TCU_TickAck Ready
    with pytest.raises(RigError, match=r"did not announce itself in lockstep .*within 2 s.*clock='realtime'"):
        rig(ecu=ecu, ecu_ready_s=2, clock="lockstep")
