"""dctsim replay: nodes played from a recording, the others live, compared back to back (lockstep)."""

from __future__ import annotations

import json
import re
import subprocess
import sys

import can
import pytest
from shared import one_line_exit_2

from dctsim.dbc import Codec
from dctsim.ground.errors import ReplayError
from dctsim.scenarios.format import load_scenario, shipped_scenarios
from dctsim.scenarios.replay import Selection, read_recording, replay
from dctsim.scenarios.run import run
from dctsim.scenarios.run.batch import run_sequence

CODEC = Codec()
SENSORS = ("GBX_SleevePosition", "GBX_Pressures", "GBX_Speeds")


def _scenario(sub, stem):
    return load_scenario(next(p for p in shipped_scenarios(sub) if p.stem == stem))


@pytest.fixture(scope="module")
def recordings(tmp_path_factory):
    root = tmp_path_factory.mktemp("rec")
    out = {}
    for key, sc in (
        ("sequence", _scenario("sequences", "preselect_cancel_then_downshift_wet")),
        ("override", _scenario("table3", "wet_up_sleeve_override_a25")),
    ):
        result = run(sc, out=root / key)
        assert result.ok, result.errors
        out[key] = (sc, root / key / "bus.log")
    return out


def _frames(path, names):
    ids = {CODEC.frame_id(n) for n in names}
    return [
        (round(m.timestamp, 6), m.arbitration_id, bytes(m.data))
        for m in can.LogReader(str(path))
        if m.arbitration_id in ids
    ]


def _replay(tmp_path, recordings, key, drive, **kw):
    sc, log = recordings[key]
    rec = read_recording(log, CODEC)
    return replay(
        rec,
        kw.pop("scenario", sc),
        Selection(drive=drive, **kw.pop("sel", {})),
        compare_live=True,
        codec=CODEC,
        out=tmp_path / "-".join(drive),
        **kw,
    )


def test_replay_driving_veh_repeats_the_whole_sequence_with_zero_divergence(tmp_path, recordings):
    result = _replay(tmp_path, recordings, "sequence", ("VEH",))
    cmp = result.comparison
    assert result.ok and not cmp.diverged, cmp.table()
    assert all(r.max_error == 0 for r in cmp.signals.values())
    assert (
        cmp.signals["GBX_SleevePosition.SleevePosition"].compared > 850
    )  # the whole ≈ 0.9 s sequence, every tick
    assert [e.engaged for e in result.run.engagements] == [True, True]


def test_replay_driving_gbx_gives_the_ecu_the_same_inputs_and_identical_syncmd_frames(tmp_path, recordings):
    result = _replay(tmp_path, recordings, "sequence", ("GBX",))
    assert result.ok and not result.comparison.diverged, result.comparison.table()
    recorded = _frames(recordings["sequence"][1], ["TCU_SyncCmd"])
    live = _frames(result.run.log, ["TCU_SyncCmd"])
    assert live == recorded and len(live) > 850  # byte for byte, timestamp for timestamp


def test_replay_driving_tcu_makes_the_plant_answer_with_identical_sensor_frames(tmp_path, recordings):
    result = _replay(tmp_path, recordings, "sequence", ("TCU",))
    assert result.ok and not result.comparison.diverged, result.comparison.table()
    recorded = _frames(recordings["sequence"][1], SENSORS)
    live = _frames(result.run.log, SENSORS)
    assert live == recorded and len(live) > 1000


def test_a_changed_calibration_is_found_at_the_right_time_and_signal(tmp_path, recordings):
    sc, _ = recordings["override"]
    changed = sc.with_(calibration_set={"position.hub_zone_mm": 6.2})  # the override's arming threshold
    # the expected answer, independently: batch runs of both calibrations, the first command that differs
    _, (gbx0, _, _) = run_sequence(sc)
    _, (gbx1, _, _) = run_sequence(changed)

    def command_at(changes, t):  # the gearbox records the command's changes: a step function
        return next(c for c in reversed(changes) if c[0] <= t + 1e-12)[1:]

    times = sorted({c[0] for c in gbx0.commands + gbx1.commands})
    t_expected = next(t for t in times if command_at(gbx0.commands, t) != command_at(gbx1.commands, t))
    old, new = (None, *command_at(gbx0.commands, t_expected)), (None, *command_at(gbx1.commands, t_expected))
    result = _replay(tmp_path, recordings, "override", ("GBX", "VEH"), scenario=changed)
    cmp = result.comparison
    assert cmp.diverged and not result.ok
    first = cmp.first()
    assert first.first_divergence_s == pytest.approx(t_expected, abs=1e-9)
    at_first = {k for k, r in cmp.signals.items() if r.first_divergence_s == first.first_divergence_s}
    assert {"TCU_SyncCmd.ActiveSolenoid", "TCU_SyncCmd.IdleSolenoid"} <= at_first
    active = cmp.signals["TCU_SyncCmd.ActiveSolenoid"]
    assert (active.recorded, active.live) == (float(old[1]), float(new[1]))
    # what did not change is not reported: no excitation on either side
    assert not cmp.signals["TCU_SyncCmd.ExcitationEngage"].diverged


@pytest.mark.slow
def test_replay_options_window_speed_filter_loop(tmp_path, recordings):
    _sc, log = recordings["sequence"]
    rec = read_recording(log, CODEC)
    assert rec.clock == "lockstep" and rec.duration_s > 0.85
    full = [f for f in rec.frames if f.sender == "VEH"]
    from dctsim.scenarios.replay import select

    played, _ref, end = select(rec, Selection(drive=("VEH",), start_s=0.3, window_s=0.2), CODEC)
    assert all(0 <= f.t < 0.2 for f in played) and end == pytest.approx(0.2)
    assert len(played) == sum(1 for f in full if 0.3 <= f.t < 0.5)
    played, _, end = select(rec, Selection(drive=("VEH",), speed=2.0), CODEC)
    assert played[-1].t == pytest.approx(full[-1].t / 2) and end == pytest.approx((rec.duration_s + 1e-3) / 2)
    played, _, _ = select(rec, Selection(drive=("VEH",), only=("VEH_ShiftRequest",)), CODEC)
    assert {f.name for f in played} == {"VEH_ShiftRequest"}
    played, _, _ = select(rec, Selection(drive=("VEH",), only=("0x200",)), CODEC)
    assert {f.name for f in played} == {"VEH_ShiftRequest"}
    played, _, end = select(rec, Selection(drive=("VEH",), loop=2), CODEC)
    assert len(played) == 2 * len(full) and played[len(full)].t == pytest.approx(full[0].t + end / 2)
    # a filtered replay runs: without VEH_DriveState the plant keeps 3rd engaged and 3000 rpm
    result = _replay(tmp_path, recordings, "sequence", ("VEH",), sel={"only": ("VEH_ShiftRequest",)})
    assert result.comparison.diverged  # the second engagement now runs at other speeds
    assert result.comparison.first().signal.startswith("GBX_Speeds")


def test_replay_reads_other_log_formats(tmp_path, recordings):
    _, log = recordings["override"]
    asc = tmp_path / "rec.asc"
    with can.Logger(str(asc)) as writer:
        for msg in can.LogReader(str(log)):
            writer.on_message_received(msg)
    a, b = read_recording(log, CODEC), read_recording(asc, CODEC)
    assert [(f.name, f.data) for f in a.frames] == [(f.name, f.data) for f in b.frames]
    assert [round(f.t, 6) for f in a.frames] == [round(f.t, 6) for f in b.frames]


def _cli(*args, timeout=120):
    return subprocess.run(
        [sys.executable, "-m", "dctsim", *args], capture_output=True, text=True, timeout=timeout
    )


@pytest.mark.slow
def test_replay_cli_json_and_exit_codes(tmp_path, recordings):
    _, log = recordings["override"]
    ok = _cli(
        "replay", str(log), "--drive", "GBX", "VEH", "--compare", "--json", "--out", str(tmp_path / "a")
    )
    assert ok.returncode == 0, ok.stderr
    doc = json.loads(ok.stdout)
    assert doc["ok"] and not doc["comparison"]["diverged"] and doc["played_frames"] > 0
    assert doc["exit_code"] == 0 and doc["verdict"].startswith("PASS")
    bad = _cli(
        "replay",
        str(log),
        "--drive",
        "GBX",
        "VEH",
        "--compare",
        "--cal",
        "position.hub_zone_mm=6.2",
        "--out",
        str(tmp_path / "b"),
    )
    # where exactly is checked against independent batch runs elsewhere; here: the CLI says it, exit 1
    assert bad.returncode == 1 and re.search(
        r"DIVERGED: first TCU_SyncCmd.ActiveSolenoid at \d+\.\d ms", bad.stdout
    )
    assert bad.stdout.splitlines()[-1].endswith("(exit 1)") and "(exit 0)" not in bad.stdout
    # a slightly weaker pump, plant live against the recorded commands: physical signals move a little;
    # with tolerances above the errors the strict run reports, the same replay passes
    strict = _cli(
        "replay",
        str(log),
        "--drive",
        "TCU",
        "VEH",
        "--compare",
        "--set",
        "hydraulics.supply_bar=17.0",
        "--json",
        "--out",
        str(tmp_path / "c"),
    )
    assert strict.returncode == 1, strict.stderr
    report = json.loads(strict.stdout)["comparison"]
    diverged = {
        k: r["max_error"] for k, r in report["signals"].items() if r["first_divergence_s"] is not None
    }
    assert "GBX_Pressures.Cylinder1Pressure" in diverged and not report["missing_frames"]
    assert json.loads(strict.stdout)["verdict"].startswith("FAIL: the live frames diverged")
    # the TCU and plant live, the gear engaged a little later than recorded: the request is served, the
    # frames diverge — the replay fails, and its one verdict line, the last, says so (never the run's PASS)
    later = _cli(
        "replay", str(log), "--drive", "VEH", "--compare", "--cal", "position.engaged_mm=8.0",
        "--out", str(tmp_path / "e"),
    )  # fmt: skip
    assert later.returncode == 1 and "(exit 0)" not in later.stdout and "PASS" not in later.stdout
    assert re.fullmatch(
        r"FAIL: the live frames diverged from the recording \(first TCU_SyncCmd.ActiveSolenoid at "
        r"\d+\.\d ms\) \(exit 1\)",
        later.stdout.splitlines()[-1],
    )
    ok2 = _cli(
        "replay",
        str(log),
        "--drive",
        "TCU",
        "VEH",
        "--compare",
        "--set",
        "hydraulics.supply_bar=17.0",
        *[x for k, v in diverged.items() for x in ("--tolerance", f"{k}={v * 1.1 + 1e-6}")],
        "--out",
        str(tmp_path / "d"),
    )
    assert ok2.returncode == 0, ok2.stdout
    assert ok2.stdout.splitlines()[-1].endswith("; no divergence from the recording (exit 0)")


@pytest.mark.parametrize(
    "make, args, needle",
    [
        (lambda p: p.write_bytes(b"\x00garbage" * 10), ["x.blf"], "x.blf"),
        (lambda p: p.write_text("hello"), ["x.unknownfmt"], "x.unknownfmt"),
        (lambda p: None, ["missing.log"], "missing.log: log file not found"),
        (
            lambda p: p.write_text("(0.0) vcan0 0B0#01\n"),
            ["short.log"],
            "frame 1 (GBX_SleevePosition, 0x0B0): 1 bytes",
        ),
    ],
)
def test_bad_logs_are_one_line_errors_with_exit_2(tmp_path, make, args, needle):
    path = tmp_path / args[0]
    make(path)
    (tmp_path / "scenario.toml").write_text('[plant]\nclutch = "wet"\n')
    res = _cli("replay", str(path), "--out", str(tmp_path / "out"))
    assert res.returncode == 2, (res.stdout, res.stderr)
    assert (
        needle in res.stderr and "Traceback" not in res.stderr and len(res.stderr.strip().splitlines()) == 1
    )
    assert not (tmp_path / "out").exists()  # nothing half-written


@pytest.mark.slow
def test_bad_replay_options_are_named(tmp_path, recordings):
    _, log = recordings["override"]
    for args, needle in (
        (["--drive", "ABS"], "--drive: invalid choice"),
        (["--compare", "--tolerance", "NoSuchSignal=1"], "no signal 'NoSuchSignal'"),
        (["--filter", "NoSuchMessage"], "--filter NoSuchMessage"),
        (["--speed", "0"], "--speed 0.0: must be > 0"),
        (["--scenario", str(tmp_path / "none.toml")], "none.toml"),
        (["--cal", "override.bogus=1"], "override.bogus"),
    ):
        res = _cli("replay", str(log), *args, "--out", str(tmp_path / "o"))
        assert res.returncode == 2 and needle in res.stderr and "Traceback" not in res.stderr, (
            args,
            res.stderr,
        )
    with pytest.raises(ReplayError, match="no frames from TCU"):
        from dctsim.scenarios.replay import Recorded, Recording, select

        select(
            Recording(log, [Recorded(0.0, 0x200, b"\x01", "VEH_ShiftRequest", "VEH")], 0.0, "lockstep"),
            Selection(drive=("TCU",)),
            CODEC,
        )


def test_frames_removed_from_or_added_to_a_recording_are_counted_exactly(tmp_path, recordings):
    """A live node's frames deleted from the recording come back as extra live frames; frames fabricated in
    the recording are reported as recorded frames the live node did not send — each counted, by message."""
    sc, log = recordings["override"]
    pressures = CODEC.frame_id("GBX_Pressures")
    msgs = list(can.LogReader(str(log)))
    recorded = [i for i, m in enumerate(msgs) if m.arbitration_id == pressures]
    removed = set(recorded[2:7])  # five recorded GBX_Pressures frames gone
    speeds = [m for m in msgs if m.arbitration_id == CODEC.frame_id("GBX_Speeds")]
    fabricated = [
        can.Message(
            timestamp=m.timestamp + 0.0031,
            arbitration_id=m.arbitration_id,
            data=m.data,
            is_extended_id=False,
            channel=m.channel,
        )
        for m in speeds[1:4]
    ]  # three, off-slot
    edited = sorted(
        [m for i, m in enumerate(msgs) if i not in removed] + fabricated, key=lambda m: m.timestamp
    )
    path = tmp_path / "edited" / "bus.log"
    path.parent.mkdir()
    with can.Logger(str(path)) as writer:
        for m in edited:
            writer.on_message_received(m)
    (path.parent / "scenario.toml").write_text((log.parent / "scenario.toml").read_text())
    result = replay(
        read_recording(path, CODEC),
        sc,
        Selection(drive=("VEH",)),
        compare_live=True,
        codec=CODEC,
        out=tmp_path / "out",
    )
    cmp = result.comparison
    assert cmp.extra == {"GBX_Pressures": 5}
    assert cmp.missing == {"GBX_Speeds": 3}
    assert cmp.diverged and not result.ok
    assert all(r.max_error == 0 for r in cmp.signals.values())  # what was compared still matches


@pytest.mark.slow
def test_replay_cli_start_window_and_loop_play_what_they_say(tmp_path, recordings):
    _, log = recordings["sequence"]
    rec = read_recording(log, CODEC)
    veh = [f for f in rec.frames if f.sender == "VEH"]
    windowed = _cli(
        "replay", str(log), "--start", "0.3", "--window", "0.2", "--json", "--out", str(tmp_path / "w")
    )
    assert windowed.returncode in (0, 1), windowed.stderr
    doc = json.loads(windowed.stdout)
    assert doc["played_frames"] == sum(1 for f in veh if 0.3 <= f.t < 0.5)
    looped = _cli("replay", str(log), "--loop", "2", "--json", "--out", str(tmp_path / "l"))
    assert looped.returncode in (0, 1), looped.stderr
    doc = json.loads(looped.stdout)
    assert doc["played_frames"] == 2 * len(veh)
    # the requester's recorded requests, played twice: every engage of both passes is served by the live TCU
    engages = [r for r in doc["run"]["requests"] if r["request"] == "engage"]
    assert len(engages) == 2 * sum(1 for r in recordings["sequence"][0].steps if r.request == "engage")


@pytest.mark.slow
def test_replay_in_real_time_compares_at_the_best_shift_without_counters(tmp_path, recordings):
    """The one bounded real-time replay test: it runs, it compares every live message at a shift of whole
    frames (reported), and it leaves E2E counters and CRCs out (a live node's counters start with its clock).
    Whether it diverges depends on the machine's timing, so that is not asserted."""
    sc, log = recordings["override"]
    sc = sc.with_(calibration_set={"monitoring.input_timeout_cycles": 200})  # a stall is not the test
    result = replay(
        read_recording(log, CODEC),
        sc,
        Selection(drive=("GBX", "VEH")),
        clock="realtime",
        compare_live=True,
        codec=CODEC,
        out=tmp_path,
    )
    assert not result.run.errors, result.run.errors
    cmp = result.comparison
    assert set(cmp.time_shift_ms) == {"TCU_SyncCmd", "TCU_SyncStatus"}
    assert not any(k.endswith((".CRC", ".AliveCounter")) for k in cmp.signals)
    assert cmp.signals["TCU_SyncCmd.ActiveSolenoid"].compared > 100
    assert result.send_timing["frames"] == result.played > 100


def _text_log(path, times):
    from dctsim.dbc import Codec

    codec = Codec()
    data = codec.encode("VEH_ShiftRequest", {"SyncRequest": 1, "TargetGear": 4}).hex().upper()
    fid = codec.frame_id("VEH_ShiftRequest")
    path.write_text("".join(f"({t:.6f}) vcan0 {fid:03X}#{data}\n" for t in times))
    return path


@pytest.mark.parametrize(
    "times, needle",
    [
        ([1e15 + k * 1e-3 for k in range(50)], "is no time of a recording"),
        ([1e300] * 50, "is no time of a recording"),
        ([1.0 + k * 1e-3 if k % 2 else 1e9 for k in range(50)], "the time goes back"),
        ([0.0, 8 * 24 * 3600.0], "more than one recording does"),
    ],
    ids=["far future", "1e300", "jumping back", "a span of 8 days"],
)
def test_a_log_whose_times_are_no_recordings_is_one_line(tmp_path, times, needle):
    log = _text_log(tmp_path / "odd.log", times)
    one_line_exit_2(["replay", str(log), "--drive", "VEH", "--export", str(tmp_path / "x.asc")], None, needle)
    assert not (tmp_path / "x.asc").exists()


def test_a_log_with_negative_times_of_one_recording_replays(tmp_path):
    from dctsim.dbc import Codec
    from dctsim.scenarios.replay import read_recording

    recording = read_recording(_text_log(tmp_path / "neg.log", [-5.0 + k * 1e-3 for k in range(50)]), Codec())
    assert len(recording.frames) == 50 and recording.frames[0].t == 0.0
