"""``dctsim run``: the bus, GBX, TCU and VEH as separate processes; the runner is the time master (SIM)
and the bus logger.

Lockstep: for every tick the runner sends SIM_Tick for phase 0 (GBX, VEH), waits for their acks, then for
phase 1 (TCU), and logs every frame with the tick's simulated time as timestamp, in a fixed sender order
within each phase so that the log is deterministic too. Real time: the runner sends SIM_Control Start and
logs with wall-clock timestamps while the nodes pace themselves. Both end when VEH reports its sequence
done; the runner then sends Stop, waits for every node to write its summary and exit, and stops the bus.
"""

from __future__ import annotations

import json
import os
import signal as _signal
import subprocess
import sys
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import can

from dbc import Codec
from dbc.bus import BusError, open_bus, parse_bus
from dbc.node import CLOCK_MESSAGES, CONTROL_START, CONTROL_STOP, frame
from scenarios.batch import engagement_results
from scenarios.faults import check
from scenarios.files_io import write_atomic
from scenarios.scenario import Scenario, dump_scenario

NODE_ORDER = ("GBX", "VEH", "TCU")  # log order within a tick; GBX and VEH share phase 0
NODE_PHASE = {"GBX": 0, "VEH": 0, "TCU": 1}
PREROLL_S = 0.1
TRACE_MAX_S = 30.0  # longer runs keep no plant trace (50 µs rows: 30 s ≈ 80 MB in memory)
FLUSH_S = 0.25  # the bus log reaches the file at least this often (SIGKILL-safe to within it)
NODE_COMMAND = {"GBX": "plant", "TCU": "ecu", "VEH": "veh"}


class RunError(RuntimeError):
    """The run could not complete (a node died, a node or the bus did not answer); one line, names the node."""


@dataclass
class RunResult:
    scenario: str
    clock: str
    engagements: list
    nodes: dict
    log: str
    frames_logged: int
    out: str
    wall_s: float
    errors: list = field(default_factory=list)
    requests: list = field(default_factory=list)  # the requester's steps: request, requested_s, outcome, …
    checks: list = field(default_factory=list)  # a fault scenario's [expect], checked
    killed: list = field(default_factory=list)  # nodes the scenario killed

    @property
    def ok(self) -> bool:
        """No error, and: a fault scenario's expectations all held; otherwise every request of the sequence
        served as asked (engaged, back in neutral, done)."""
        if self.errors:
            return False
        if self.checks:
            return all(c["ok"] for c in self.checks)
        return (bool(self.engagements) and all(e["engaged"] for e in self.engagements)
                and all(r.get("outcome") in ("engaged", "neutral", "done") for r in self.requests))

    def to_json(self) -> dict:
        return {"scenario": self.scenario, "clock": self.clock, "ok": self.ok, "engagements": self.engagements,
                "requests": self.requests, "checks": self.checks, "killed": self.killed,
                "nodes": self.nodes, "log": self.log, "frames_logged": self.frames_logged, "out": self.out,
                "wall_s": round(self.wall_s, 3), "errors": self.errors}


class LocalBusServer:
    """The python-can-remote server as a supervised child process bound to 127.0.0.1."""

    def __init__(self, port: int = 0, timeout_s: float = 20.0):
        self.proc = subprocess.Popen([sys.executable, "-m", "scenarios.localbus", "--port", str(port)],
                                     stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        deadline = time.monotonic() + timeout_s
        line = ""
        while time.monotonic() < deadline:
            line = self.proc.stdout.readline()
            if line.startswith("BUS ") or self.proc.poll() is not None:
                break
        if not line.startswith("BUS "):
            err = (self.proc.stderr.read() if self.proc.poll() is not None else "").strip().splitlines()
            self.stop()
            raise RunError(f"local bus did not start: {err[-1] if err else 'no answer'}")
        self.url = line.split()[1]

    def alive(self) -> bool:
        return self.proc.poll() is None

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
        for stream in (self.proc.stdout, self.proc.stderr):
            if stream:
                stream.close()


class Runner:
    def __init__(self, scenario: Scenario, *, clock: str | None = None, bus: str | None = None,
                 log: str | Path | None = None, out: str | Path | None = None, progress=None,
                 node_timeout_s: float = 30.0, extra_node_args: dict | None = None,
                 live: tuple[str, ...] = NODE_ORDER):
        self.scenario = scenario
        #: the nodes started as processes; any other is played by the runner itself (replay)
        self.live = tuple(n for n in NODE_ORDER if n in live)
        self.clock = clock or scenario.clock
        self.bus_spec = bus or scenario.bus
        self.out = Path(out) if out else Path("dctsim-out") / scenario.name
        self.log_path = Path(log) if log else self.out / "bus.log"
        self.progress = progress or (lambda text: None)
        self.node_timeout = node_timeout_s
        self.extra_node_args = extra_node_args or {}
        self.codec = Codec()
        self.period = 1e-3
        self.procs: dict[str, subprocess.Popen] = {}
        self.server: LocalBusServer | None = None
        self.bus: can.BusABC | None = None
        self.writer = None
        self.frames_logged = 0
        self.node_frames = 0
        self.acks: dict[str, tuple[int, bool, bool]] = {}
        self._ack_ids = {self.codec.frame_id(f"{n}_TickAck"): n for n in self.live}
        self._clock_ids = {self.codec.frame_id(n) for n in CLOCK_MESSAGES}
        self._buffer: list[tuple[int, int, can.Message]] = []
        self._sender_rank = {}
        self._logging = False
        self._flushed_at = time.monotonic()
        #: set (to the signal's name) by a SIGINT/SIGTERM handler: the run stops cleanly at the next frame
        self.interrupted: str | None = None
        self.requests: list = []
        #: nodes the scenario kills (fault injection): their death is expected, not an error
        self.expected_kills = {f.node for f in scenario.faults if f.kind == "kill"}
        self.as_run = scenario  # what the nodes get (set by run())
        self.killed: dict[str, int] = {}
        self.checks: list = []
        self.logged: dict[str, int] = {}  # node frames logged, per message

    # -- set-up ---------------------------------------------------------------------------------------
    def _bus_url(self) -> str:
        if self.bus_spec == "local":
            self.server = LocalBusServer()
            return self.server.url
        kwargs = parse_bus(self.bus_spec)
        if kwargs["interface"] == "virtual":
            raise BusError(f"--bus {self.bus_spec}: python-can's virtual bus is in-process only; nodes in separate "
                           f"processes need the local bus (--bus local), a ws:// URL or socketcan")
        return self.bus_spec

    def _as_run(self) -> Scenario:
        """The scenario the nodes get. Real time: the sequence starts after a pre-roll of PREROLL_S, so every
        node ticks steadily before the first request (durations are counted from the request anyway)."""
        sc = self.scenario.with_(clock=self.clock)
        if self.clock != "realtime":
            return sc
        steps = tuple(replace(step, at_s=step.at_s + PREROLL_S) for step in sc.steps)
        faults = tuple(replace(f, from_s=f.from_s + PREROLL_S, to_s=f.to_s + PREROLL_S) for f in sc.faults)
        return sc.with_(steps=steps, faults=faults, max_s=sc.max_s + PREROLL_S)

    def _start_node(self, name: str, url: str) -> None:
        args = [sys.executable, "-m", "scenarios.cli", NODE_COMMAND[name], "--scenario", str(self.scenario_file),
                "--bus", url, "--clock", self.clock, "--summary", str(self.out / f"{name}.json")]
        if self.clock == "realtime":
            args.append("--wait-start")
        if name == "GBX" and self.scenario.max_s <= TRACE_MAX_S:
            args += ["--trace", str(self.out / "trace.csv")]
        args += self.extra_node_args.get(name, [])
        stderr = open(self.out / f"{name}.stderr", "w", encoding="utf-8")
        self.procs[name] = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=stderr,
                                            env={**os.environ, "PYTHONUNBUFFERED": "1"})
        stderr.close()

    def _check_alive(self) -> None:
        if self.server is not None and not self.server.alive():
            raise RunError("the local bus server died")
        for name, proc in self.procs.items():
            rc = proc.poll()
            if rc is not None and name in self.expected_kills and name in self.live:
                self.killed[name] = rc  # the scenario's kill fault: carry on without it
                self.live = tuple(n for n in self.live if n != name)
                self.progress(f"node {name} killed as the scenario asks (exit code {rc})")
                continue
            if rc is not None and name not in self.killed:
                tail = _tail(self.out / f"{name}.stderr")
                what = "stopped before the run ended" if rc == 0 else "died"
                raise RunError(f"node {name} {what} (exit code {rc}){': ' + tail if tail else ''}")

    # -- frames -------------------------------------------------------------------------------------
    def _rank(self, arbitration_id: int) -> int:
        rank = self._sender_rank.get(arbitration_id)
        if rank is None:
            name = self.codec.name_of(arbitration_id)
            sender = self.codec.sender(name) if name else None
            rank = NODE_ORDER.index(sender) if sender in NODE_ORDER else len(NODE_ORDER)
            self._sender_rank[arbitration_id] = rank
        return rank

    def _observe(self, msg: can.Message, sim_time: float | None) -> None:
        """Every frame of the run as it is logged (a replay compares the live nodes' frames here)."""

    def _log(self, msg: can.Message, sim_time: float | None) -> None:
        if not self._logging:  # the Ready handshake before the first tick: repeated, not part of the run
            return
        self._observe(msg, sim_time)
        if sim_time is not None:
            msg.timestamp = sim_time
            self._buffer.append((self._rank(msg.arbitration_id), len(self._buffer), msg))
        else:
            self.writer.on_message_received(msg)
            self.frames_logged += 1
        if msg.arbitration_id not in self._clock_ids:
            self.node_frames += 1
            name = self.codec.name_of(msg.arbitration_id)
            if name is not None:
                self.logged[name] = self.logged.get(name, 0) + 1

    def _flush_log_if_due(self) -> None:
        """Push what the log writer holds to the file every FLUSH_S of wall time, so a SIGKILL of the runner
        loses at most that much (text formats buffer ≈ 8 kB; BLF a whole 128 kB container otherwise)."""
        now = time.monotonic()
        if self.writer is None or now - self._flushed_at < FLUSH_S:
            return
        self._flushed_at = now
        if hasattr(self.writer, "_flush"):  # BLF: compress and write the pending container
            self.writer._flush()
        stream = getattr(self.writer, "file", None)
        if stream is not None:
            stream.flush()

    def _flush(self) -> None:
        """Write the frames of one lockstep phase in a fixed sender order (stable within a sender)."""
        self._buffer.sort(key=lambda item: (item[0], item[1]))
        for _, _, msg in self._buffer:
            self.writer.on_message_received(msg)
        self.frames_logged += len(self._buffer)
        self._buffer.clear()

    def _send(self, name: str, signals: dict, sim_time: float | None) -> None:
        msg = frame(self.codec, name, self.codec.encode(name, signals),
                    timestamp=sim_time if sim_time is not None else time.time())
        try:
            self.bus.send(msg)
        except can.CanError as exc:
            raise RunError(f"cannot send {name}: {exc}") from None
        if sim_time is not None:
            self.writer.on_message_received(msg)
            self.frames_logged += 1
        else:
            self._log(msg, None)

    def _pump(self, until, what: str, sim_time: float | None, timeout_s: float) -> None:
        """Receive and log frames until ``until()``; a silent bus is checked for dead nodes every 50 ms."""
        deadline = time.monotonic() + timeout_s
        checked = time.monotonic()
        while not until():
            self._flush_log_if_due()
            if self.interrupted is not None:
                raise RunError(f"interrupted by {self.interrupted}; stopped cleanly")
            try:
                msg = self.bus.recv(0.05)
            except can.CanError as exc:
                raise RunError(f"bus lost: {exc}") from None
            now = time.monotonic()
            if msg is None or now - checked > 0.5:
                self._check_alive()
                checked = now
                if now > deadline:
                    raise RunError(f"timed out after {timeout_s:.0f} s waiting for {what}")
            if msg is None:
                continue
            node = self._ack_ids.get(msg.arbitration_id)
            if node is not None:
                sig = self.codec.decode(msg.arbitration_id, bytes(msg.data)).signals
                self.acks[node] = (int(sig["TickCounter"]), bool(sig["Ready"]), bool(sig["Done"]))
                if sig["Ready"] and self.clock == "lockstep":
                    continue  # a node's Ready announce (every 0.2 s until it sees the first tick) can cross
                    # the start: part of the handshake, never logged, so lockstep logs stay deterministic
            self._log(msg, sim_time)

    # -- the run ---------------------------------------------------------------------------------------
    def run(self) -> RunResult:
        start = time.perf_counter()
        errors = []
        try:  # a bus that cannot be opened is the user's mistake: raise it before anything is written
            url = self._bus_url()
            self.bus = open_bus(url)
        except (BusError, RunError):
            if self.server is not None:
                self.server.stop()
            raise
        try:
            self.out.mkdir(parents=True, exist_ok=True)
            self.log_path.parent.mkdir(parents=True, exist_ok=True)
            # the nodes read the scenario as run (in-memory changes included) from the output directory
            self.scenario_file = self.out / "scenario.toml"
            self.as_run = self._as_run()
            write_atomic(self.scenario_file, dump_scenario(self.as_run))
            self.writer = can.Logger(str(self.log_path))
            for name in self.live:
                self._start_node(name, url)
            self.progress(f"bus {url}; nodes {', '.join(f'{n} (pid {p.pid})' for n, p in self.procs.items())}")
            self._pump(lambda: all(self.acks.get(n, (0, False, False))[1] for n in self.live),
                       "the nodes to come up (Ready)", 0.0 if self.clock == "lockstep" else None,
                       self.node_timeout + 30)
            self._logging = True
            if self.clock == "lockstep":
                self._run_lockstep()
            else:
                self._run_realtime()
        except RunError as exc:
            errors.append(str(exc))
        finally:
            errors += self._shutdown()
        nodes, engagements = self._collect(errors)
        return RunResult(self.scenario.name, self.clock, engagements, nodes, str(self.log_path),
                         self.frames_logged, str(self.out), time.perf_counter() - start, errors, self.requests,
                         self.checks, sorted(self.killed))

    # hooks for a runner that plays some nodes itself (scenarios.replay)
    def _inject(self, tick: int, phase: int, t: float) -> None:
        """Lockstep: put the played nodes' frames of this tick and phase on the bus (none here)."""

    def _lockstep_done(self, tick: int, t: float, acks_done: bool) -> bool:
        return acks_done

    def _max_ticks(self) -> int:
        return int(round(self.scenario.max_s / self.period)) + 2

    def _run_lockstep(self) -> None:
        max_ticks = self._max_ticks()
        report_every = 100
        for k in range(max_ticks + 1):
            t = k * self.period
            done = False
            for phase, nodes in ((0, ("GBX", "VEH")), (1, ("TCU",))):
                nodes = tuple(n for n in nodes if n in self.live)
                if nodes:
                    self._send("SIM_Tick", {"SimTime": round(t * 1e6), "TickCounter": k, "Phase": phase}, t)
                self._inject(k, phase, t)
                self._pump(lambda: all(self.acks.get(n, (-1,))[0] == k and not self.acks[n][1]
                                       for n in nodes if n in self.live),
                           f"{'/'.join(nodes)} to finish tick {k} phase {phase}", t, self.node_timeout)
                self._flush()
                done = done or any(self.acks[n][2] for n in nodes if n in self.live)
            if k % report_every == 0:
                self.progress(f"t = {t * 1e3:6.0f} ms")
            if self._lockstep_done(k, t, done):
                self._final_time = t
                return
        if "VEH" in self.killed:  # nobody left to say the sequence is over: the run ends at max_ms
            self._final_time = max_ticks * self.period
            return
        raise RunError(f"VEH did not finish within {max_ticks} ticks")

    def _realtime_started(self) -> None:
        """Real time: called right after SIM_Control Start (a replay starts its sender here)."""

    def _realtime_wait(self) -> None:
        limit = self.scenario.max_s + PREROLL_S + 5.0
        self.acks["VEH"] = (0, False, False)
        end = time.monotonic() + self.scenario.max_s + PREROLL_S
        self._pump(lambda: self.acks["VEH"][2] or ("VEH" in self.killed and time.monotonic() >= end),
                   "VEH to finish its sequence", None, limit)

    def _run_realtime(self) -> None:
        self._send("SIM_Control", {"Command": CONTROL_START}, None)
        self.start_wall = time.time()
        t0 = time.monotonic()
        self._realtime_started()
        self._realtime_wait()
        self.progress(f"sequence done after {time.monotonic() - t0:.3f} s")

    def _shutdown(self) -> list[str]:
        errors = []
        if self.bus is not None:
            try:
                self._send("SIM_Control", {"Command": CONTROL_STOP},
                           getattr(self, "_final_time", 0.0) if self.clock == "lockstep" else None)
            except RunError:
                pass
            # drain what the nodes still send while they stop (real time), bounded
            end = time.monotonic() + 10
            while time.monotonic() < end and any(p.poll() is None for p in self.procs.values()):
                try:
                    msg = self.bus.recv(0.05)
                except can.CanError:
                    break
                if msg is not None and self.clock == "realtime" and self.writer is not None:
                    self._log(msg, None)
        for name, proc in self.procs.items():
            if name in self.expected_kills and proc.poll() == -_signal.SIGKILL:
                self.killed.setdefault(name, proc.returncode)
            try:
                rc = proc.wait(10)
            except subprocess.TimeoutExpired:
                proc.terminate()
                try:
                    rc = proc.wait(5)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    rc = proc.wait(5)
                errors.append(f"node {name} did not stop on SIM_Control Stop; terminated")
            if rc not in (0, None) and name not in self.killed and not any(name in e for e in errors):
                tail = _tail(self.out / f"{name}.stderr")
                errors.append(f"node {name} exited with status {rc}{': ' + tail if tail else ''}")
        if self.writer is not None:
            if self._buffer:
                self._flush()
            self.writer.stop()
        if self.bus is not None:
            self.bus.shutdown()
        if self.server is not None:
            self.server.stop()
        return errors

    def _veh_summary(self, summaries: dict) -> dict:
        return summaries.get("VEH", {})

    def _collect(self, errors: list) -> tuple[dict, list]:
        summaries = {}
        for name in (*self.live, *self.killed):
            path = self.out / f"{name}.json"
            if path.exists():
                summaries[name] = json.loads(path.read_text(encoding="utf-8"))
            elif name in self.procs and name not in self.killed:
                errors.append(f"node {name} wrote no summary")
        nodes = {name: s.get("clock", {}) for name, s in summaries.items()}
        for name, fig in nodes.items():  # every frame a node sent is in the log?
            sent = sum(fig.get("frames_sent", {}).values())
            logged = sum(n for msg, n in self.logged.items() if self.codec.sender(msg) == name)
            fig["frames_logged"] = logged
            fig["frames_missing"] = sent - logged
        engagements = []
        if "GBX" in summaries and "TCU" in summaries:
            offset = 0.0
            gbx_start = summaries["GBX"].get("clock", {}).get("start_wall_s")
            veh_start = summaries.get("VEH", {}).get("clock", {}).get("start_wall_s")
            if gbx_start is not None and veh_start is not None:  # real time: requester clock → plant clock
                offset = veh_start - gbx_start
            engagements = [r.to_json() for r in engagement_results(summaries["GBX"], summaries["TCU"],
                                                                   self._veh_summary(summaries), self.node_frames,
                                                                   offset)]
        self.requests = self._veh_summary(summaries).get("steps", [])
        if self.scenario.expect is not None:
            # real time: node clocks related by their start times, on the TCU's (the GBX's if it was killed)
            ref = next((summaries[n] for n in ("TCU", "GBX", "VEH") if n in summaries), {})
            ref_start = ref.get("clock", {}).get("start_wall_s")
            offsets = {}
            for name, summ in summaries.items():
                start_wall = summ.get("clock", {}).get("start_wall_s")
                if start_wall is not None and ref_start is not None:
                    offsets[name] = start_wall - ref_start
            # the faults as the nodes ran them (real time: shifted by the pre-roll)
            self.checks = [c.to_json() for c in check(self.scenario.expect, self.as_run.faults, summaries,
                                                        self.codec, offsets)]
        return nodes, engagements


def _tail(path: Path) -> str:
    try:
        lines = [ln for ln in path.read_text(encoding="utf-8", errors="replace").splitlines() if ln.strip()]
    except OSError:
        return ""
    return lines[-1].strip() if lines else ""


def run(scenario: Scenario, **kwargs) -> RunResult:
    return Runner(scenario, **kwargs).run()
