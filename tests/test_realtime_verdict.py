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

ROOT = Path(__file__).resolve().parents[1]


def test_a_silence_beyond_its_receivers_timeout_makes_the_run_invalid_unless_a_fault_of_the_scenario_did_it():
    codec = Codec()
    gaps = GapMonitor(codec, {"GBX_SleevePosition": 0.005, "GBX_Pressures": 0.025}, warn=lambda _: None)
    for wall in (0.000, 0.001, 0.002, 0.0035, 0.0095, 0.018):  # 6 ms: within a cycle; then 8.5 ms
        gaps.see(codec.frame_id("GBX_SleevePosition"), wall)
    why = gaps.invalid(excused=set())
    assert why is not None and "the longest 8.5 ms of GBX_SleevePosition (its receiver waits 5 ms)" in why
    assert gaps.invalid(excused={"GBX_SleevePosition"}) is None  # the scenario dropped those frames itself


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
