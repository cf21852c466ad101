"""The rig itself (``dctsim.Rig``): its errors and messages, over the bus as in process; the pytest plugin's
fixture, ``--dctsim-keep`` and time bound; the README's example run as written. The example suite an ECU
engineer writes is ``test_ecu_suite.py``."""

from __future__ import annotations

from pathlib import Path

import pytest

import dctsim
from dctsim.ground.errors import RigError


def engage(rig, gear=4):
    rig.send("VEH_ShiftRequest", SyncRequest="Engage", TargetGear=gear)


@pytest.mark.parametrize("clock", ["inprocess", "lockstep"])
def test_a_failed_wait_says_what_the_signal_did(clock):
    with dctsim.Rig(clutch="wet", clock=clock) as rig:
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


def _run_suite(pytester, *options):
    """SUITE in a pytester folder of its own (rigs bounded to 1 s): its one pass and two failures."""
    pytester.makepyfile(test_suite=SUITE)
    pytester.makeini("[pytest]\ndctsim_max_s = 1\n")
    result = pytester.runpytest_subprocess(*options, "-p", "no:cacheprovider")
    result.assert_outcomes(passed=1, failed=2)
    return result


def test_the_rig_fixture_keeps_a_failing_tests_log_and_trace_and_reports_its_last_frames(pytester):
    keep = pytester.path / "kept"
    result = _run_suite(pytester, f"--dctsim-keep={keep}")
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


def test_the_readmes_gearbox_testing_example_runs_as_written(pytester):
    text = (Path(__file__).resolve().parents[1] / "README.md").read_text(encoding="utf-8")
    block = text.split("<!-- example: testing-your-gearbox -->\n```python\n", 1)[1].split("```", 1)[0]
    assert len(block.strip().splitlines()) >= 12
    pytester.makepyfile(test_my_gearbox=block)
    result = pytester.runpytest_subprocess("-p", "no:cacheprovider")
    result.assert_outcomes(passed=2)


def test_results_and_summaries_name_states_faults_and_statuses_as_the_dbc_does():
    from dctsim.dbc import Codec
    from dctsim.scenarios.format import load_scenario
    from dctsim.scenarios.run.batch import run_sequence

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
    import dctsim.scenarios.rig.history as history

    monkeypatch.setattr(history, "HISTORY", 20)  # each message keeps its last 20 frames
    with dctsim.Rig(clutch="wet") as rig:
        rig.step(100)  # 100 sleeve frames seen, 20 kept
        assert len(rig.frames("GBX_SleevePosition")) == 20
        engage(rig)
        rig.wait_for("TCU_SyncStatus.SyncState", "Engaged", within_ms=150)


def test_options_the_rig_over_the_bus_cannot_take_are_one_clear_error():
    with pytest.raises(RigError, match="one of 'inprocess', 'lockstep', 'realtime'"):
        dctsim.Rig(clock="fast")
    with pytest.raises(RigError, match="a command runs on a bus"):
        dctsim.Rig(ecu="my_ecu --bus {bus}", clock="inprocess")
    with pytest.raises(RigError, match="trace is kept in process"):
        dctsim.Rig(clock="lockstep", trace=True)
    with pytest.raises(RigError, match=r"cannot start TCU \(/nonexistent/ecu\)"):
        dctsim.Rig(ecu=["/nonexistent/ecu", "{bus}"], clock="lockstep")


def test_in_lockstep_with_our_tcu_the_gearbox_steps_in_the_test_s_process_and_the_tcu_is_the_process():
    with dctsim.Rig(clutch="wet", clock="lockstep") as rig:
        assert sorted(rig.engine.supervisor.procs) == ["TCU"]  # one process: the ECU, on the bus
        engage(rig)
        rig.wait_for("TCU_SyncStatus.SyncState", "Engaged", within_ms=200)
        rig.step(2)
        assert rig.gearbox.plant.engaged and rig.plant.engaged
        assert rig.plant.sleeve_mm == pytest.approx(rig.gearbox.plant.sensors().sleeve_position_mm)


def test_over_the_bus_a_users_ecus_frames_take_no_fault_and_the_gearbox_is_anothers_process():
    import sys

    ecu = [sys.executable, str(Path(__file__).resolve().parent / "clients" / "dbc_only_tcu.py"), "{bus}"]
    with dctsim.Rig(ecu=ecu) as rig:
        assert rig.clock == "lockstep"
        with pytest.raises(RigError, match="its sender TCU is a user's ECU"):
            rig.inject("drop", "TCU_SyncCmd")
        with pytest.raises(RigError, match="runs in another process"):
            rig.gearbox  # noqa: B018
        rig.step(3)
        assert rig.plant.time_s == pytest.approx(0.002)


# -- every input checked at the call, in one line naming the argument ---------------------------------------
@pytest.mark.parametrize(
    "call, needle",
    [
        (
            lambda r: r.inject("dorp", "GBX_SleevePosition"),
            r"rig.inject\('dorp', 'GBX_SleevePosition'\): kind: 'dorp' is not one of drop",
        ),
        (lambda r: r.inject("corrupt", "GBX_SleevePosition", byte=9), r"byte: must be 0…3"),
        (
            lambda r: r.inject("stuck", "GBX_SleevePosition"),
            r"signal: missing \(the signal to force: SleevePosition\)",
        ),
        (
            lambda r: r.inject("stuck", "GBX_SleevePosition", signal="Nope"),
            r"signal: 'Nope' is not a signal of GBX_SleevePosition",
        ),
        (lambda r: r.inject("drop", "GBX_SleevePosition", colour=3), r"colour: unknown field"),
        (lambda r: r.inject("drop", "GBX_Nope"), r"message: no message 'GBX_Nope' in the DBC"),
        (lambda r: r.inject("drop"), r"rig.inject\('drop'\): message: missing"),
        (lambda r: r.inject("drop", "GBX_SleevePosition", for_ms=-1), r"for_ms = -1: a duration in ms, > 0"),
        (lambda r: r.inject("drop", "GBX_SleevePosition", from_ms=3), r"from_ms is the call's own"),
        (lambda r: r.inject("kill", node="TCU"), r"a rig does not kill its nodes"),
        (lambda r: r.inject("seize", rail="2/4"), r"a seized rail is the whole gearbox's fault"),
        (
            lambda r: r.wait_for("TCU_SyncStatus.SyncState", "Engagd", within_ms=5),
            r"'Engagd' is not a value SyncState can take \(Idle, Engaging",
        ),
        (
            lambda r: r.wait_for("TCU_SyncStatus.SyncState", "Idle", within_ms=-5),
            r"within_ms = -5: a duration in ms, ≥ 0",
        ),
        (lambda r: r.step(0.5), r"rig.step\(0.5\): a duration in ms, a whole number of ticks of 1 ms"),
        (lambda r: r.step(-1), r"rig.step\(-1\)"),
        (lambda r: r.step(float("nan")), r"rig.step\(nan\)"),
    ],
)
def test_a_bad_rig_input_is_one_line_at_the_call_and_the_rig_goes_on(call, needle):
    with dctsim.Rig() as rig:
        with pytest.raises(RigError, match=needle) as refused:
            call(rig)
        assert "\n" not in str(refused.value)
        rig.step(2)  # nothing was half-applied: the rig steps on
        assert rig.signal("TCU_SyncStatus.SyncState") == "Idle" and rig.now == pytest.approx(0.001)


@pytest.mark.parametrize(
    "options, needle",
    [
        (
            {"cal": {"override.max_retries": 99}},
            r"^Rig\(cal=…\): override.max_retries = 99: outside \[0, 15\]$",
        ),
        ({"cal": {"override.nope": 1}}, r"^Rig\(cal=…\): unknown key 'override.nope'$"),
        ({"set": {"hydraulics.nope": 1}}, r"^Rig\(set=…\) hydraulics.nope=1: unknown key"),
        ({"set": [1]}, r"^Rig\(set=\[1\]\): a mapping of key → value$"),
    ],
)
def test_overrides_are_checked_at_the_rig_and_named_as_the_rigs(options, needle):
    with pytest.raises(RigError, match=needle):
        dctsim.Rig(**options)


def test_a_checked_fault_still_acts():
    with dctsim.Rig() as rig:
        rig.step(5)
        rig.inject("drop", "GBX_SleevePosition", for_ms=20)
        seen = rig.count("GBX_SleevePosition")
        rig.step(20)
        assert rig.count("GBX_SleevePosition") == seen  # dropped for its 20 ms
        rig.step(5)
        assert rig.count("GBX_SleevePosition") > seen


def test_junit_xml_carries_the_failing_signals_history_and_the_last_frames(pytester):
    import xml.etree.ElementTree as ET

    xml = pytester.path / "report.xml"
    _run_suite(pytester, f"--junitxml={xml}")
    cases = {c.get("name"): c for c in ET.parse(xml).getroot().iter("testcase")}
    failure = cases["test_waits_for_what_never_comes"].find("failure")
    assert failure is not None
    text = failure.text or ""
    assert "did not become 'Failed' within 50 ms" in text
    assert "its last values: 'Engaging' from 0.0 ms" in text
    assert "dctsim: the last frames" in text and "TCU_SyncStatus: SyncState='Engaging'" in text


def test_inject_says_when_its_fault_begins_and_latency_ms_measures_the_detection_from_it():
    with dctsim.Rig(clutch="wet", shift="up") as rig:
        engage(rig)
        rig.wait_for("GBX_SleevePosition.SleevePosition", predicate=lambda mm: mm > 3.0, within_ms=100)
        now = rig.t
        begins = rig.inject("drop", "GBX_SleevePosition")
        assert begins == pytest.approx(now + rig.period)  # from the next tick
        latency = rig.latency_ms("TCU_SyncStatus.SyncState", "SafeState", since_s=begins, within_ms=20)
        assert 4.0 <= latency <= 6.0 + 1e-9  # five missed 1 ms frames make the timeout
        assert rig.t * 1e3 == pytest.approx(begins * 1e3 + latency)


def test_a_kept_asc_log_is_dated_when_the_rig_ran_its_frames_in_simulated_time(tmp_path):
    import datetime

    import can

    with dctsim.Rig() as rig:
        rig.step(20)
        path = rig.write_log(tmp_path / "bus.asc")
    text = path.read_text()
    block = next(line for line in text.splitlines() if line.startswith("Begin Triggerblock"))
    assert str(datetime.date.today().year) in block and "1970" not in block
    frames = list(can.LogReader(str(path)))
    assert frames and frames[-1].timestamp - frames[0].timestamp <= 0.02  # 20 ms of simulated time


def test_an_html_report_shows_each_failing_rig_test_s_waited_signals_and_its_bus_log(pytester):
    pytest.importorskip("pytest_html")
    html = pytester.path / "report.html"
    _run_suite(pytester, f"--html={html}", "--self-contained-html")
    import html as markup
    import json
    import re

    blob = re.search(r'data-jsonblob="([^"]*)"', html.read_text(encoding="utf-8"))
    assert blob is not None
    tests = json.loads(markup.unescape(blob.group(1)))["tests"]
    extras = {
        name.split("::")[-1]: [(x["name"], x["format_type"]) for run in runs for x in run.get("extras", [])]
        for name, runs in tests.items()
    }
    assert extras["test_waits_for_what_never_comes"] == [
        ("rig 0: the signals it waited on", "image"),
        ("rig 0: bus.asc", "text"),
    ]
    assert extras["test_runs_past_its_bound"] == [("rig 0: bus.asc", "text")]  # it waited on nothing
    assert extras["test_engages"] == []
