"""What a clumsy user (or a hostile file) does to the rig's inputs and outputs: every input file a regular
file of bounded size, names that are names, an output folder owned by one run, result files under the
umask. Each ends in a one-line error with exit 2, or works."""

from __future__ import annotations

import os
import stat
import subprocess
import sys
from pathlib import Path

import pytest
from shared import DCTSIM, one_line_exit_2

from dctsim.ground.errors import OutputInUse, ParamError, ScenarioError
from dctsim.ground.files import OutputLock, write_atomic
from dctsim.plant.params import load_params
from dctsim.scenarios.format import load_scenario

SCENARIO = '[plant]\nclutch = "wet"\nalignment = 0.25\n[ecu]\nstrategy = "open-loop"\n[run]\nmax_ms = 300\n'


@pytest.mark.parametrize("name", ["../../x", "/tmp/x", "a/b", ".hidden", "", "x" * 101])
def test_a_scenario_name_is_a_name_not_a_path(tmp_path, name):
    path = tmp_path / "s.toml"
    path.write_text(f"name = {name!r}\n" + SCENARIO)
    with pytest.raises(ScenarioError, match="not a plain name"):
        load_scenario(path)


def test_a_file_name_that_is_no_plain_name_runs_under_a_plain_one(tmp_path):
    path = tmp_path / "my run (2).toml"
    path.write_text(SCENARIO)
    assert load_scenario(path).name == "my_run__2_"


def test_a_bad_name_through_the_cli_writes_nothing(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text('name = "../escaped"\n' + SCENARIO)
    one_line_exit_2(["run", str(path), "--clock", "lockstep"], tmp_path, "not a plain name")
    assert not (tmp_path.parent / "escaped").exists() and not (tmp_path / "dctsim-out").exists()


def test_a_device_or_a_fifo_is_no_parameter_file(tmp_path):
    with pytest.raises(ParamError, match="not a regular file"):
        load_params("/dev/zero")  # read whole, it never ends
    fifo = tmp_path / "params.toml"
    os.mkfifo(fifo)  # opened for reading, it waits for a writer forever
    with pytest.raises(ParamError, match="not a regular file"):
        load_params(fifo)


def test_an_oversized_input_file_is_refused_unread(tmp_path):
    big = tmp_path / "big.toml"
    with open(big, "wb") as fh:
        fh.truncate(64 * 1024 * 1024)  # sparse: costs no disk
    with pytest.raises(ParamError, match="more than a parameter file can be"):
        load_params(big)


@pytest.mark.parametrize("which", ["scenario", "params", "calibration"])
def test_deeply_nested_toml_is_one_line(tmp_path, which):
    deep = "a = " + "[" * 3000 + "]" * 3000 + "\n"
    path = tmp_path / f"{which}.toml"
    if which == "scenario":
        path.write_text(deep)
        one_line_exit_2(["run", str(path)], tmp_path, "nested too deeply")
    else:
        path.write_text(deep)
        flag = "--params" if which == "params" else "--calibration"
        one_line_exit_2(["simulate", flag, str(path)], tmp_path, "nested too deeply")


def test_a_dbc_that_is_no_regular_file_is_one_line(tmp_path):
    one_line_exit_2(["--dbc", "/dev/zero", "simulate"], tmp_path, "not a regular file")


def test_an_output_folder_is_held_by_one_run(tmp_path):
    first = OutputLock(tmp_path)
    try:
        with pytest.raises(OutputInUse, match=rf"in use by another run \(pid {os.getpid()}\)"):
            OutputLock(tmp_path)
    finally:
        first.release()
    OutputLock(tmp_path).release()  # free again once released


def test_a_second_run_on_a_held_output_folder_is_refused_in_one_line(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    path = tmp_path / "s.toml"
    path.write_text(SCENARIO)
    held = OutputLock(out)  # as a running run holds it
    try:
        one_line_exit_2(["run", str(path), "--clock", "lockstep", "--out", str(out)], tmp_path, "in use")
    finally:
        held.release()
    assert sorted(p.name for p in out.iterdir()) == [OutputLock.NAME]  # nothing written beside the lock


def test_an_output_folder_that_cannot_be_made_is_one_line(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("")
    path = tmp_path / "s.toml"
    path.write_text(SCENARIO)
    args = ["run", str(path), "--clock", "lockstep", "--out", str(blocker / "out")]
    one_line_exit_2(args, tmp_path, "cannot write the run's output there")


def test_result_files_take_the_umask(tmp_path):
    old = os.umask(0o022)
    try:
        target = tmp_path / "summary.json"
        write_atomic(target, "{}")
    finally:
        os.umask(old)
    assert stat.S_IMODE(target.stat().st_mode) == 0o644


def test_a_client_killed_while_attached_leaves_nothing_behind_in_the_bus_server():
    """python-can-remote's server kept a dead client's receive queue, filled by every later frame; ours drops
    a client whose connection ends, while the bus is busy, and the live clients go on receiving."""
    import signal
    import threading
    import time

    import can

    from dctsim.scenarios.transport.bus import open_bus
    from dctsim.scenarios.transport.localbus import BusServer

    server = BusServer()
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    url = server.url
    client = subprocess.Popen(
        [
            sys.executable,
            "-c",
            f"from dctsim.scenarios.transport.bus import open_bus\nb = open_bus({url!r})\n"
            "print('up', flush=True)\nimport time\ntime.sleep(60)",
        ],
        stdout=subprocess.PIPE,
        text=True,
    )
    live, listener = open_bus(url), open_bus(url)
    try:
        assert client.stdout.readline().strip() == "up"
        deadline = time.monotonic() + 10
        while len(server.clients) < 3 and time.monotonic() < deadline:
            time.sleep(0.02)
        assert len(server.clients) == 3  # the killed one, the sender, the listener
        busy = threading.Event()

        def traffic():  # the rig's bus is busy: frames keep coming while the client dies
            while not busy.is_set():
                live.send(can.Message(arbitration_id=0x123, data=b"\x01", is_extended_id=False))
                time.sleep(2e-4)

        sender = threading.Thread(target=traffic, daemon=True)
        sender.start()
        time.sleep(0.2)
        client.send_signal(signal.SIGKILL)
        client.wait(10)
        deadline = time.monotonic() + 10
        while len(server.clients) > 2 and time.monotonic() < deadline:
            time.sleep(0.05)
        assert len(server.clients) == 2  # the dead client is gone
        while listener.recv(0) is not None:  # what came while it died
            pass
        assert listener.recv(2) is not None  # and the bus goes on for the living
        busy.set()
        sender.join(5)
    finally:
        live.shutdown()
        listener.shutdown()
        client.kill()
        client.wait(10)
        client.stdout.close()
        server.shutdown()
        thread.join(5)


@pytest.mark.parametrize(
    "spec, needle",
    [
        ("ws://127.0.0.1:99999/", "Port out of range"),
        ("udp_multicast:239.0.0.1", "reaches beyond this machine"),
        ("socketcand:vcan0,host=10.0.0.1", "reaches beyond this machine"),
        ("remote:ws://192.0.2.7:54701/", "reaches beyond this machine"),
        ("virtual:x,bitrate=abc", "bitrate='abc' is not a whole number"),
    ],
)
def test_a_bus_that_is_no_local_bus_or_not_a_bus_is_refused(spec, needle, monkeypatch):
    from dctsim.ground.errors import BusError
    from dctsim.scenarios.transport.bus import ALLOW_REMOTE_ENV, parse_bus

    monkeypatch.delenv(ALLOW_REMOTE_ENV, raising=False)
    with pytest.raises(BusError, match=needle):
        parse_bus(spec)


def test_a_network_interface_on_loopback_or_allowed_is_taken(monkeypatch):
    from dctsim.scenarios.transport.bus import ALLOW_REMOTE_ENV, parse_bus

    monkeypatch.delenv(ALLOW_REMOTE_ENV, raising=False)
    assert parse_bus("socketcand:vcan0,host=127.0.0.1")["host"] == "127.0.0.1"  # parsed, not opened
    monkeypatch.setenv(ALLOW_REMOTE_ENV, "1")  # what --allow-remote sets
    assert parse_bus("udp_multicast:239.0.0.1")["interface"] == "udp_multicast"


def test_the_cli_refuses_multicast_in_one_line_before_anything_runs(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text(SCENARIO)
    one_line_exit_2(["run", str(path), "--bus", "udp_multicast:239.0.0.1"], tmp_path, "--allow-remote")
    assert not (tmp_path / "dctsim-out").exists()


@pytest.mark.parametrize("option", ["--set chamfer.count=inf", "--set cone.count=1e400"])
def test_an_infinite_whole_number_is_out_of_range_not_a_crash(tmp_path, option):
    one_line_exit_2(["simulate", *option.split()], tmp_path, "outside the plausible range")


def test_an_infinite_whole_calibration_value_is_out_of_range(tmp_path):
    from dctsim.ecu import load_calibration
    from dctsim.ground.errors import CalibrationError

    with pytest.raises(CalibrationError, match="outside"):
        load_calibration(overrides={"task.fast_period_ms": float("inf")})


def test_a_dbc_with_two_messages_on_one_frame_id_is_one_line(tmp_path):
    from dctsim.dbc import DEFAULT_DBC

    path = tmp_path / "dup.dbc"
    path.write_text(DEFAULT_DBC.read_text().replace("BO_ 304 GBX_Speeds:", "BO_ 288 GBX_Speeds:"))
    one_line_exit_2(["--dbc", str(path), "simulate"], tmp_path, "share frame ID 0x120")


def test_a_truncated_blf_is_replayed_with_a_warning_saying_how_much_was_read(tmp_path):
    import can

    from dctsim.dbc import Codec
    from dctsim.scenarios.replay import read_recording

    codec = Codec()
    whole = tmp_path / "whole.blf"
    with can.BLFWriter(str(whole)) as writer:
        for k in range(3000):
            data = codec.encode("VEH_ShiftRequest", {"SyncRequest": k % 3, "TargetGear": 4})
            writer.on_message_received(
                can.Message(arbitration_id=0x200, data=data, is_extended_id=False, timestamp=k * 1e-3)
            )
    cut = tmp_path / "cut.blf"
    cut.write_bytes(whole.read_bytes()[: whole.stat().st_size * 2 // 3])
    assert read_recording(whole, codec).warnings == ()
    recording = read_recording(cut, codec)
    (warning,) = recording.warnings
    assert "truncated" in warning and f"the {len(recording.frames)} frames read" in warning
    assert 0 < len(recording.frames) < 3000


def test_a_long_run_keeps_its_clock_figures_and_commands_in_fixed_memory():
    """Per-tick records would grow ≈ 0.6 GB/h: the lateness is a fixed histogram (its percentiles within a
    bin of numpy's on the same samples), the gearbox keeps command changes, not every command frame."""
    import numpy as np

    from dctsim.dbc import Codec
    from dctsim.plant.single.node import SynchroniserPlantNode
    from dctsim.scenarios.process.clockstats import LatenessHistogram

    rng = np.random.default_rng(1)
    samples = np.concatenate([rng.exponential(20e-6, 200_000), rng.uniform(5e-3, 0.4, 2_000)])
    hist = LatenessHistogram()
    size = hist.counts.nbytes
    for x in samples:
        hist.add(float(x))
    assert hist.counts.nbytes == size and hist.count == len(samples)
    assert hist.percentile_s(50) == pytest.approx(np.percentile(samples, 50), abs=1e-6)
    assert hist.percentile_s(99) == pytest.approx(np.percentile(samples, 99), abs=1e-4)
    assert hist.max_s == samples.max()

    codec = Codec()
    node = SynchroniserPlantNode(load_params(clutch="wet"), "up", 0.25, codec)
    for k in range(20_000):  # 20 s of 1 kHz commands, the command changing twice
        command = {"ActiveSolenoid": int(5_000 <= k < 15_000), "IdleSolenoid": 0, "ExcitationEngage": 0}
        data = codec.encode("TCU_SyncCmd", command, counter=k % 15)
        node.on_frame(codec.decode_message("TCU_SyncCmd", data), k * 1e-3)
    assert [c[:2] for c in node.commands] == [(0.0, False), (5.0, True), (15.0, False)]


def test_a_lateness_beyond_the_histograms_second_is_said_as_more_than_a_second():
    """A host that stalled a node for seconds: its percentiles lie beyond the histogram's 1 s range, known
    only to be at least that — said as ``> 1 s``, never as the overflow bin's middle; the maximum is exact."""
    from dctsim.scenarios.process.clockstats import ClockStats
    from dctsim.scenarios.results.summaries import lateness_text

    stats = ClockStats("realtime")
    for late in (0.2e-3, 1.5, 2.5, 3.5):
        stats.lateness.add(late)
    fig = stats.to_json()
    assert fig["lateness_p99_ms"] == 1000.0 and fig["lateness_max_ms"] == 3500.0
    assert lateness_text(fig) == "p50 > 1 s / p99 > 1 s / max 3500.000 ms"
    stats.lateness.add(0.9)  # within the range: to its bin's resolution
    for _ in range(20):
        stats.lateness.add(0.9)
    assert lateness_text(stats.to_json()).startswith("p50 900.050 / p99 > 1 s")


@pytest.mark.parametrize("clutch,shift", [("wet", "up"), ("wet", "down"), ("dry", "up"), ("dry", "down")])
def test_spoofed_well_formed_commands_never_diverge_the_plant_and_refused_tool_steps_are_reported(
    clutch, shift
):
    """Random but valid TCU_SyncCmd (solenoids and the tool at random, each held 1–20 ms) and VEH_DriveState
    frames, as a rogue node with the right counters and CRCs sends them, for 3 s: the gearbox keeps running,
    takes one tool step per engagement and reports the switch-ins it refused."""
    import random

    from dctsim.dbc import Codec
    from dctsim.plant.single.node import SynchroniserPlantNode

    codec = Codec()
    for seed in range(3):
        rng = random.Random(seed)
        node = SynchroniserPlantNode(load_params(clutch=clutch), shift, rng.random(), codec)
        command = {"ActiveSolenoid": 0, "IdleSolenoid": 0, "ExcitationEngage": 0}
        for k in range(3000):
            if k % rng.choice([1, 2, 5, 10, 20]) == 0:
                command = {name: int(rng.random() < 0.5) for name in command}
            data = codec.encode("TCU_SyncCmd", command, counter=k % 15)
            node.on_frame(codec.decode_message("TCU_SyncCmd", data), k * 1e-3)
            if k % 10 == 0:
                drive = {"OutputShaftSpeed": rng.uniform(500, 3000), "EngagedGear": rng.choice([0, 3, 5])}
                data = codec.encode("VEH_DriveState", drive, counter=(k // 10) % 15)
                node.on_frame(codec.decode_message("VEH_DriveState", data), k * 1e-3)
            node.step(k * 1e-3)  # raises PlantDiverged if the plant left its physical range
        summary = node.summary()
        assert summary["tool_switch_ins_refused"] > 10 and summary["time_s"] == pytest.approx(2.999)


def test_a_run_notes_the_tool_switch_ins_its_gearbox_refused():
    from dctsim.scenarios.results.summaries import NodeSummaries

    assert NodeSummaries(gbx={"tool_switch_ins_refused": 0}).notes() == []
    (note,) = NodeSummaries(gbx={"tool_switch_ins_refused": 7}).notes()
    assert note.startswith("GBX refused 7 excitation-tool switch-ins: the tool steps in once per engagement")


def test_an_mf4_log_without_asammdf_is_one_line_naming_the_extra(tmp_path, monkeypatch):
    import importlib.util

    from dctsim.ground.errors import LogFormatError
    from dctsim.scenarios.run.buslog import check_log_format

    real = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util, "find_spec", lambda name, *a: None if name == "asammdf" else real(name, *a)
    )
    with pytest.raises(LogFormatError, match=r"pip install 'dctsim\[mf4\]'"):
        check_log_format(tmp_path / "run.mf4")
    check_log_format(tmp_path / "run.blf")  # python-can's own formats need nothing more


@pytest.mark.parametrize("suffix", [".asc", ".trc"])
def test_a_lockstep_log_with_a_dated_header_carries_the_runs_date_and_simulated_times(tmp_path, suffix):
    """ASC and TRC date their header from the first frame: a lockstep log said 1970. The header now has the
    run's start, and the frames keep their simulated times relative to it."""
    import datetime

    import can

    from dctsim.dbc import Codec
    from dctsim.scenarios.run.buslog import BusLog

    codec = Codec()
    log = BusLog(tmp_path / f"run{suffix}", codec)
    log.started = True
    for k in range(5):
        t = k * 1e-3
        tick = codec.encode("SIM_Tick", {"SimTime": k * 1000, "TickCounter": k, "Phase": 0})
        log.write_now(can.Message(arbitration_id=1, data=tick, is_extended_id=False, timestamp=t))
        data = codec.encode("GBX_Pressures", {"Cylinder1Pressure": 1.0, "Cylinder2Pressure": 0.0})
        log.record(can.Message(arbitration_id=0x120, data=data, is_extended_id=False), t)
        log.end_phase()
    log.close()
    text = (tmp_path / f"run{suffix}").read_text()
    header = next(ln for ln in text.splitlines() if ln.startswith(("date ", ";   Start time:", "$STARTTIME")))
    assert str(datetime.datetime.now().year) in header
    assert "1970" not in text
    if suffix == ".trc":  # days since 1899-12-30: 25569 was 1970
        start = next(ln for ln in text.splitlines() if ln.startswith(";$STARTTIME="))
        assert float(start.split("=")[1]) > 40_000
    frames = list(can.LogReader(str(tmp_path / f"run{suffix}")))
    times = [round(f.timestamp - frames[0].timestamp, 6) for f in frames]
    assert times == [0.0, 0.0, 0.001, 0.001, 0.002, 0.002, 0.003, 0.003, 0.004, 0.004]


def test_a_summary_where_the_plant_engaged_but_the_tcu_failed_says_so_and_why_it_exits_1():
    from dctsim.scenarios.reports.text import format_run
    from dctsim.scenarios.results.engagement import EngagementResult
    from dctsim.scenarios.results.run import RunResult

    eng = EngagementResult(
        clutch="wet",
        shift="up",
        alignment=0.25,
        strategy="open-loop",
        engaged=True,
        duration_ms=93.18,
        phases={},
        overrides=0,
        sync_state="SafeState",
        fault_code="SleeveSignalTimeout",
        ecu_engagement_time_ms=None,
        slip_at_hub_contact_rad_s=None,
        frames=900,
    )
    requests = [{"request": "engage", "requested_s": 0.1, "outcome": "failed"}]
    result = RunResult("rig", "realtime", [eng], {}, "bus.log", 900, "out", 1.0, requests=requests)
    assert not result.ok
    assert result.verdict == (
        "FAIL: request 1 (engage at 100.0 ms) failed; the TCU ended in SafeState, fault SleeveSignalTimeout"
    )
    text = format_run(result)
    assert "the plant engaged in 93.18 ms, but the TCU ended in SafeState" in text
    assert text.splitlines()[-1] == result.verdict + " (exit 1)"


def test_a_gap_longer_than_its_receivers_timeout_is_warned_at_once_and_blamed_for_the_timeout():
    from dctsim.dbc import Codec
    from dctsim.scenarios.run.gaps import GapMonitor

    codec = Codec()
    said = []
    gaps = GapMonitor(codec, {"GBX_SleevePosition": 5e-3}, said.append)
    gaps.start_wall = 100.0
    sleeve, other = codec.frame_id("GBX_SleevePosition"), codec.frame_id("GBX_Speeds")
    t = 100.0
    for _ in range(100):  # 1 ms frames
        t += 1e-3
        gaps.see(sleeve, t)
    gaps.see(other, t + 0.5)  # not watched
    t += 7.2e-3  # the host stalls: 7.2 ms without a sleeve frame
    gaps.see(sleeve, t)
    t += 8e-3  # again within the second: counted, not said again
    gaps.see(sleeve, t)
    assert gaps.count == 2 and len(said) == 1
    assert said[0].startswith("real time: GBX_SleevePosition silent for 7.2 ms at t = 0.107 s")
    timeout_at = 100.1 + 6e-3  # the TCU's sleeve timeout fired inside the first gap
    (note,) = gaps.blame([(timeout_at, "SleeveSignalTimeout"), (100.05, "EngagementTimeout")], set())
    assert "SleeveSignalTimeout at t = 0.106 s came with a 7.2 ms gap in GBX_SleevePosition" in note
    assert gaps.blame([(timeout_at, "SleeveSignalTimeout")], {"GBX_SleevePosition"}) == []  # injected


def test_replay_export_writes_the_selected_frames_as_a_log_python_can_plays(tmp_path):
    import can

    from dctsim.dbc import Codec

    codec = Codec()
    source = tmp_path / "capture.blf"
    with can.BLFWriter(str(source)) as writer:
        for k in range(200):
            for name, signals in (
                ("VEH_ShiftRequest", {"SyncRequest": int(k >= 50), "TargetGear": 4}),
                ("GBX_Pressures", {"Cylinder1Pressure": 1.0, "Cylinder2Pressure": 0.0}),
            ):
                msg = can.Message(
                    arbitration_id=codec.frame_id(name),
                    data=codec.encode(name, signals),
                    is_extended_id=False,
                    timestamp=10.0 + k * 1e-3,
                )
                writer.on_message_received(msg)
    out = tmp_path / "veh.asc"
    args = [
        "replay",
        str(source),
        "--export",
        str(out),
        "--drive",
        "VEH",
        "--start",
        "0.1",
        "--window",
        "0.05",
    ]
    proc = subprocess.run(DCTSIM + args, capture_output=True, text=True, cwd=tmp_path, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == f"exported 50 frames (VEH_ShiftRequest) of VEH to {out}"
    frames = list(can.LogReader(str(out)))
    assert {f.arbitration_id for f in frames} == {codec.frame_id("VEH_ShiftRequest")}
    assert len(frames) == 50 and [f.data[0] & 0x3 for f in frames] == [1] * 50  # SyncRequest: Engage
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []  # no temporary left


SIL_CASE = SCENARIO.replace("max_ms = 300\n", 'max_ms = 300\ntiming = "{timing}"\n') + (
    '[[sequence]]\nrequest = "engage"\nat_ms = 20\n'
    '[[fault]]\nkind = "drop"\nmessage = "GBX_SleevePosition"\nfrom_ms = 60\nto_ms = 80\n'
)


def test_the_sil_timing_profile_rides_out_a_20_ms_sensor_gap_that_production_faults_on(tmp_path):
    """docs/calibration.md: sil = the calibration with input_timeout_cycles 50 (not 5) on top, and the
    gearbox waits 50 command cycles (not 5) — so a 20 ms stall of a desktop OS is no fault."""
    import dataclasses

    from dctsim.dbc import Codec
    from dctsim.ecu import SIL_TIMING, load_calibration
    from dctsim.scenarios.nodes.assembly import build_nodes
    from dctsim.scenarios.run.batch import run_scenario

    production, sil = load_calibration(), load_calibration(overrides=SIL_TIMING)
    changed = {
        f.name for f in dataclasses.fields(production) if getattr(production, f.name) != getattr(sil, f.name)
    }
    assert SIL_TIMING == {"monitoring.input_timeout_cycles": 50} and changed == {"input_timeout_cycles"}
    assert (production.input_timeout_cycles, sil.input_timeout_cycles) == (5, 50)
    outcomes = {}
    for timing in ("production", "sil"):
        path = tmp_path / f"{timing}.toml"
        path.write_text(SIL_CASE.format(timing=timing))
        scenario = load_scenario(path)
        nodes = build_nodes(scenario, Codec())
        assert nodes.tcu.tcu.cal.input_timeout_cycles == {"production": 5, "sil": 50}[timing]
        engagement, _ = run_scenario(scenario)
        outcomes[timing] = (engagement.engaged, engagement.sync_state, engagement.fault_code)
    assert outcomes == {
        "production": (False, "SafeState", "SleeveSignalTimeout"),
        "sil": (True, "Engaged", "None"),
    }


def test_with_sil_timing_the_gearbox_waits_50_command_cycles_before_it_vents(tmp_path):
    from dctsim.scenarios.run.batch import run_scenario

    vents = {}
    for timing in ("production", "sil"):
        path = tmp_path / f"{timing}.toml"
        path.write_text(SIL_CASE.format(timing=timing).replace('"GBX_SleevePosition"', '"TCU_SyncCmd"'))
        _, nodes = run_scenario(load_scenario(path))
        vents[timing] = [(round(v["t"] * 1e3), v["reason"]) for v in nodes.gearbox.vents]
    assert vents == {"production": [(65, "Timeout")], "sil": []}  # 5 cycles after the last command at 59 ms


@pytest.fixture(scope="module")
def plant_trace():
    from dctsim.plant import Plant

    plant = Plant(load_params(clutch="wet"), "up", 0.25, trace=True)
    plant.command(True, False, False)
    plant.advance_to(0.12)  # through to engaged
    return plant.trace()


def test_a_csv_trace_names_the_phase_beside_its_code(tmp_path, plant_trace):
    import csv

    from dctsim.plant.state import PHASE_NAMES
    from dctsim.scenarios.results.trace import write_trace

    write_trace(plant_trace, tmp_path / "t.csv")
    rows = list(csv.DictReader((tmp_path / "t.csv").read_text().splitlines()))
    assert len(rows) == len(plant_trace["time_s"])
    assert all(PHASE_NAMES[int(float(r["phase"]))] == r["phase_name"] for r in rows)
    assert rows[-1]["phase_name"] == "engaged" and rows[0]["phase_name"] == "presync"


def test_a_parquet_trace_states_each_columns_unit_and_the_phase_by_name(tmp_path, plant_trace):
    import pyarrow.parquet as pq

    from dctsim.scenarios.results.trace import write_trace

    write_trace(plant_trace, tmp_path / "t.parquet")
    table = pq.read_table(tmp_path / "t.parquet")
    units = {f.name: (f.metadata or {}).get(b"unit", b"").decode() for f in table.schema}
    assert (units["position_m"], units["velocity_m_s"], units["p_active_pa"], units["slip_rad_s"]) == (
        "m",
        "m/s",
        "Pa",
        "rad/s",
    )
    assert (units["cone_torque_nm"], units["hub_force_n"], units["time_s"]) == ("N·m", "N", "s")
    assert table.column("position_m").to_numpy() == pytest.approx(plant_trace["position_m"])
    assert table.column("phase_name").to_pylist()[-1] == "engaged"


def test_an_mf4_trace_has_units_and_the_phase_as_a_text_table(tmp_path, plant_trace):
    from asammdf import MDF

    from dctsim.scenarios.results.trace import write_trace

    write_trace(plant_trace, tmp_path / "t.mf4")
    with MDF(str(tmp_path / "t.mf4")) as mdf:
        position, phase, codes = mdf.get("position_m"), mdf.get("phase"), mdf.get("phase", raw=True)
        assert position.unit == "m" and position.samples == pytest.approx(plant_trace["position_m"])
        assert position.timestamps == pytest.approx(plant_trace["time_s"])
        assert list(phase.samples[[0, -1]]) == [b"presync", b"engaged"]  # the text table applied
        assert list(codes.samples[[0, -1]]) == [0, 6]  # the codes stored


def test_an_mf4_bus_log_is_written_and_read_back(tmp_path):
    import can

    from dctsim.dbc import Codec
    from dctsim.scenarios.run.buslog import BusLog

    codec = Codec()
    log = BusLog(tmp_path / "run.mf4", codec)
    log.started = True
    for k in range(20):
        data = codec.encode("GBX_Pressures", {"Cylinder1Pressure": float(k), "Cylinder2Pressure": 0.0})
        log.record(can.Message(arbitration_id=0x120, data=data, is_extended_id=False), k * 1e-3)
        log.end_phase()
    log.close()
    frames = list(can.LogReader(str(tmp_path / "run.mf4")))
    assert [bytes(f.data) for f in frames] == [
        codec.encode("GBX_Pressures", {"Cylinder1Pressure": float(k), "Cylinder2Pressure": 0.0})
        for k in range(20)
    ]


def test_a_trace_format_that_needs_a_missing_package_is_one_line_naming_the_extra(tmp_path, monkeypatch):
    import importlib.util

    from dctsim.ground.errors import TraceFormatError
    from dctsim.scenarios.results.trace import check_trace_path

    real = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util, "find_spec", lambda name, *a: None if name == "pyarrow" else real(name, *a)
    )
    with pytest.raises(TraceFormatError, match=r"pip install 'dctsim\[parquet\]'"):
        check_trace_path(tmp_path / "t.parquet")
    with pytest.raises(TraceFormatError, match=r"a trace is \.csv, \.parquet or \.mf4"):
        check_trace_path(tmp_path / "t.xlsx")


@pytest.mark.slow
def test_a_full_disk_ends_a_run_in_one_line_with_no_process_left(tmp_path):
    """A file size limit (as `ulimit -f`) stands in for a full disk: the bus log cannot be written."""
    import resource
    import signal

    def limit():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a write past the limit fails with EFBIG instead
        resource.setrlimit(resource.RLIMIT_FSIZE, (20_000, 20_000))

    scenario = (
        Path(__file__).resolve().parents[1] / "scenarios" / "files" / "table3" / "wet_up_open_loop_a25.toml"
    )
    proc = subprocess.Popen(
        [*DCTSIM, "run", str(scenario), "--out", str(tmp_path / "o"), "--quiet"],
        preexec_fn=limit,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    _, err = proc.communicate(timeout=120)
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert proc.returncode == 1, err  # a run that could not write its log whole failed; the input was good
    assert lines == [f"dctsim: error: {tmp_path / 'o' / 'bus.log'}: cannot write the bus log: File too large"]
    left = subprocess.run(["pgrep", "-f", str(tmp_path / "o")], capture_output=True, text=True).stdout.split()
    assert left == []  # the bus server and the nodes (their command lines name the folder) are gone


def test_a_benchmark_whose_verdict_is_negative_exits_1(tmp_path, monkeypatch):
    """bench_timing promises that SIL runs pass: one failing run makes it exit 1 (the runs are stubbed)."""
    import importlib.util

    from dctsim.scenarios.results.engagement import EngagementResult
    from dctsim.scenarios.results.run import RunResult

    spec = importlib.util.spec_from_file_location(
        "bench_timing", Path(__file__).resolve().parents[1] / "benchmarks" / "bench_timing.py"
    )
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)

    def stub(outcomes):
        calls = iter(outcomes)

        def run(scenario, out):
            engaged = next(calls)
            eng = EngagementResult(
                clutch="wet",
                shift="up",
                alignment=0.25,
                strategy="open-loop",
                engaged=engaged,
                duration_ms=92.0 if engaged else None,
                phases={},
                overrides=0,
                sync_state="Engaged" if engaged else "SafeState",
                fault_code="None" if engaged else "SleeveSignalTimeout",
                ecu_engagement_time_ms=None,
                slip_at_hub_contact_rad_s=None,
                frames=1,
            )
            outcome = "engaged" if engaged else "failed"
            return RunResult(
                "rig",
                "realtime",
                [eng],
                {},
                "log",
                1,
                str(out),
                1.0,
                requests=[{"request": "engage", "requested_s": 0.1, "outcome": outcome}],
            )

        return run

    monkeypatch.setattr(bench, "run", stub([True, True, True]))
    assert bench.main(["--runs", "3", "--timing", "sil", "--out", str(tmp_path)]) == 0
    monkeypatch.setattr(bench, "run", stub([True, False, True]))
    assert bench.main(["--runs", "3", "--timing", "sil", "--out", str(tmp_path)]) == 1
    monkeypatch.setattr(
        bench, "run", stub([False, False, False])
    )  # production may fail: a measure, no promise
    assert bench.main(["--runs", "3", "--timing", "production", "--out", str(tmp_path)]) == 0


def test_dctsim_dbc_answers_the_bus_contract_plainly(tmp_path):
    import json

    proc = subprocess.run([*DCTSIM, "dbc"], capture_output=True, text=True, cwd=tmp_path, timeout=60)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert "  0x0B0  GBX_SleevePosition       4    1 ms  GBX    ID 4273     19.00 %  single" in lines
    assert lines[-1].startswith(
        "  bus load of the cyclic messages (worst-case bit stuffing): 47.1 % single synchroniser, "
    )  # as the README says
    doc = json.loads(
        subprocess.run([*DCTSIM, "dbc", "--json"], capture_output=True, text=True, timeout=60).stdout
    )
    assert doc["total_load"] == 0.471 and len(doc["messages"]) == 21  # the diagnostic three are events
    assert doc["total_load_gearbox"] < 0.6


def test_a_real_time_node_collects_garbage_after_its_tick_not_while_it_waits():
    import gc

    from dctsim.scenarios.process.garbage import collect_due, collector_off

    young_limit = gc.get_threshold()[0]
    enabled = gc.isenabled()
    with collector_off():
        assert not gc.isenabled()
        gc.collect()
        assert collect_due() is None  # nothing allocated: nothing due
        kept = [[k] for k in range(3 * young_limit)]  # containers: the automatic collector would have run
        assert gc.get_count()[0] > young_limit
        assert collect_due() == 0 and gc.get_count()[0] <= 1  # the young generation, now
        assert len(kept) == 3 * young_limit
    assert gc.isenabled() == enabled
