"""The whole gearbox in the studies and replays the single synchroniser has: a sweep of its pre-selections
(same executors, same statistics, one table whatever the worker count) and a recorded drive replayed back to
back."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from dctsim.ground.errors import SweepError
from dctsim.scenarios.studies.sweep import load_spec, run_sweep

ROOT = Path(__file__).resolve().parents[1]
DCTSIM = [sys.executable, "-m", "dctsim"]

SPEC = """
[sweep]
name = "gearbox"
[base]
configuration = "gearbox"
start_gear = "3"
max_ms = 300
[grid]
gear = ["2", "4", "5"]
start_rpm = [800.0, 1400.0]
"""


def _spec(tmp_path: Path, text: str = SPEC):
    path = tmp_path / "spec.toml"
    path.write_text(text)
    return load_spec(path)


def test_a_gearbox_sweep_gives_one_table_on_one_and_two_workers(tmp_path):
    spec = _spec(tmp_path)
    one = run_sweep(spec, tmp_path / "one", workers=1)
    two = run_sweep(spec, tmp_path / "two", workers=2)
    assert one.rows == two.rows and one.summary == two.summary
    assert (tmp_path / "one" / "results.csv").read_bytes() == (tmp_path / "two" / "results.csv").read_bytes()
    rows = {(r["gear"], r["start_rpm"]): r for r in one.rows}
    assert len(rows) == 6
    for rpm in (800.0, 1400.0):
        for gear in ("2", "4"):  # the even shaft is free: both pre-select
            row = rows[(gear, rpm)]
            assert row["engaged"] and row["sync_state"] == "Engaged" and 30 < row["duration_ms"] < 150, row
            assert row["cone_contact_ms"] < row["synchronised_ms"] < row["duration_ms"]
        assert "on the shaft that 3 drives" in rows[("5", rpm)]["error"]  # 5th shares 3rd's shaft
    assert rows[("4", 1400.0)]["duration_ms"] > rows[("4", 800.0)]["duration_ms"]  # more slip to remove
    groups = {(s["gear"], s["strategy"]) for s in one.summary}
    assert ("4", "open-loop") in groups
    assert all(s["invalid"] == (s["gear"] == "5") for s in one.summary)  # each 5th row invalid, no other


def test_the_shipped_gearbox_sweep_runs_and_the_oil_side_shortens_each_pre_selection(tmp_path):
    spec = load_spec(ROOT / "scenarios" / "files" / "sweeps" / "preselect_gearbox.toml")
    result = run_sweep(spec, tmp_path / "shipped", workers=2)
    rows = [r for r in result.rows if r["engaged"]]
    assert len(result.rows) == 24 and len(rows) >= 16
    for low in (r for r in rows if r["plant.hydraulics.supply_bar"] == 15.0):
        high = next(
            r
            for r in rows
            if r["plant.hydraulics.supply_bar"] == 17.8
            and (r["gear"], r["start_rpm"]) == (low["gear"], low["start_rpm"])
        )
        assert high["duration_ms"] < low["duration_ms"], (low, high)
    # every pre-selection engages, or the TCU refuses it above its gear's slip limit (PreselectSlipTooHigh):
    # none hangs at the ring (the wet 2nd from 3rd at 1800 rpm did, at 15 bar, for the whole run)
    for r in result.rows:
        assert r["engaged"] or r["fault_code"] == "PreselectSlipTooHigh", r
    assert {r["start_rpm"] for r in result.rows if r["gear"] == "2" and not r["engaged"]} == {1800.0, 2400.0}


@pytest.mark.parametrize(
    "edit, needle",
    [
        (lambda t: t.replace('gear = ["2", "4", "5"]', ""), "base.gear: a gearbox sweep pre-selects a gear"),
        (
            lambda t: t + 'shift = ["up"]\n',
            "shift is not an axis of a gearbox",
        ),
        (lambda t: t.replace('gear = ["2", "4", "5"]', 'gear = ["9"]'), "'9' is not one of"),
        (lambda t: t.replace("[800.0, 1400.0]", "[800.0, 9000.0]"), "start_rpm 9000 is outside [0, 8000]"),
        (lambda t: t.replace('configuration = "gearbox"', 'configuration = "both"'), "base.configuration"),
        (lambda t: t.replace('start_gear = "3"', 'start_gear = "3"\nshift = "up"'), "base.shift: unknown"),
        (
            lambda t: t.replace('configuration = "gearbox"\nstart_gear = "3"\n', ""),
            "gear is not an axis of a single",
        ),
    ],
)
def test_bad_gearbox_sweeps_are_one_line_errors(tmp_path, edit, needle):
    with pytest.raises(SweepError) as failed:
        _spec(tmp_path, edit(SPEC))
    assert needle in str(failed.value) and "\n" not in str(failed.value), str(failed.value)


@pytest.mark.slow
def test_a_recorded_drive_replays_with_the_vehicle_played_and_matches(tmp_path):
    """A lockstep recording of a change of mind; its vehicle's frames played back to the live gearbox and
    TCU match the recording frame by frame — and with another shift schedule they do not."""
    drive = ROOT / "scenarios" / "files" / "drive" / "change-of-mind.toml"
    rec = tmp_path / "rec"
    made = subprocess.run(
        [*DCTSIM, "run", str(drive), "--out", str(rec), "--quiet"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert made.returncode == 0, made.stdout + made.stderr
    replay = [*DCTSIM, "replay", str(rec / "bus.log"), "--drive", "VEH", "--compare", "--quiet"]
    same = subprocess.run(
        [*replay, "--out", str(tmp_path / "a")], capture_output=True, text=True, timeout=300
    )
    assert same.returncode == 0, same.stdout + same.stderr
    assert "no divergence" in same.stdout and "rail 2/4: 2 at 71 ms → Engaged" in same.stdout
    other = subprocess.run(
        [*replay, "--out", str(tmp_path / "b"), "--cal", "schedule.down_idle_rpm=1800"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert other.returncode == 1 and "DIVERGED: first TCU_GearboxStatus.TargetGear" in other.stdout, (
        other.stdout
    )
