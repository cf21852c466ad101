"""Bad input anywhere the user gives input: one line naming the file and field (or frame), exit 2, no
traceback, nothing half-written. (More cases beside their features: sweep files in test_sweep.py, logs
and replay options in test_replay.py, scenario steps in test_sequences.py, faults in test_faults.py.)"""

from __future__ import annotations

import socket
from pathlib import Path

import pytest
from shared import one_line_exit_2

from dctsim.plant.params import CLUTCH_FILES

WET = Path(CLUTCH_FILES["wet"]).read_text()
CAL = Path(__file__).parents[1].joinpath("ecu", "calibration.toml").read_text()
SCENARIO = '[plant]\nclutch = "wet"\nalignment = 0.25\n[ecu]\nstrategy = "open-loop"\n[run]\nmax_ms = 300\n'


@pytest.mark.parametrize(
    "edit, needle",
    [
        (lambda t: t.replace("[cone]", "[cone"), "TOML syntax error"),
        (lambda t: t.replace("[cone]", "[cone]\nsparkle = 1"), "cone.sparkle"),
        (lambda t: t.replace("angle_deg = 7 ", 'angle_deg = "seven" '), "cone.angle_deg"),
        (lambda t: t.replace("angle_deg = 7 ", "angle_deg = 89 "), "cone.angle_deg"),
    ],
)
def test_bad_parameter_files(tmp_path, edit, needle):
    bad = tmp_path / "p.toml"
    bad.write_text(edit(WET))
    assert edit(WET) != WET
    one_line_exit_2(["simulate", "--params", str(bad), "--trace", str(tmp_path / "t.csv")], tmp_path, needle)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["p.toml"]  # no trace written


@pytest.mark.parametrize(
    "edit, needle",
    [
        (lambda t: t.replace("[override]", "[override"), "TOML syntax error"),
        (lambda t: t.replace("[override]", "[override]\nbravery = 3"), "override.bravery"),
        (lambda t: t.replace("max_retries = 1", 'max_retries = "three"'), "max_retries"),
        (lambda t: t.replace("max_retries = 1", "max_retries = 99"), "max_retries"),
    ],
)
def test_bad_calibration_files(tmp_path, edit, needle):
    bad = tmp_path / "c.toml"
    bad.write_text(edit(CAL))
    assert edit(CAL) != CAL
    one_line_exit_2(["simulate", "--calibration", str(bad)], tmp_path, needle)


@pytest.mark.parametrize(
    "edit, needle",
    [
        (lambda t: t.replace("[plant]", "[plant"), "TOML syntax error"),
        (lambda t: t + "colour = 'red'\n", "run.colour: unknown field"),
        (lambda t: t.replace("max_ms = 300", 'max_ms = "long"'), "run.max_ms: expected float"),
        (lambda t: t.replace("max_ms = 300", "max_ms = -5"), "run.max_ms: must be > 0"),
        (
            lambda t: t.replace('strategy = "open-loop"', 'strategy = "hope"'),
            "ecu.strategy: 'hope' is not one of",
        ),
        (lambda t: t.replace("[plant]", '[plant]\nset = { "cone.angle_deg" = 89 }'), "cone.angle_deg"),
    ],
)
def test_bad_scenario_files(tmp_path, edit, needle):
    bad = tmp_path / "s.toml"
    bad.write_text(edit(SCENARIO))
    one_line_exit_2(["run", str(bad), "--out", str(tmp_path / "out")], tmp_path, needle)
    assert not (tmp_path / "out").exists()


def test_unknown_command_and_option(tmp_path):
    one_line_exit_2(["frobnicate"], tmp_path, "invalid choice")
    one_line_exit_2(["simulate", "--warp", "9"], tmp_path, "unrecognized arguments")


@pytest.mark.parametrize(
    "content, needle",
    [
        (None, "DBC file not found"),
        ("BO_ this is not a DBC\n", "not a usable DBC"),
        (
            'VERSION ""\nBU_: TCU\nBO_ 160 TCU_SyncCmd: 2 TCU\n'
            ' SG_ ActiveSolenoid : 12|1@1+ (1,0) [0|1] "" GBX\n',
            "lacks message",
        ),
    ],
)
def test_missing_or_malformed_dbc(tmp_path, content, needle):
    dbc = tmp_path / "my.dbc"
    if content is not None:
        dbc.write_text(content)
    proc = one_line_exit_2(
        ["--dbc", str(dbc), "simulate", "--trace", str(tmp_path / "t.csv")], tmp_path, needle
    )
    assert "my.dbc" in proc.stderr
    assert not (tmp_path / "t.csv").exists()


def test_a_bus_that_cannot_be_opened(tmp_path):
    with socket.socket() as s:  # a loopback port with nobody listening
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    one_line_exit_2(
        ["plant", "--bus", f"ws://127.0.0.1:{port}/", "--summary", str(tmp_path / "g.json")],
        tmp_path,
        f"127.0.0.1:{port}",
    )
    assert not (tmp_path / "g.json").exists()
    one_line_exit_2(
        [
            "run",
            str(Path(__file__).parents[1] / "scenarios/files/table3/wet_up_open_loop_a25.toml"),
            "--bus",
            f"ws://127.0.0.1:{port}/",
            "--out",
            str(tmp_path / "out"),
        ],
        tmp_path,
        "--bus",
    )
    assert not (tmp_path / "out").exists()
    one_line_exit_2(
        ["ecu", "--bus", "ws://192.0.2.1:8000/"], tmp_path, "loopback"
    )  # refused, never contacted
    one_line_exit_2(["veh", "--bus", "nosuchinterface:0"], tmp_path, "nosuchinterface")


def test_a_busy_port(tmp_path):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        one_line_exit_2(["bus", "--port", str(port)], tmp_path, f"127.0.0.1:{port}")
