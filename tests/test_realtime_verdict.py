"""Real time has a verdict of its own: a run whose host fell behind beyond the timeouts under test cannot be
judged, and says so (INVALID, exit 3) instead of blaming the ECU for the timeout the host caused."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time
from pathlib import Path

import pytest
from shared import DCTSIM

from dctsim.dbc import Codec
from dctsim.scenarios.results.run import INVALID_EXIT, RunResult
from dctsim.scenarios.run.gaps import GapMonitor

pytest_plugins = ["pytester"]

ROOT = Path(__file__).resolve().parents[1]


def test_a_silence_beyond_its_receivers_timeout_makes_the_run_invalid_unless_a_fault_of_the_scenario_did_it():
    codec = Codec()
    gaps = GapMonitor(codec, {"GBX_SleevePosition": 0.005, "GBX_Pressures": 0.025}, warn=lambda _: None)
    for wall in (0.000, 0.001, 0.002, 0.0035, 0.0095, 0.018):  # 6 ms: within a cycle; then 8.5 ms
        gaps.see(codec.frame_id("GBX_SleevePosition"), wall)
    why = gaps.invalid(excused=set())
    assert why is not None and "the longest 8.5 ms of GBX_SleevePosition (its receiver waits 5 ms)" in why
    assert gaps.invalid(excused={"GBX_SleevePosition"}) is None  # the scenario dropped those frames itself


def test_the_longest_silence_counts_however_many_short_ones_came_after_it():
    """The monitor keeps its latest 100 gaps for the lateness notes; the verdict must not lose a 60 ms
    stall behind 150 later gaps that are within a receiver's tolerance (5–6 ms of a 5 ms timeout)."""
    codec = Codec()
    gaps = GapMonitor(codec, {"GBX_SleevePosition": 0.005}, warn=lambda _: None)
    sleeve = codec.frame_id("GBX_SleevePosition")
    wall = 0.0
    gaps.see(sleeve, wall)
    for step in (0.060, *[0.0055] * 150):
        wall += step
        gaps.see(sleeve, wall)
    why = gaps.invalid(excused=set())
    assert why is not None and "the longest 60.0 ms of GBX_SleevePosition" in why


def test_a_node_that_ran_later_than_its_inputs_timeout_makes_the_run_invalid():
    """A TCU whose ticks began 7 ms late sees its 5 ms inputs silent by its own clock, whatever the bus did
    (its frames waiting to be read)."""
    codec = Codec()
    gaps = GapMonitor(codec, {"GBX_SleevePosition": 0.005, "TCU_SyncCmd": 0.005}, warn=lambda _: None)
    late = {"TCU": {"lateness_max_ms": 7.3, "overruns": 4}, "GBX": {"lateness_max_ms": 0.4, "overruns": 0}}
    why = gaps.late_nodes(late)  # type: ignore[arg-type]
    assert why == (
        "the host could not keep real time: TCU ran up to 7.3 ms late (4 overruns), beyond its inputs' "
        "timeout of 5 ms"
    )
    assert gaps.late_nodes({"TCU": {"lateness_max_ms": 5.5, "overruns": 2}}) is None  # type: ignore[dict-item]


def test_an_invalid_run_is_neither_a_pass_nor_a_fail_and_exits_3():
    run = RunResult("x", "realtime", [], {}, "", 0, "", 0.0, invalid="the host could not keep real time: …")
    assert not run.ok and run.exit_code == INVALID_EXIT == 3
    assert run.verdict.startswith("INVALID: the host could not keep real time") and "FAIL" not in run.verdict
    assert run.to_json()["invalid"] == "the host could not keep real time: …"


def _gearbox_process(out: Path) -> int | None:
    """The pid of the run's gearbox node (``python -m dctsim plant … --summary OUT/GBX.json``)."""
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            argv = (entry / "cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        if b"plant" in argv and str(out / "GBX.json").encode() in argv:
            return int(entry.name)
    return None


@pytest.mark.slow
def test_a_real_time_run_on_a_loaded_host_is_reported_invalid_not_as_a_tcu_fault(tmp_path):
    """The one bounded real-time test of the verdict: the gearbox process held still for 60 ms of every 100
    (SIGSTOP/SIGCONT — a host that certainly does not keep real time, where CPU hogs only may) while the TCU
    watches its sleeve frames with the production 5 ms timeout. The TCU goes to SafeState, rightly for what
    it saw — and the run says the host caused it. (With CPU hogs on both cores as well, the runner itself
    is starved and reads the frames from before and after a stall back to back: a load it cannot measure
    is not this test's.)"""
    scenario = tmp_path / "long_realtime.toml"
    text = (ROOT / "scenarios" / "files" / "realistic" / "rig_wet_up_realtime.toml").read_text()
    scenario.write_text(text.replace("max_ms = 400", "max_ms = 1500"))
    out = tmp_path / "out"
    run = subprocess.Popen(
        [*DCTSIM, "run", str(scenario), "--out", str(out), "--json", "--quiet"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.monotonic() + 90
    pid = None
    while pid is None and time.monotonic() < deadline and run.poll() is None:
        pid = _gearbox_process(out)
        time.sleep(0.05)
    assert pid is not None, "the gearbox node never started"
    # held still for 60 ms of every 100 until the run ends (it ends when its sequence is done, ≈ 0.2 s)
    while run.poll() is None and time.monotonic() < deadline:
        try:
            os.kill(pid, signal.SIGSTOP)
            time.sleep(0.06)
            os.kill(pid, signal.SIGCONT)
        except ProcessLookupError:
            break
        time.sleep(0.04)
    stdout, stderr = run.communicate(timeout=120)
    result = json.loads(stdout)
    assert run.returncode == INVALID_EXIT, (run.returncode, result["verdict"], stderr[-2000:])
    assert result["verdict"].startswith("INVALID: the host could not keep real time")
    assert "the longest" in result["invalid"] and "of GBX_" in result["invalid"]
    assert "GBX late up to" in result["invalid"] and "overruns" in result["invalid"]  # the nodes' own figures


STALLED_RIG_SUITE = """
import time

import pytest

from dctsim import Rig, RigInvalid


def _stalled_engagement(rig):
    rig.step(20)
    rig.send("VEH_ShiftRequest", SyncRequest="Engage")
    time.sleep(0.3)  # the test's own process stalls: its shift request frames stop for 300 ms
    rig.step(300)
    return rig.signal("TCU_SyncStatus.SyncState")


def test_through_the_fixture(rig):
    r = rig(clock="realtime")
    assert _stalled_engagement(r) is not None  # holds; the run is invalid all the same


def test_with_the_context_manager():
    with pytest.raises(RigInvalid, match="INVALID: the host could not keep real time"):
        with Rig(clock="realtime", max_s=5) as r:
            _stalled_engagement(r)
            assert r.invalid is not None and r.realtime["rig"]["late_ticks"] > 0
"""


@pytest.mark.slow
def test_a_real_time_rig_whose_test_stalls_is_reported_invalid(pytester):
    """The one bounded real-time test of the rig's verdict: a test that stalls its own process for 300 ms
    (the rig is then late with the shift request the TCU times out after 50 ms) is INVALID — its own status
    in the summary, its reason in JUnit XML — not passed though its assertion holds; ``with Rig(…)`` raises
    RigInvalid."""
    pytester.makepyfile(test_stalled=STALLED_RIG_SUITE)
    xml = pytester.path / "report.xml"
    result = pytester.runpytest_subprocess("-p", "no:cacheprovider", "-rA", f"--junitxml={xml}")
    result.stdout.fnmatch_lines(["*1 passed*1 invalid*"])
    assert result.ret == pytest.ExitCode.TESTS_FAILED
    report = xml.read_text(encoding="utf-8")
    assert "INVALID: the host could not keep real time" in report
    assert "VEH_ShiftRequest" in report and "the rig" in report and "ticks late" in report
