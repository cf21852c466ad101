"""Scenario files of the whole gearbox (``[gearbox]``): the shipped drives, a user's own, bad ones, and the
commands that run them — ``dctsim run`` in each clock, ``dctsim drive`` its short form."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from dctsim.ground.errors import ScenarioError
from dctsim.scenarios.format import dump_scenario, load_scenario, shipped_scenarios
from dctsim.scenarios.run import batch

ROOT = Path(__file__).resolve().parents[1]
DRIVES = ROOT / "scenarios" / "files" / "drive"
DCTSIM = [sys.executable, "-m", "dctsim"]

OWN = """
description = "3rd at 1200 rpm; the driver asks for 2nd at 30 ms, then for 4th again at 400 ms"
[plant]
clutch = "wet"
[gearbox]
start_gear = "3"
start_rpm = 1200

[[gearbox.step]]
at_ms = 0
rate_rpm_s = 0
pedal = 0.3

[[gearbox.step]]
at_ms = 30
rate_rpm_s = 0
pedal = 0.3
request = "2"

[[gearbox.step]]
at_ms = 400
rate_rpm_s = 0
pedal = 0.3
request = "4"

[run]
max_ms = 900
"""


def _write(folder: Path, text: str, name: str = "own.toml") -> Path:
    path = folder / name
    path.write_text(text)
    return path


def test_the_shipped_drives_are_gearbox_scenarios():
    drives = {p.stem: load_scenario(p) for p in sorted(DRIVES.glob("*.toml"))}
    assert sorted(drives) == ["change-of-mind", "coast-down", "kick-down", "launch"]
    assert all(sc.gearbox and sc.drive is not None and sc.description for sc in drives.values())
    launch = drives["launch"].drive
    assert launch is not None and (launch.start_gear, launch.start_rpm) == ("1", 400.0)
    assert drives["launch"].max_s == 4.0
    assert drives["kick-down"].drive.preselected == ("6",)  # type: ignore[union-attr]
    mind = drives["change-of-mind"].drive
    assert mind is not None and mind.steps[1].at_s == 0.03 and mind.steps[1].request == "2"
    assert {p for p in shipped_scenarios() if p.parent == DRIVES} == set(DRIVES.glob("*.toml"))


@pytest.mark.parametrize(
    "path",
    sorted(DRIVES.glob("*.toml")) + sorted((ROOT / "scenarios/files/gearbox").glob("*.toml")),
    ids=lambda p: p.stem,
)
def test_a_gearbox_scenario_written_back_reads_the_same(tmp_path, path):
    sc = load_scenario(path)
    again = load_scenario(_write(tmp_path, dump_scenario(sc)))
    assert again.with_(path=None, name=sc.name) == sc.with_(path=None)


def test_a_copy_of_a_shipped_file_drives_the_same_frames(tmp_path):
    own = _write(tmp_path, (DRIVES / "change-of-mind.toml").read_text(), "my-change.toml")
    mine = batch.run(load_scenario(own), out=tmp_path / "mine")
    shipped = batch.run(load_scenario(DRIVES / "change-of-mind.toml"), out=tmp_path / "shipped")
    assert mine.scenario == "my-change"
    assert (tmp_path / "mine" / "bus.log").read_bytes() == (tmp_path / "shipped" / "bus.log").read_bytes()
    assert mine.shifts == shipped.shifts


def test_a_user_s_drive_is_driven_as_written(tmp_path):
    result = batch.run(load_scenario(_write(tmp_path, OWN)), out=tmp_path / "out")
    rows = result.rails["2/4"]
    assert [(e.gear, e.state) for e in rows][-2:] == [("2", "Engaged"), ("4", "Engaged")]
    assert json.loads((tmp_path / "out" / "GBX.json").read_text())["engaged"]["even"] == "4"
    assert result.ok and result.configuration == "gearbox"


@pytest.mark.parametrize(
    "edit, needle",
    [
        (lambda t: t.replace("[gearbox]", "[gearbox"), "TOML syntax error"),
        (lambda t: t.replace("[gearbox]", "[gearboxes]"), "gearboxes: unknown field"),
        (
            lambda t: t.replace('start_gear = "3"', 'start_gear = "R"'),
            "gearbox.start_gear: 'R' is not a gear",
        ),
        (lambda t: t.replace("start_rpm = 1200", "start_rpm = -5"), "gearbox.start_rpm: -5.0 is not within"),
        (lambda t: t.replace("max_ms = 900", "max_ms = 0"), "run.max_ms"),
        (lambda t: t.replace("max_ms = 900", 'max_ms = "long"'), "run.max_ms: expected float"),
        (lambda t: t.replace('pedal = 0.3\nrequest = "2"', "pedal = 1.5"), "gearbox.step[1].pedal: 1.5"),
        (
            lambda t: t.replace("at_ms = 400", "at_ms = 20"),
            "gearbox.step[2].at_ms: 20: after the step before",
        ),
        (lambda t: t.replace("at_ms = 0", "at_ms = 10", 1), "gearbox.step[0].at_ms: 10: the first step"),
        (lambda t: t.replace('request = "4"', 'request = "9"'), "gearbox.step[2].request: '9' is not a gear"),
        (
            lambda t: t.replace('rate_rpm_s = 0\npedal = 0.3\nrequest = "2"', "pedal = 0.3"),
            "step[1].rate_rpm_s",
        ),
        (
            lambda t: t.replace("start_rpm = 1200", 'start_rpm = 1200\npreselected = ["5"]'),
            "gearbox.preselected",
        ),
        (
            lambda t: t.replace("start_rpm = 1200", 'start_rpm = 1200\npreselected = ["2", "4"]'),
            "at most one",
        ),
        (
            lambda t: t.replace("start_rpm = 1200", 'start_rpm = 1200\nstrategies = { "9/9" = "open-loop" }'),
            "no rail '9/9'",
        ),
        (lambda t: t.replace("[[gearbox.step]]", "[[gearbox.steps]]", 1), "gearbox.steps: unknown field"),
        (lambda t: t.split("[[gearbox.step]]")[0], "gearbox.step: missing"),
        (lambda t: t.replace('clutch = "wet"', 'clutch = "wet"\nshift = "up"'), "plant.shift: unknown field"),
        (lambda t: t + "[[sequence]]\nrequest = 'engage'\n", "sequence: unknown field"),
        (lambda t: t.replace("max_ms = 900", "max_ms = 900\nsettle_ms = 10"), "run.settle_ms: unknown field"),
        (
            lambda t: t + '[[fault]]\nkind = "drop"\nmessage = "GBX_SleevePosition"\n',
            "not on the whole gearbox's bus",
        ),
        (lambda t: t + '[[fault]]\nkind = "seize"\n', "a seize needs the rail"),
        (lambda t: t + '[expect]\nfinal_state = "Idle"\n', "expect.final_state: unknown field"),
        (lambda t: t + '[expect]\nfault_code = "Nonsense"\n', "expect.fault_code: 'Nonsense' is not one of"),
        (
            lambda t: t + '[expect]\ndtc = { P1712 = ["confirmedDTC"] }\n',
            "not a DTC of the whole gearbox's TCU",
        ),
        (
            lambda t: t + '[expect]\nfinal_gears = { odd = "2" }\n',
            "expect.final_gears.odd: '2' is not a gear",
        ),
        (lambda t: t + '[expect]\nengagement_ms = { "2/4" = [50, 10] }\n', "expect.engagement_ms.2/4"),
        (lambda t: t + '[expect]\nrail_state = { "2/4" = "Parked" }\n', "expect.rail_state.2/4"),
    ],
)
def test_bad_gearbox_scenarios_say_what_and_where(tmp_path, edit, needle):
    bad = _write(tmp_path, edit(OWN), "bad.toml")
    with pytest.raises(ScenarioError) as failed:
        load_scenario(bad)
    assert str(failed.value).startswith(f"{bad}: ") and needle in str(failed.value), str(failed.value)
    assert "\n" not in str(failed.value)


def test_a_single_synchroniser_scenario_takes_no_gearbox_fault(tmp_path):
    text = (ROOT / "scenarios" / "files" / "faults" / "sleeve_stuck.toml").read_text()
    for fault, needle in (
        ('kind = "drop"\nmessage = "GBX_RailPositions"', "not on the single synchroniser's bus"),
        ('kind = "seize"\nrail = "2/4"', "a seized rail is the whole gearbox's fault"),
    ):
        bad = _write(tmp_path, f"{text}\n[[fault]]\n{fault}\n", "bad.toml")
        with pytest.raises(ScenarioError, match=needle):
            load_scenario(bad)


def test_the_drive_command_takes_a_file_and_refuses_a_bad_one_in_one_line(tmp_path):
    own = _write(tmp_path, OWN, "two-minds.toml")
    ok = subprocess.run([*DCTSIM, "drive", str(own)], capture_output=True, text=True, timeout=120)
    assert ok.returncode == 0, ok.stderr
    assert ok.stdout.startswith("two-minds [batch] whole gearbox: shifts none")
    assert "PASS" in ok.stdout.splitlines()[-1]
    single = ROOT / "scenarios" / "files" / "faults" / "sleeve_stuck.toml"
    for arg, needle in (
        (str(tmp_path / "none.toml"), "none.toml"),
        ("sprint", "no such drive"),
        (str(single), "a single synchroniser's scenario"),
    ):
        bad = subprocess.run([*DCTSIM, "drive", arg], capture_output=True, text=True, timeout=120)
        lines = [ln for ln in bad.stderr.splitlines() if ln.strip()]
        assert bad.returncode == 2 and len(lines) == 1 and needle in bad.stderr, bad.stderr
        assert "Traceback" not in bad.stderr


def test_run_in_batch_gives_typed_rail_results_and_an_expect_that_fails_exits_1(tmp_path):
    own = _write(tmp_path, OWN + '[expect]\nshifts = []\nengaged_by_ms = { "2" = 300 }\nfaults = []\n')
    ok = subprocess.run(
        [*DCTSIM, "run", str(own), "--clock", "batch", "--json"], capture_output=True, text=True, timeout=120
    )
    assert ok.returncode == 0, ok.stdout + ok.stderr
    doc = json.loads(ok.stdout)
    assert doc["configuration"] == "gearbox" and doc["ok"] and doc["shifts"] == []
    second = next(e for e in doc["rails"]["2/4"] if e["gear"] == "2")
    assert second["state"] == "Engaged" and second["engaged"] and 0 < second["phases"]["engaged"] < 300
    assert set(second) == {
        "rail",
        "gear",
        "requested_ms",
        "state",
        "fault",
        "engaged",
        "engagement_time_ms",
        "phases",
        "overrides",
        "slip_at_hub_contact_rad_s",
    }
    wrong = _write(tmp_path, OWN + '[expect]\nengaged_by_ms = { "2" = 40 }\n', "wrong.toml")
    failed = subprocess.run(
        [*DCTSIM, "run", str(wrong), "--clock", "batch"], capture_output=True, text=True, timeout=120
    )
    assert failed.returncode == 1, failed.stdout
    assert failed.stdout.splitlines()[-1].startswith("FAIL: expected gear 2 engaged by 40 ms, got engaged at")


@pytest.mark.slow
def test_a_file_s_drive_in_lockstep_over_the_bus_is_its_batch_run(tmp_path):
    """The node processes read the user's file as the run wrote it, not a shipped drive of the same name."""
    own = load_scenario(_write(tmp_path, OWN.replace("max_ms = 900", "max_ms = 450"), "launch.toml"))
    out = subprocess.run(
        [*DCTSIM, "run", str(own.path), "--clock", "lockstep", "--out", str(tmp_path / "bus"), "--quiet"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert out.returncode == 0, out.stdout + out.stderr
    batch.run(own, out=tmp_path / "batch")
    clock = {f" {i:03X}#" for i in range(1, 6)}  # SIM_Tick, SIM_Control, the acks: lockstep's own
    lines = (tmp_path / "bus" / "bus.log").read_text().splitlines()
    assert [ln for ln in lines if not any(c in ln for c in clock)] == (
        tmp_path / "batch" / "bus.log"
    ).read_text().splitlines()
    assert json.loads((tmp_path / "bus" / "VEH.json").read_text())["gear"] == "3"  # this file's start


GEARBOX_FAULTS = sorted((ROOT / "scenarios" / "files" / "gearbox").glob("*.toml"))


def test_every_gearbox_interlock_and_fault_the_readme_lists_has_a_shipped_scenario():
    readme = (ROOT / "README.md").read_text()
    shipped = {p.stem for p in GEARBOX_FAULTS}
    for interlock in ("PreselectOnDrivenShaft", "RailNotInNeutral", "TwoGearsOnShaft"):
        assert interlock in readme
    assert {
        "preselect_on_driven_shaft",
        "rail_not_in_neutral",
        "two_gears_on_shaft",
        "rail_sensor_lost",
        "rail_positions_dropped",
        "rail_positions_frozen",
        "rail_positions_corrupt",
        "rail_command_lost",
    } <= shipped
    for name in shipped:
        assert f"`{name}`" in readme, f"the README's gearbox fault table lacks {name}"


@pytest.mark.parametrize("path", GEARBOX_FAULTS, ids=lambda p: p.stem)
def test_each_shipped_gearbox_fault_scenario_holds_in_batch(path):
    result = batch.run(load_scenario(path))
    assert result.checks and result.ok, [c for c in result.checks if not c.ok]


@pytest.mark.slow
@pytest.mark.parametrize("path", GEARBOX_FAULTS, ids=lambda p: p.stem)
def test_each_shipped_gearbox_fault_scenario_holds_in_lockstep_as_in_batch(path, tmp_path):
    from dctsim.scenarios.run import Runner

    over = Runner(load_scenario(path), clock="lockstep", out=tmp_path).run()
    assert over.ok, [c for c in over.checks if not c.ok] or over.errors
    assert [c.to_json() for c in over.checks] == [c.to_json() for c in batch.run(load_scenario(path)).checks]
