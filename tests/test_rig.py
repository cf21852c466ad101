"""ECU tests as an engineer writes them against the rig (``dctsim.Rig``, in process, deterministic): each
reads as a line of a test specification (the README's "Testing your ECU logic" points here), then the pytest
plugin's fixture, ``--dctsim-keep`` and time bound, and the README's example run as written."""

from __future__ import annotations

from pathlib import Path

import pytest

import dctsim
from dctsim.scenarios.wirings.rig import RigError


def engage(rig, gear=4):
    rig.send("VEH_ShiftRequest", SyncRequest="Engage", TargetGear=gear)


def test_open_loop_engages_within_100_ms_and_reports_its_time():
    with dctsim.Rig(clutch="wet", shift="up", alignment=0.25) as rig:
        engage(rig)
        done = rig.wait_for("TCU_SyncStatus.SyncState", "Engaged", within_ms=100)
        assert rig.signal("TCU_SyncStatus.FaultCode") == "None"
        assert done.signals["EngagementTime"] == pytest.approx(done.t * 1e3, abs=1.0)  # from the request at 0


def test_the_rig_in_process_gives_simulates_engagement_to_the_last_digit():
    expected = dctsim.simulate("dry", "down", 0.5, "sleeve-override")
    with dctsim.Rig(clutch="dry", shift="down", alignment=0.5, strategy="sleeve-override") as rig:
        engage(rig)
        rig.wait_for("TCU_SyncStatus.SyncState", "Engaged", within_ms=300)
        rig.step(15)
        assert rig.gearbox.plant.events()["engaged"] * 1e3 == pytest.approx(expected.duration_ms, abs=1e-4)


def test_the_override_fires_on_a_detrimental_alignment_and_not_on_a_favourable_one():
    for alignment, overrides in ((0.25, 1), (0.75, 0)):
        with dctsim.Rig(clutch="wet", shift="up", alignment=alignment, strategy="sleeve-override") as rig:
            engage(rig)
            rig.wait_for("TCU_SyncStatus.SyncState", "Engaged", within_ms=300)
            assert rig.signal("TCU_SyncStatus.OverrideCount") == overrides, alignment


def test_the_tcu_goes_to_safe_state_within_6_ms_of_losing_the_sleeve_signal():
    """5 missed 1 ms frames make the timeout; the status goes out at once on the change."""
    with dctsim.Rig(clutch="wet", shift="up") as rig:
        engage(rig)
        rig.wait_for("GBX_SleevePosition.SleevePosition", predicate=lambda mm: mm > 3.0, within_ms=100)
        lost_at = rig.now
        rig.inject("drop", "GBX_SleevePosition")
        safe = rig.wait_for("TCU_SyncStatus.SyncState", "SafeState", within_ms=20)
        assert safe.t - lost_at <= 6e-3 + 1e-9
        assert rig.signal("TCU_SyncStatus.FaultCode") == "SleeveSignalTimeout"
        cmd = rig.frames("TCU_SyncCmd")[-1].signals
        assert (cmd["ActiveSolenoid"], cmd["IdleSolenoid"]) == (0, 0)  # both solenoids off


def test_a_corrupt_sleeve_signal_is_an_e2e_fault_not_a_timeout():
    with dctsim.Rig(clutch="wet", shift="up") as rig:
        engage(rig)
        rig.step(30)
        rig.inject("corrupt", "GBX_SleevePosition", byte=1)
        rig.wait_for("TCU_SyncStatus.SyncState", "SafeState", within_ms=10)
        assert rig.signal("TCU_SyncStatus.FaultCode") == "SleeveSignalE2E"


def test_the_gearbox_vents_when_the_command_frames_stop():
    with dctsim.Rig(clutch="wet", shift="up") as rig:
        engage(rig)
        rig.step(30)
        rig.inject("drop", "TCU_SyncCmd", for_ms=50)
        rig.wait_for("GBX_Status.Vented", 1, within_ms=20)  # 5 ms to the timeout, GBX_Status every 10 ms
        assert rig.signal("GBX_Status.CommandStatus") == "Timeout"
        rig.wait_for("GBX_Status.Vented", 0, within_ms=70)  # the commands are back: taken again


def test_disengage_returns_the_sleeve_to_neutral():
    with dctsim.Rig(clutch="dry", shift="down", alignment=0.5) as rig:
        engage(rig)
        rig.wait_for("TCU_SyncStatus.SyncState", "Engaged", within_ms=150)
        rig.send("VEH_ShiftRequest", SyncRequest="Disengage")
        rig.wait_for("TCU_SyncStatus.SyncState", "Idle", within_ms=300)
        assert abs(rig.plant.sleeve_mm) < 0.5 and not rig.plant.engaged


def test_the_status_echoes_the_request_it_serves():
    with dctsim.Rig() as rig:
        rig.step(20)
        assert rig.signal("TCU_SyncStatus.ServedRequest") == "None"
        engage(rig)
        rig.wait_for("TCU_SyncStatus.ServedRequest", "Engage", within_ms=20)


def test_the_excitation_trigger_switches_the_tool_in_near_the_hub_and_out_when_engaged():
    with dctsim.Rig(clutch="dry", shift="up", alignment=0.25, strategy="excitation-trigger") as rig:
        engage(rig)
        switched = rig.wait_for("TCU_SyncCmd.ExcitationEngage", 1, within_ms=150)
        position = [f for f in rig.frames("GBX_SleevePosition") if f.t <= switched.t][-1]
        assert position.signals["SleevePosition"] >= 5.7  # the calibrated trigger
        rig.wait_for("TCU_SyncStatus.SyncState", "Engaged", within_ms=150)
        rig.wait_for("TCU_SyncCmd.ExcitationEngage", 0, within_ms=5)


def test_with_no_ecu_the_test_drives_the_solenoids_itself():
    with dctsim.Rig(clutch="wet", shift="down", alignment=0.5, ecu=None) as rig:
        rig.send("TCU_SyncCmd", ActiveSolenoid=1)
        rig.wait_for("GBX_SleevePosition.SleevePosition", predicate=lambda mm: mm > 8.7, within_ms=200)
        rig.step(5)
        assert rig.plant.engaged and rig.plant.phase == "engaged"


def test_a_failed_wait_says_what_the_signal_did():
    with dctsim.Rig(clutch="wet") as rig:
        rig.step(10)
        engage(rig)
        with pytest.raises(dctsim.WaitTimeout) as failed:
            rig.wait_for("TCU_SyncStatus.SyncState", "Engaged", within_ms=30)
    text = str(failed.value)
    assert text.startswith("TCU_SyncStatus.SyncState did not become 'Engaged' within 30 ms (t = 39.0 ms)")
    assert "its last values: 'Idle' from 0.0 ms, 'Engaging' from " in text


def test_names_the_dbc_does_not_have_are_one_clear_error():
    with dctsim.Rig() as rig:
        with pytest.raises(RigError, match=r"no signal 'Request' \(it has SyncRequest, TargetGear\)"):
            rig.send("VEH_ShiftRequest", Request=1)
        with pytest.raises(RigError, match=r"SyncRequest = 'Go' is not one of None, Engage, Disengage"):
            rig.send("VEH_ShiftRequest", SyncRequest="Go")
        with pytest.raises(RigError, match="the test plays VEH_ShiftRequest, VEH_DriveState"):
            rig.send("GBX_SleevePosition", SleevePosition=1.0)
        with pytest.raises(RigError, match="has no signal 'State'"):
            rig.signal("TCU_SyncStatus.State")


# -- the pytest plugin -------------------------------------------------------------------------------------
pytest_plugins = ["pytester"]

SUITE = """
def test_engages(rig):
    r = rig(clutch="wet", shift="up", alignment=0.25)
    r.send("VEH_ShiftRequest", SyncRequest="Engage", TargetGear=4)
    r.wait_for("TCU_SyncStatus.SyncState", "Engaged", within_ms=150)

def test_waits_for_what_never_comes(rig):
    r = rig(clutch="wet")
    r.send("VEH_ShiftRequest", SyncRequest="Engage", TargetGear=4)
    r.wait_for("TCU_SyncStatus.SyncState", "Failed", within_ms=50)

def test_runs_past_its_bound(rig):
    rig().step(2000)
"""


def test_the_rig_fixture_keeps_a_failing_tests_log_and_trace_and_reports_its_last_frames(pytester):
    pytester.makepyfile(test_suite=SUITE)
    pytester.makeini("[pytest]\ndctsim_max_s = 1\n")
    keep = pytester.path / "kept"
    result = pytester.runpytest_subprocess(f"--dctsim-keep={keep}", "-p", "no:cacheprovider")
    result.assert_outcomes(passed=1, failed=2)
    result.stdout.fnmatch_lines(
        [
            "*WaitTimeout: TCU_SyncStatus.SyncState did not become 'Failed' within 50 ms*",
            "*dctsim: the last frames*",
            "*TCU_SyncStatus: SyncState='Engaging'*",
            "*RigError: the rig passed its time bound of 1 s*",
        ]
    )
    kept = sorted(p.relative_to(keep).as_posix() for p in keep.rglob("*") if p.is_file())
    assert kept == [
        "test_suite.py_test_runs_past_its_bound/rig0/bus.asc",
        "test_suite.py_test_runs_past_its_bound/rig0/trace.csv",
        "test_suite.py_test_waits_for_what_never_comes/rig0/bus.asc",
        "test_suite.py_test_waits_for_what_never_comes/rig0/trace.csv",
    ]
    import can

    frames = list(can.LogReader(str(keep / "test_suite.py_test_waits_for_what_never_comes/rig0/bus.asc")))
    assert len(frames) > 100 and not any(m.is_extended_id for m in frames)


def test_the_readmes_testing_example_runs_as_written(pytester):
    text = (Path(__file__).resolve().parents[1] / "README.md").read_text(encoding="utf-8")
    block = text.split("<!-- example: testing-your-ecu -->\n```python\n", 1)[1].split("```", 1)[0]
    assert len(block.strip().splitlines()) >= 15
    pytester.makepyfile(test_my_ecu=block)
    result = pytester.runpytest_subprocess("-p", "no:cacheprovider")
    result.assert_outcomes(passed=2)


def test_results_and_summaries_name_states_faults_and_statuses_as_the_dbc_does():
    from dctsim.dbc import Codec
    from dctsim.scenarios.format import load_scenario
    from dctsim.scenarios.wirings.batch import run_sequence

    codec = Codec()
    (result,), nodes = run_sequence(load_scenario("scenarios/files/faults/sleeve_frames_dropped.toml"))
    tcu, gbx = nodes.ecu.summary(), nodes.gearbox.summary()
    states = set(codec.choices("TCU_SyncStatus", "SyncState").values())
    faults = set(codec.choices("TCU_SyncStatus", "FaultCode").values())
    assert (result.sync_state, result.fault_code) == ("SafeState", "SleeveSignalTimeout")
    assert tcu["sync_state"] in states and tcu["fault_code"] in faults
    assert {e["fault"] for e in tcu["fault_log"]} <= faults and {
        e["state"] for e in tcu["fault_log"]
    } <= states
    assert set(tcu["faults"]) <= faults and {r["state"] for r in tcu["requests"] if "state" in r} <= states
    inputs = set(codec.choices("TCU_SyncStatus", "SleeveInputStatus").values())
    assert tcu["sleeve_input"] in inputs and tcu["pressure_input"] in inputs
    assert gbx["command_status"] in set(codec.choices("GBX_Status", "CommandStatus").values())


def test_wait_for_sees_new_frames_after_the_kept_history_is_full(monkeypatch):
    import dctsim.scenarios.wirings.rig as rig_module

    monkeypatch.setattr(rig_module, "HISTORY", 20)  # each message keeps its last 20 frames
    with dctsim.Rig(clutch="wet") as rig:
        rig.step(100)  # 100 sleeve frames seen, 20 kept
        assert len(rig.frames("GBX_SleevePosition")) == 20
        engage(rig)
        rig.wait_for("TCU_SyncStatus.SyncState", "Engaged", within_ms=150)
