"""Drive sequences in files (scenarios.format.drive): the shipped ones, a user's own, and bad ones."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from dctsim.ground.errors import ScenarioError
from dctsim.scenarios.format.drive import DRIVE_FILES, load_drive
from dctsim.scenarios.nodes.vehicle import SEQUENCES
from dctsim.scenarios.wirings.drive import run_drive, sequence_named

OWN = """
description = "3rd at 1200 rpm; the driver asks for 2nd at 30 ms, then for 4th again at 400 ms"
[drive]
start_gear = "3"
start_rpm = 1200
duration_ms = 900

[[drive.step]]
at_ms = 0
rate_rpm_s = 0
pedal = 0.3

[[drive.step]]
at_ms = 30
rate_rpm_s = 0
pedal = 0.3
request = "2"

[[drive.step]]
at_ms = 400
rate_rpm_s = 0
pedal = 0.3
request = "4"
"""


def test_the_shipped_sequences_are_the_files():
    assert sorted(SEQUENCES) == sorted(p.stem for p in DRIVE_FILES.glob("*.toml"))
    launch = SEQUENCES["launch"]
    assert (launch.start_gear, launch.start_rpm, launch.duration_s) == ("1", 400.0, 4.0)
    assert SEQUENCES["kick-down"].preselected == ("6",)
    assert (
        SEQUENCES["change-of-mind"].steps[1].at_s == 0.03
        and SEQUENCES["change-of-mind"].steps[1].request == "2"
    )
    assert all(s.description for s in SEQUENCES.values())


def test_a_copy_of_a_shipped_file_drives_the_same_frames(tmp_path):
    own = tmp_path / "my-change.toml"
    own.write_text((DRIVE_FILES / "change-of-mind.toml").read_text())
    mine = run_drive(own, "dry", "batch", tmp_path / "mine")
    shipped = run_drive("change-of-mind", "dry", "batch", tmp_path / "shipped")
    assert mine.sequence == "my-change"
    assert (tmp_path / "mine" / "bus.log").read_bytes() == (tmp_path / "shipped" / "bus.log").read_bytes()
    assert mine.shifts == shipped.shifts


def test_a_user_s_sequence_is_driven_as_written(tmp_path):
    own = tmp_path / "two-minds.toml"
    own.write_text(OWN)
    result = run_drive(own, "wet", "batch")
    requests = result.engagements["2/4"]
    assert [r["state"] for r in requests][-2:] == ["ENGAGED", "ENGAGED"]  # 2nd, then 4th again
    assert result.summaries["TCU"]["rails"]["2/4"]["side"] == "4"
    assert result.summaries["GBX"]["engaged"]["even"] == "4"


@pytest.mark.parametrize(
    "edit, needle",
    [
        (lambda t: t.replace("[drive]", "[drive"), "TOML syntax error"),
        (lambda t: t.replace("[drive]", "[drives]"), "drives: unknown field"),
        (
            lambda t: t.replace('start_gear = "3"', 'start_gear = "R"'),
            "drive.start_gear: 'R' is not a gear here",
        ),
        (lambda t: t.replace("start_rpm = 1200", "start_rpm = -5"), "drive.start_rpm: -5.0 is not within"),
        (lambda t: t.replace("duration_ms = 900", "duration_ms = 0"), "drive.duration_ms"),
        (
            lambda t: t.replace("duration_ms = 900", 'duration_ms = "long"'),
            "drive.duration_ms: expected float",
        ),
        (lambda t: t.replace('pedal = 0.3\nrequest = "2"', "pedal = 1.5"), "drive.step[1].pedal: 1.5"),
        (lambda t: t.replace("at_ms = 400", "at_ms = 20"), "drive.step[2].at_ms: 20: after the step before"),
        (
            lambda t: t.replace("at_ms = 0", "at_ms = 10", 1),
            "drive.step[0].at_ms: 10: the first step starts at 0",
        ),
        (lambda t: t.replace('request = "4"', 'request = "9"'), "drive.step[2].request: '9' is not a gear"),
        (
            lambda t: t.replace('rate_rpm_s = 0\npedal = 0.3\nrequest = "2"', "pedal = 0.3"),
            "step[1].rate_rpm_s",
        ),
        (
            lambda t: t.replace("duration_ms = 900", 'duration_ms = 900\npreselected = ["5"]'),
            "drive.preselected",
        ),
        (
            lambda t: t.replace("duration_ms = 900", 'duration_ms = 900\npreselected = ["2", "4"]'),
            "at most one",
        ),
        (lambda t: t.replace("[[drive.step]]", "[[drive.steps]]", 1), "drive.steps: unknown field"),
        (lambda t: t.split("[[drive.step]]")[0], "drive.step: missing"),
    ],
)
def test_bad_drive_files_say_what_and_where(tmp_path, edit, needle):
    bad = tmp_path / "bad.toml"
    bad.write_text(edit(OWN))
    with pytest.raises(ScenarioError) as failed:
        load_drive(bad)
    assert str(failed.value).startswith(f"{bad}: ") and needle in str(failed.value), str(failed.value)
    assert "\n" not in str(failed.value)


def test_the_command_line_takes_a_file_and_refuses_a_bad_one_in_one_line(tmp_path):
    own = tmp_path / "two-minds.toml"
    own.write_text(OWN)
    dctsim = [sys.executable, "-m", "dctsim", "drive"]
    ok = subprocess.run([*dctsim, str(own)], capture_output=True, text=True, timeout=120)
    assert ok.returncode == 0, ok.stderr
    assert ok.stdout.startswith("two-minds (wet clutch, batch):")
    for arg, needle in ((str(tmp_path / "none.toml"), "none.toml"), ("sprint", "no such drive sequence")):
        bad = subprocess.run([*dctsim, arg], capture_output=True, text=True, timeout=120)
        lines = [ln for ln in bad.stderr.splitlines() if ln.strip()]
        assert bad.returncode == 2 and len(lines) == 1 and needle in bad.stderr, bad.stderr
        assert "Traceback" not in bad.stderr


def test_a_sequence_made_in_code_runs_in_batch_only(tmp_path):
    made = load_drive(_write(tmp_path, OWN))
    made.path = None
    with pytest.raises(Exception, match="made in code, it runs in batch"):
        run_drive(made, "wet", "lockstep", tmp_path / "out")
    assert sequence_named(made) is made


@pytest.mark.slow
def test_a_file_s_sequence_in_lockstep_over_the_bus_is_its_batch_run(tmp_path):
    """The node processes read the user's file (by its path), not a shipped sequence of the same name."""
    own = _write(tmp_path, OWN.replace("duration_ms = 900", "duration_ms = 450"), "launch.toml")
    over = run_drive(own, "dry", "lockstep", tmp_path / "bus")
    run_drive(own, "dry", "batch", tmp_path / "batch")
    clock = {f" {i:03X}#" for i in range(1, 6)}  # SIM_Tick, SIM_Control, the acks: lockstep's own
    node_frames = [ln for ln in over.log_path.read_text().splitlines() if not any(c in ln for c in clock)]
    assert node_frames == (tmp_path / "batch" / "bus.log").read_text().splitlines()
    assert over.summaries["VEH"]["gear"] == "3"  # this file's start, not the shipped launch's 1st


def _write(folder: Path, text: str, name: str = "own.toml") -> Path:
    path = folder / name
    path.write_text(text)
    return path
