"""Separate processes on the local bus: lockstep = batch for all 36 Table 3 cases, logs, real clients.

Every test here starts processes and stops all of them (the runner's shutdown, or a finally clause);
loops are bounded by tick counts and timeouts. Only 127.0.0.1 is used.
"""

from __future__ import annotations

import collections
import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import can
import pytest

from dctsim.dbc import DEFAULT_DBC, Codec
from dctsim.dbc.lockstep import CLOCK_MESSAGES
from dctsim.ecu import load_calibration
from dctsim.scenarios.format import Step, load_scenario, shipped_scenarios
from dctsim.scenarios.run import LocalBusServer, Runner, run
from dctsim.scenarios.run.batch import run_scenario, run_sequence
from dctsim.scenarios.transport.bus import open_bus

sys.path.insert(0, str(Path(__file__).parent / "clients"))
import dbc_only_ecu

TABLE3 = shipped_scenarios("table3")
CODEC = Codec()
CLOCK_IDS = {CODEC.frame_id(n) for n in CLOCK_MESSAGES}


def _node_frames(path):
    return [
        (m.arbitration_id, bytes(m.data))
        for m in can.LogReader(str(path))
        if m.arbitration_id not in CLOCK_IDS
    ]


@pytest.mark.slow
def test_lockstep_over_the_bus_equals_batch_for_all_36_table3_cases(tmp_path):
    assert len(TABLE3) == 36

    def one(path):
        sc = load_scenario(path)
        lock = run(sc, out=tmp_path / sc.name)
        batch, _ = run_scenario(sc)
        return sc.name, lock, batch.to_json()

    with ThreadPoolExecutor(2) as pool:
        results = list(pool.map(one, TABLE3))
    mismatches = []
    for name, lock, batch in results:
        assert not lock.errors, (name, lock.errors)
        live = lock.engagements[0].to_json()
        if live != batch:
            diff = {k: (live[k], batch[k]) for k in batch if live[k] != batch[k]}
            mismatches.append((name, diff))
    assert not mismatches, mismatches
    # the comparison is not vacuous: the cases differ among themselves
    assert len({r[2]["duration_ms"] for r in results}) > 20


@pytest.mark.slow
def test_a_shift_sequence_in_lockstep_equals_batch_in_one_run_and_one_log(tmp_path):
    sc = load_scenario(
        next(p for p in shipped_scenarios("sequences") if p.stem == "preselect_cancel_then_downshift_wet")
    )
    lock = run(sc, out=tmp_path / "seq")
    batch, (_gbx, veh, _tcu) = run_sequence(sc)
    assert lock.ok and not lock.errors
    assert [e.to_json() for e in lock.engagements] == [r.to_json() for r in batch] and len(batch) == 2
    assert lock.requests == veh.summary()["steps"]
    requests = [
        CODEC.decode(m.arbitration_id, bytes(m.data)).signals["SyncRequest"]
        for m in can.LogReader(str(lock.log))
        if m.arbitration_id == CODEC.frame_id("VEH_ShiftRequest")
    ]
    assert {1, 2} <= set(requests)  # engage and disengage, one log


@pytest.mark.slow
def test_lockstep_log_is_deterministic_and_decodes_with_cantools(tmp_path):
    sc = load_scenario(TABLE3[0])
    a = run(sc, out=tmp_path / "a")
    b = run(sc, out=tmp_path / "b", log=tmp_path / "b" / "bus.asc")
    assert a.ok and b.ok
    log_a = Path(a.log).read_text()
    again = run(sc, out=tmp_path / "c")
    assert Path(again.log).read_text() == log_a  # byte-identical candump log, simulated timestamps
    frames = _node_frames(a.log)
    assert frames == _node_frames(b.log)  # the .asc holds the same frames
    assert len(frames) == a.engagements[0].frames
    # and the literal `dctsim simulate --json` of the same case prints the same engagement
    sc0 = load_scenario(TABLE3[0])
    sim = subprocess.run(
        [
            sys.executable,
            "-m",
            "dctsim",
            "simulate",
            "--json",
            "--clutch",
            sc0.clutch,
            "--shift",
            sc0.shift,
            "--alignment",
            str(sc0.alignment),
            "--strategy",
            sc0.strategy,
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    live = a.engagements[0].to_json()
    assert json.loads(sim.stdout) == live
    first = next(iter(can.LogReader(a.log)))
    assert first.timestamp == 0.0  # lockstep: log time is simulated time
    out = subprocess.run(
        [sys.executable, "-m", "cantools", "decode", str(DEFAULT_DBC)],
        input=log_a,
        capture_output=True,
        text=True,
        timeout=120,
        check=True,
    ).stdout
    assert out.count("TCU_SyncCmd(") == sum(1 for i, _ in frames if i == CODEC.frame_id("TCU_SyncCmd"))
    assert "SleevePosition: 8." in out and "SyncState: Engaged" in out


@pytest.mark.slow
def test_can_logger_attached_to_the_local_bus_records_the_run(tmp_path):
    server = LocalBusServer()
    log = tmp_path / "external.log"
    logger = subprocess.Popen(
        [sys.executable, "-m", "can.logger", "-i", "dctsim", "-c", server.url, "-f", str(log)],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        # can.logger prints its bus once connected; wait for that (bounded) before the run starts
        deadline = time.monotonic() + 60
        line = ""
        while time.monotonic() < deadline and "Connected to" not in line and logger.poll() is None:
            line = logger.stdout.readline()
        assert "Connected to" in line, line
        result = run(load_scenario(TABLE3[0]), bus=server.url, out=tmp_path / "run")
        assert result.ok, result.errors
    finally:
        logger.send_signal(signal.SIGINT)
        try:
            logger.wait(30)
        except subprocess.TimeoutExpired:
            logger.kill()
            logger.wait()
        server.stop()
    ours = collections.Counter(_node_frames(result.log))
    theirs = collections.Counter(_node_frames(log))
    assert sum(ours.values()) == result.engagements[0].frames > 100
    assert theirs == ours


def test_an_ecu_written_from_the_dbc_alone_drives_dctsim_plant(tmp_path):
    source = (Path(__file__).parent / "clients" / "dbc_only_ecu.py").read_text()
    assert (
        "import dbc\n" not in source
        and "from dbc" not in source
        and "ecu" not in source.split('"""')[2].split("ENGAGED_MM")[0]
    )
    server = LocalBusServer()
    summary = tmp_path / "gbx.json"
    plant = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "dctsim",
            "plant",
            "--bus",
            server.url,
            "--clock",
            "lockstep",
            "--clutch",
            "wet",
            "--shift",
            "up",
            "--alignment",
            "0.25",
            "--summary",
            str(summary),
            "--idle-timeout",
            "30",
        ],
        stderr=subprocess.PIPE,
        text=True,
    )
    bus = open_bus(server.url)
    try:
        positions = dbc_only_ecu.drive(bus, str(DEFAULT_DBC))
        rc = plant.wait(30)
    finally:
        bus.shutdown()
        if plant.poll() is None:
            plant.kill()
            plant.wait()
        server.stop()
    assert rc == 0, plant.stderr.read()
    result = json.loads(summary.read_text())
    assert result["engaged"] is True
    assert 0.05 < result["events"]["engaged"] < 0.2
    assert (
        positions[0] == pytest.approx(0.0, abs=0.01)
        and max(p for p in positions if p is not None) > load_calibration().engaged_mm
    )


@pytest.mark.slow
def test_a_node_that_dies_is_reported_by_name_and_everything_stops(tmp_path):
    sc = load_scenario(TABLE3[0]).with_(steps=(Step("none"), Step("engage", at_s=5.0)), max_s=6.0)
    holder = {}

    def progress(text):
        if text.startswith("t =") and float(text.split()[2]) >= 200 and "killed" not in holder:
            holder["killed"] = True
            holder["runner"].supervisor.procs["GBX"].send_signal(signal.SIGKILL)

    runner = Runner(sc, out=tmp_path, progress=progress)
    holder["runner"] = runner
    result = runner.run()
    assert holder.get("killed")
    assert not result.ok
    assert any("node GBX died" in e for e in result.errors), result.errors
    assert all(p.poll() is not None for p in runner.supervisor.procs.values())
    assert runner.supervisor.server is not None and not runner.supervisor.server.alive()


@pytest.mark.slow
def test_realtime_multiprocess_run_completes_and_reports_node_clocks(tmp_path):
    """The one bounded real-time test: nothing here depends on how fast the machine is, except that an
    engagement completes; the timing figures themselves are benchmarks (docs/benchmarks.md). The TCU's input
    timeout is widened to 200 cycles here, and the gearbox's command timeout to the SIL profile's: on a
    loaded machine a node can stall longer than the production 5 ms, the TCU would rightly go to SafeState
    and the run would be INVALID (the host late) — those are tested in lockstep (test_faults.py) and in
    test_realtime_verdict.py."""
    sc = load_scenario(next(p for p in shipped_scenarios("realistic") if p.stem == "rig_wet_up_realtime"))
    widened = {**sc.calibration_set, "monitoring.input_timeout_cycles": 200}
    sc = sc.with_(timing="sil", calibration_set=widened)
    result = run(sc, out=tmp_path)
    assert result.clock == "realtime"
    assert result.ok, result.errors
    assert set(result.nodes) == {"GBX", "TCU", "VEH"}
    for name, fig in result.nodes.items():
        assert fig["clock"] == "realtime" and fig["ticks"] > 50, (name, fig)
        assert {"lateness_p50_ms", "lateness_p99_ms", "lateness_max_ms", "overruns"} <= set(fig)
    assert result.frames_logged > 200
    assert first_is_absolute(result.log)


def first_is_absolute(path) -> bool:
    return next(iter(can.LogReader(str(path)))).timestamp > 1e9  # wall clock in a real-time log


def test_dctsim_bus_prints_its_url_and_serves_clients():
    proc = subprocess.Popen(
        [sys.executable, "-m", "dctsim", "bus"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    try:
        line = proc.stdout.readline()
        assert line.startswith("BUS ws://127.0.0.1:")
        url = line.split()[1]
        a, b = open_bus(url), open_bus(url)
        try:
            a.send(can.Message(arbitration_id=0x123, data=b"\x01\x02", is_extended_id=False))
            msg = b.recv(5)
            assert msg is not None and msg.arbitration_id == 0x123 and bytes(msg.data) == b"\x01\x02"
        finally:
            a.shutdown()
            b.shutdown()
    finally:
        proc.send_signal(signal.SIGINT)
        assert proc.wait(10) == 0


@pytest.mark.slow
@pytest.mark.parametrize(
    "sig, to_group, code",
    [(signal.SIGTERM, False, 143), (signal.SIGINT, True, 130)],
    ids=["sigterm", "ctrl-c-to-the-terminal-group"],
)
def test_a_signal_stops_a_run_cleanly_with_the_log_whole_and_no_process_left(tmp_path, sig, to_group, code):
    """SIGTERM to the run, or Ctrl-C as a terminal sends it (SIGINT to the whole foreground group): the
    nodes stop cleanly, the verdict says so and the exit status is a shell's (128 + the signal)."""
    scenario = tmp_path / "long.toml"
    scenario.write_text(
        'name = "long"\n[run]\nmax_ms = 20000\n[[sequence]]\nrequest = "engage"\n'
        '[[sequence]]\nrequest = "none"\nat_ms = 15000\n'
    )
    proc = subprocess.Popen(
        [sys.executable, "-m", "dctsim", "run", str(scenario), "--out", str(tmp_path / "o")],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,  # a group of its own, as a terminal's foreground job has
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    pids = []
    try:
        for _ in range(200):  # progress lines: the node pids, then every 100 simulated ms
            line = proc.stderr.readline()
            if "pid" in line:
                pids = [int(p.split(")")[0]) for p in line.split("pid ")[1:]]
            if line.startswith("[run] t =") and float(line.split()[3]) >= 300:
                break
        assert len(pids) == 3
        if to_group:
            os.killpg(proc.pid, sig)
        else:
            proc.send_signal(sig)
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == code, err
    assert out.splitlines()[-1].startswith(f"INTERRUPTED by {sig.name}: stopped cleanly")
    assert out.splitlines()[-1].endswith(f"(exit {code})") and "bus.log" in out
    assert "error" not in err and "Traceback" not in err
    frames = list(can.LogReader(str(tmp_path / "o" / "bus.log")))
    assert len(frames) > 300 * 2  # at least the 300 simulated ms before the signal
    for pid in pids:  # every node process is gone
        assert (
            not Path(f"/proc/{pid}").exists() or "zombie" in Path(f"/proc/{pid}/status").read_text().lower()
        )


@pytest.mark.slow
def test_local_bus_binds_loopback_only_unless_explicitly_allowed():
    server = LocalBusServer()
    try:
        proc_net = Path("/proc/net/tcp").read_text()
        port = int(server.url.rsplit(":", 1)[1].strip("/"))
        listening = [ln.split()[1] for ln in proc_net.splitlines()[1:] if ln.split()[3] == "0A"]
        assert f"0100007F:{port:04X}" in listening  # 127.0.0.1:port, LISTEN
        assert not any(
            addr.endswith(f":{port:04X}") and not addr.startswith("0100007F") for addr in listening
        )
    finally:
        server.stop()
    refused = subprocess.run(
        [sys.executable, "-m", "dctsim", "bus", "--host", "0.0.0.0"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert refused.returncode == 2 and "needs --allow-remote" in refused.stderr


def _command(pid):
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()[:120]
    except OSError:
        return str(pid)


def _running(pid):
    """The process exists and is not a zombie (an orphan's zombie waits for PID 1 to reap it)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def _children(pid):
    """Every descendant pid of ``pid`` (from /proc), deepest last."""
    out = []
    try:
        for task in Path(f"/proc/{pid}/task").iterdir():
            for child in (task / "children").read_text().split():
                out.append(int(child))
                out += _children(int(child))
    except OSError:
        pass
    return out


@pytest.mark.slow
@pytest.mark.parametrize("suffix", [".log", ".blf"])
def test_sigkill_of_the_runner_leaves_a_readable_log_missing_at_most_one_second_and_no_process(
    tmp_path, suffix
):
    """A listener of our own on the bus sees every frame with its wall-clock arrival; after SIGKILL of the
    runner, its log must hold at least every frame that was on the bus one second before the kill."""
    import threading

    from dctsim.scenarios.format import dump_scenario

    sc = load_scenario(TABLE3[0]).with_(steps=(Step("none"), Step("engage", at_s=8.0)), max_s=9.0)
    sc_path = tmp_path / "long.toml"
    sc_path.write_text(dump_scenario(sc))
    log = tmp_path / f"bus{suffix}"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "dctsim",
            "run",
            str(sc_path),
            "--clock",
            "lockstep",
            "--out",
            str(tmp_path / "out"),
            "--log",
            str(log),
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    children, seen, stop = [], [], threading.Event()
    listener = None
    try:
        url = None
        deadline = time.monotonic() + 60
        while url is None and time.monotonic() < deadline:
            line = proc.stderr.readline()
            if " bus ws://" in line:
                url = line.split(" bus ", 1)[1].split(";")[0].strip()
        assert url, "the runner never printed its bus"
        bus = open_bus(url)

        def listen():
            while not stop.is_set():
                try:
                    msg = bus.recv(0.05)
                except can.CanError:
                    return
                if msg is not None:
                    seen.append(time.time())

        listener = threading.Thread(target=listen, daemon=True)
        listener.start()
        while time.monotonic() < deadline and len(seen) < 3000:
            time.sleep(0.05)
        time.sleep(1.5)  # well into the real-time run
        children = _children(proc.pid)
        killed_at = time.time()
        proc.kill()
        proc.wait(10)
        left = children
        deadline = time.monotonic() + 2.0  # every child dies with the runner: none left within 2 s
        while left and time.monotonic() < deadline:
            time.sleep(0.05)
            left = [pid for pid in children if _running(pid)]
        assert not left, f"processes left after SIGKILL of the runner: {[_command(pid) for pid in left]}"
    finally:
        stop.set()
        if listener is not None:
            listener.join(5)
        for pid in reversed(children):  # the orphaned bus server and nodes: stop them all
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
        proc.stderr.close()
    assert proc.returncode == -signal.SIGKILL and len(children) >= 4  # bus server + three nodes
    frames = list(can.LogReader(str(log)))  # readable after the kill
    before = sum(1 for t in seen if t <= killed_at - 1.0)
    assert before > 1000 and len(frames) >= before, (len(frames), before, len(seen))
    print(
        f"\nSIGKILL {suffix}: {len(frames)} frames in the log, {len(seen)} seen on the bus, the log holds "
        "all "
        f"but the last {killed_at - sorted(seen)[min(len(frames), len(seen)) - 1]:.3f} s"
    )


@pytest.mark.slow
def test_frames_a_node_sent_that_the_log_lacks_are_counted_per_node(tmp_path, monkeypatch):
    """The log's completeness check: every frame the nodes say they sent is in the log, or it is reported.
    Here the runner's log is made to lose every other GBX_Pressures frame."""
    from dctsim.scenarios.run import buslog

    pressures = CODEC.frame_id("GBX_Pressures")
    seen = []
    record = buslog.BusLog.record

    def lossy(self, msg, sim_time):
        if self.started and msg.arbitration_id == pressures:
            seen.append(msg)
            if len(seen) % 2 == 0:
                return
        record(self, msg, sim_time)

    monkeypatch.setattr(buslog.BusLog, "record", lossy)
    result = run(load_scenario(TABLE3[0]), out=tmp_path)
    assert result.ok, result.errors
    lost = len(seen) // 2
    assert lost >= 5
    assert result.nodes["GBX"]["frames_missing"] == lost
    assert result.nodes["TCU"]["frames_missing"] == 0 and result.nodes["VEH"]["frames_missing"] == 0
    assert result.nodes["GBX"]["frames_logged"] == sum(result.nodes["GBX"]["frames_sent"].values()) - lost


def _other_dbc(tmp_path):
    """The DBC with TCU_SyncCmd moved from 0x0A0 to 0x0A4 and GBX_Pressures sent every 10 ms, not 5."""
    text = DEFAULT_DBC.read_text()
    assert text.count("BO_ 160 ") >= 3 and 'BA_ "GenMsgCycleTime" BO_ 288 5;' in text
    text = text.replace("BO_ 160 ", "BO_ 164 ").replace(
        'BA_ "GenMsgCycleTime" BO_ 288 5;', 'BA_ "GenMsgCycleTime" BO_ 288 10;'
    )
    path = tmp_path / "other.dbc"
    path.write_text(text)
    return path


@pytest.mark.slow
def test_another_dbc_with_other_ids_and_cycle_times_runs_the_rig(tmp_path):
    other = _other_dbc(tmp_path)
    case = next(p for p in TABLE3 if p.stem == "wet_up_open_loop_a25")
    res = subprocess.run(
        [
            sys.executable,
            "-m",
            "dctsim",
            "--dbc",
            str(other),
            "run",
            str(case),
            "--out",
            str(tmp_path / "run"),
            "--quiet",
            "--json",
        ],
        capture_output=True,
        text=True,
        timeout=180,
    )
    assert res.returncode == 0, res.stderr
    doc = json.loads(res.stdout)
    snapshot = json.loads((Path(__file__).parent / "snapshots" / "table3.json").read_text())["rows"][0]
    assert snapshot["strategy"] == "open-loop" and snapshot["alignment"] == 0.25  # wet up, as this scenario
    assert doc["engagements"][0]["duration_ms"] == pytest.approx(
        snapshot["duration_ms"]
    )  # the physics does not care
    ids = collections.Counter(m.arbitration_id for m in can.LogReader(str(tmp_path / "run" / "bus.log")))
    ticks = doc["nodes"]["GBX"]["ticks"]
    assert ids[0x0A4] == ticks and 0x0A0 not in ids  # the command on its new ID, every tick
    assert ids[0x120] == (ticks + 9) // 10  # pressures every 10 ms
    # the same through the environment, in batch: fewer pressure frames, the same engagement
    env = {**os.environ, "DCTSIM_DBC": str(other)}
    sim = subprocess.run(
        [sys.executable, "-m", "dctsim", "simulate", "--json"],
        capture_output=True,
        text=True,
        timeout=120,
        env=env,
    )
    base = subprocess.run(
        [sys.executable, "-m", "dctsim", "simulate", "--json"],
        capture_output=True,
        text=True,
        timeout=120,
        env={k: v for k, v in os.environ.items() if k != "DCTSIM_DBC"},
    )
    a, b = json.loads(sim.stdout), json.loads(base.stdout)
    assert a["duration_ms"] == b["duration_ms"] and a["frames"] < b["frames"]
    assert b["frames"] - a["frames"] == (ticks + 4) // 5 - (ticks + 9) // 10
