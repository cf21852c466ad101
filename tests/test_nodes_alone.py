"""The nodes alone, as the README runs them: a node that has nothing left to do ends, ``--duration`` ends a
node, SIGTERM stops one at once, and a plant trace is streamed — bounded in memory, readable after SIGKILL,
capped with a warning. Each node here runs on its own in-process virtual bus (no peer)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from dctsim.dbc import Codec
from dctsim.plant import Plant, load_params
from dctsim.scenarios.results.trace import TraceStream, read_trace_csv

DCTSIM = [sys.executable, "-m", "dctsim"]


def _node(args, cwd, **kwargs):
    return subprocess.Popen(
        DCTSIM + args, cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kwargs
    )


def test_the_requester_ends_by_itself_when_its_sequence_is_done(tmp_path):
    """No TCU answers: the Engage request times out at the scenario's max_ms and the requester, with nothing
    left to do, says so and exits 0 (it used to run until the bus died)."""
    scenario = tmp_path / "s.toml"
    scenario.write_text('[run]\nmax_ms = 300\n[[sequence]]\nrequest = "engage"\nat_ms = 10\n')
    proc = _node(["veh", "--bus", "virtual:alone-veh", "--scenario", str(scenario)], tmp_path)
    _out, err = proc.communicate(timeout=60)
    assert proc.returncode == 0, err
    assert "dctsim VEH: it has nothing left to do; stopped after" in err


def test_duration_ends_the_plant_and_the_ecu(tmp_path):
    for command in ("plant", "ecu"):
        proc = _node([command, "--bus", f"virtual:alone-{command}", "--duration", "0.3"], tmp_path)
        _out, err = proc.communicate(timeout=60)
        assert proc.returncode == 0, err
        assert "its --duration of 0.3 s is over; stopped after 301 ticks" in err, err  # t = 0 … 0.3 s


@pytest.mark.parametrize("option", ["--duration 0", "--duration -1", "--duration inf", "--duration x"])
def test_a_duration_that_is_no_positive_number_is_a_usage_error(tmp_path, option):
    proc = subprocess.run(
        [*DCTSIM, "plant", "--bus", "virtual:x", *option.split()],
        cwd=tmp_path,
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 2 and "--duration" in proc.stderr and "Traceback" not in proc.stderr


def _wait_for_rows(path, rows, proc, timeout_s=60.0):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        assert proc.poll() is None, proc.stderr.read() if proc.stderr else ""
        if path.exists() and path.read_text().count("\n") > rows:
            return
        time.sleep(0.1)
    raise AssertionError(f"{path}: fewer than {rows} rows after {timeout_s} s")


def test_sigterm_stops_a_tracing_plant_within_a_second_and_its_trace_is_whole(tmp_path):
    trace = tmp_path / "t.csv"
    proc = _node(["plant", "--bus", "virtual:alone-term", "--trace", str(trace)], tmp_path)
    _wait_for_rows(trace, 20_000, proc)  # a second of 50 µs rows streamed
    sent = time.monotonic()
    proc.send_signal(signal.SIGTERM)
    proc.wait(timeout=10)
    assert time.monotonic() - sent < 1.0
    assert proc.returncode == 0
    columns = read_trace_csv(trace)
    assert len(columns["time_s"]) >= 20_000 and np.all(np.diff(columns["time_s"]) > 0)


def test_a_plant_killed_with_sigkill_leaves_its_streamed_trace_readable(tmp_path):
    """.parquet is written at a clean stop; before that the rows stream to FILE.partial.csv, which is what a
    SIGKILL leaves: every row up to the last second, in order."""
    trace = tmp_path / "t.parquet"
    partial = tmp_path / "t.parquet.partial.csv"
    proc = _node(["plant", "--bus", "virtual:alone-kill", "--trace", str(trace)], tmp_path)
    _wait_for_rows(partial, 40_000, proc)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=10)
    columns = read_trace_csv(partial)
    t = columns["time_s"]
    assert len(t) >= 40_000 and t[0] == 0.0 and np.allclose(np.diff(t), 5e-5)
    assert not trace.exists()


def test_a_streamed_trace_holds_about_a_second_in_memory_and_converts_at_a_clean_stop(tmp_path):
    p = load_params(clutch="wet")
    plant = Plant(p, "up", 0.25, trace=True, trace_capacity_s=0.05)
    stream = TraceStream(tmp_path / "t.parquet")
    largest = 0
    plant.command(active=True)
    for second in range(1, 6):  # 5 s, taken once a second as a node does
        plant.advance_to(float(second))
        largest = max(largest, len(plant.trace()["time_s"]))
        stream.add(plant.take_trace())
    stream.close()
    assert largest <= 20_001  # one second of 50 µs rows (the first take has the initial row too)
    import pyarrow.parquet as pq

    table = pq.read_table(tmp_path / "t.parquet")
    assert table.num_rows == 5 * 20_000 + 1 and not (tmp_path / "t.parquet.partial.csv").exists()


def test_a_streamed_trace_stops_at_its_limit_and_says_so_once(tmp_path):
    p = load_params(clutch="wet")
    plant = Plant(p, "up", 0.25, trace=True)
    said = []
    stream = TraceStream(tmp_path / "t.csv", limit_bytes=500_000, warn=said.append)
    for second in range(1, 5):  # 0.1 s of rows a take, ≈ 180 kB of CSV
        plant.advance_to(0.1 * second)
        stream.add(plant.take_trace())
    stream.close()
    size = (tmp_path / "t.csv").stat().st_size
    assert size <= 500_000 and len(said) == 1 and "reached its limit of 0 MB" not in said[0]
    assert "the trace reached its limit of 0.5 MB" in said[0]
    assert len(read_trace_csv(tmp_path / "t.csv")["time_s"]) == stream.rows > 0


def test_a_peer_that_falls_silent_is_said_once_and_its_return_too():
    import can

    from dctsim.plant.single.node import SynchroniserPlantNode
    from dctsim.scenarios.process.clock import PEER_SILENCE_S, NodeRunner

    codec = Codec()
    said = []
    with can.Bus(interface="virtual", channel="silence") as bus:
        node = SynchroniserPlantNode(load_params(clutch="wet"), "up", 0.25, codec)
        runner = NodeRunner(node, bus, codec, warn=said.append)
        runner._check_silence()  # first look: every input is new, nothing said
        for name in node.receives:
            runner._heard[name] = time.monotonic() - PEER_SILENCE_S - 1.0
        runner._check_silence()
        runner._check_silence()  # said once only
        runner._heard["TCU_SyncCmd"] = time.monotonic()
        runner._check_silence()
    assert said[:2] == [f"no {name} for 6 s: is its sender on the bus?" for name in node.receives]
    assert said[2:] == ["TCU_SyncCmd is back"]


# -- figures that are what they say ------------------------------------------------------------------------
def test_each_engagement_of_a_sequence_counts_its_own_frames_and_they_add_up_to_the_run():
    from dctsim.scenarios.format import load_scenario
    from dctsim.scenarios.nodes.assembly import build_nodes
    from dctsim.scenarios.results.engagement import RequestFrames
    from dctsim.scenarios.run.batch import run_direct, run_sequence

    sc = load_scenario("scenarios/files/sequences/preselect_cancel_then_downshift_wet.toml")
    results, _ = run_sequence(sc)
    codec = Codec()
    nodes = build_nodes(sc, codec)
    per_request = RequestFrames(codec)
    total = run_direct(nodes, codec, nodes.period_s, sc.max_s, per_request=per_request)
    assert per_request.total == total and len(per_request.counts) == 4  # engage, disengage, engage, disengage
    assert [r.frames for r in results] == [per_request.counts[0], per_request.counts[2]]
    assert results[0].frames != results[1].frames


def test_a_resumed_sweep_counts_only_the_rows_it_ran_in_its_rate():
    from dctsim.scenarios.studies.sweep.execute import SweepResult

    result = SweepResult(
        spec=None, rows=[{}] * 100, summary=[], sensitivity=[], out=None, resumed=80, wall_s=2.0
    )
    assert result.rate == 10.0


def test_table3_json_carries_its_summary(capsys):
    import json

    from dctsim.scenarios.cli import main
    from dctsim.scenarios.studies.table3 import match_counts, run_table3

    assert main(["table3", "--json", "--quiet"]) == 0
    summary = json.loads(capsys.readouterr().out)["summary"]
    within, same, signed = match_counts(run_table3())
    assert (summary["within_5_percent"], summary["differences_with_the_papers_sign"]) == (within, same)
    assert summary["rows"] == 36 and summary["differences_over_1_ms"] == signed == 14
    assert 0 < summary["open_loop_worst_error_percent"] <= summary["worst_error_percent"]


def test_simulate_says_which_parameter_and_calibration_files_it_used(tmp_path):
    import shutil

    params = tmp_path / "my_gearbox.toml"
    cal = tmp_path / "my_tcu.toml"
    shutil.copy("plant/params/wet_4th.toml", params)
    shutil.copy("ecu/calibration.toml", cal)
    proc = subprocess.run(
        [
            *DCTSIM,
            "simulate",
            "--params",
            str(params),
            "--calibration",
            str(cal),
            "--set",
            "hydraulics.supply_bar=17",
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    assert f"parameters    {params} with 1 --set" in proc.stdout and f"calibration   {cal}" in proc.stdout
    plain = subprocess.run([*DCTSIM, "simulate"], capture_output=True, text=True, timeout=120).stdout
    assert "parameters    embedded wet set" in plain and "calibration   embedded" in plain


def test_the_comparison_chart_names_each_case_in_words_and_the_plot_marks_the_interlock():
    from dctsim.scenarios.reports.plots import PHASE_STYLE, case_label
    from dctsim.scenarios.studies.table3 import run_table3

    rows = run_table3()
    assert case_label(rows[0]) == "wet up, open loop, θ_H < δ/2"
    assert len({case_label(r) for r in rows}) == 36
    assert "interlocked" in PHASE_STYLE


def test_socketcan_that_cannot_open_says_how_to_make_a_vcan_interface():
    from dctsim.ground.errors import BusError
    from dctsim.scenarios.transport.bus import open_bus

    try:
        bus = open_bus("socketcan:dctsimtest0")
    except BusError as exc:
        assert "ip link add dev dctsimtest0 type vcan" in str(exc) and "--bus local" in str(exc)
    else:  # a machine with SocketCAN and that interface
        bus.shutdown()
        pytest.skip("socketcan:dctsimtest0 exists here")


# -- a replay of a foreign capture tells one story ----------------------------------------------------------
def _capture(path, schedule, span_s):
    """A third-party capture of VEH only (no SIM_Control, no SIM_Tick), absolute time stamps, 10 ms frames:
    ``schedule`` [(from_s, SyncRequest)], none before the first."""
    import can

    codec = Codec()
    writer = can.Logger(str(path))
    for i in range(round(span_s / 0.01)):
        t = i * 0.01
        request = max(((at, r) for at, r in schedule if at <= t + 1e-9), default=(0.0, 0))[1]
        for offset, name, signals in (
            (0.0, "VEH_ShiftRequest", {"SyncRequest": request, "TargetGear": 4}),
            (0.001, "VEH_DriveState", {"OutputShaftSpeed": 3000, "EngagedGear": 3}),
        ):
            data = codec.encode(name, signals, counter=i % 15)
            frame = can.Message(timestamp=1.7e9 + t + offset, arbitration_id=codec.frame_id(name), data=data)
            writer.on_message_received(frame)
    writer.stop()


def _replay(capture, tmp_path, *extra):
    import shutil

    shutil.copy("scenarios/files/table3/wet_up_open_loop_a25.toml", tmp_path / "s.toml")
    return subprocess.run(
        [*DCTSIM, "replay", str(capture), "--scenario", str(tmp_path / "s.toml"), "--quiet", *extra],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        timeout=300,
    )


def test_a_looped_replay_of_a_foreign_capture_reports_each_request_as_its_engagement_and_exit_code_do(
    tmp_path,
):
    """t = 0 is the capture's first frame, 0.5 s before its first request (printed); each of the two passes
    engages and disengages, and the request lines, the engagements and the exit code agree."""
    capture = tmp_path / "capture.blf"
    _capture(capture, [(0.5, 1), (0.75, 2), (0.95, 0)], 1.0)
    proc = _replay(capture, tmp_path, "--loop", "2")
    out = proc.stdout
    origin = "time origin: the first frame of the recording (log time 1700000000.000000 s)"
    assert f"{origin}; the first request at 0.500 s" in out
    lines = [ln.split("→")[1].split()[0] for ln in out.splitlines() if "→" in ln]
    assert lines == ["engaged", "neutral", "done"] * 2, out
    assert out.count("engagement 1: engaged in") == 1 and out.count("engagement 2: engaged in") == 1
    assert "PASS: every request served as asked (exit 0)" in out and proc.returncode == 0


def test_a_replayed_request_the_tcu_did_not_serve_fails_the_replay(tmp_path):
    """The capture ends 50 ms after its Engage request, before the gear can be in: the line, the verdict and
    the exit code all say so."""
    capture = tmp_path / "capture.blf"
    _capture(capture, [(0.1, 1)], 0.15)
    proc = _replay(capture, tmp_path)
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert "engage    → timeout" not in proc.stdout  # a single request: no request lines, the verdict says it
    assert "FAIL: request 1 (engage at 100.0 ms) timeout" in proc.stdout and "PASS" not in proc.stdout


def test_a_tester_that_never_comes_is_no_silent_peer():
    """The TCU receives TST_DiagRequest, an event message: no cycle to miss, so no 'no … for 6 s' about it
    (it was said for every TCU with no tester on the bus); the cyclic inputs are still watched."""
    import can

    from dctsim.ecu import load_calibration
    from dctsim.ecu.single.node import SynchroniserTcuNode
    from dctsim.scenarios.process.clock import PEER_SILENCE_S, NodeRunner

    codec = Codec()
    said = []
    with can.Bus(interface="virtual", channel="silence-tcu") as bus:
        node = SynchroniserTcuNode("open-loop", load_calibration(), codec)
        assert "TST_DiagRequest" in node.receives
        runner = NodeRunner(node, bus, codec, warn=said.append)
        runner._check_silence()
        for name in node.receives:
            runner._heard[name] = time.monotonic() - PEER_SILENCE_S - 1.0
        runner._check_silence()
    cyclic = [n for n in node.receives if codec.cycle_time_s(n) is not None]
    assert cyclic and said == [f"no {name} for 6 s: is its sender on the bus?" for name in cyclic]
