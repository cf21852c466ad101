"""``dctsim run``: the bus, GBX, TCU and VEH as separate processes, the runner as the time master (SIM) and
the bus logger.

A run is four parts, each a class of its own: the :class:`~scenarios.wirings.supervisor.Supervisor` (the
bus server and node processes), the :class:`~scenarios.wirings.buslog.BusLog`, the
:class:`~scenarios.wirings.timemaster.TimeMaster` (lockstep ticks or the real-time start) and the results,
collected here from the summaries the nodes write when they stop. Both clocks end when VEH reports its
sequence done; the runner then sends Stop, waits for every node to write its summary and exit, and stops the
bus. A replay is a run in which some nodes are played from a recording by a :class:`FrameSource` instead of
started as processes.
"""

from __future__ import annotations

import contextlib
import math
import sys
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import can

from dctsim.dbc import Codec
from dctsim.dbc.lockstep import CONTROL_STOP, NODE_ORDER
from dctsim.ecu import load_calibration
from dctsim.ground.errors import BusError, OutputError, RunError
from dctsim.ground.files import OutputLock, write_atomic
from dctsim.scenarios.format.dump import dump_scenario
from dctsim.scenarios.format.scenario import Scenario
from dctsim.scenarios.nodes.assembly import calibration_file, command_timeout_cycles
from dctsim.scenarios.results.run import RunResult
from dctsim.scenarios.results.summaries import ClockFigures, NodeSummaries
from dctsim.scenarios.wirings.bus import open_bus, parse_bus
from dctsim.scenarios.wirings.buslog import BusLog, check_log_format
from dctsim.scenarios.wirings.collect import collect_summaries, run_results
from dctsim.scenarios.wirings.gaps import GapMonitor
from dctsim.scenarios.wirings.source import FrameSource
from dctsim.scenarios.wirings.supervisor import Supervisor
from dctsim.scenarios.wirings.timemaster import TimeMaster

__all__ = ["PREROLL_S", "FrameSource", "RunError", "RunResult", "Runner", "run"]

PREROLL_S = 0.1  # real time: every node ticks steadily this long before the first request
TRACE_MAX_S = 30.0  # longer runs keep no plant trace (50 µs rows: 30 s ≈ 80 MB in memory)


class Runner:
    """One run of ``scenario`` with its nodes as processes (those of ``source`` played by the runner)."""

    def __init__(
        self,
        scenario: Scenario,
        *,
        clock: str | None = None,
        bus: str | None = None,
        log: str | Path | None = None,
        out: str | Path | None = None,
        progress: Callable[[str], None] | None = None,
        node_timeout_s: float = 30.0,
        extra_node_args: dict[str, list[str]] | None = None,
        source: FrameSource | None = None,
        observer: Callable[[can.Message, float], None] | None = None,
        warn: Callable[[str], None] | None = None,
    ):
        self.scenario = scenario
        self.source = source
        self.observer = observer
        played = source.nodes if source is not None else ()
        self.clock = clock or scenario.clock
        self.bus_spec = bus or scenario.bus
        self.out = Path(out) if out else Path("dctsim-out") / scenario.name
        self.log_path = Path(log) if log else self.out / "bus.log"
        self.progress = progress or (lambda text: None)
        #: said at once, even without progress: the host falling behind real time
        self.warn = warn or (lambda text: print(f"dctsim run: warning: {text}", file=sys.stderr, flush=True))
        self.node_timeout = node_timeout_s
        self.extra_node_args = extra_node_args or {}
        self.codec = Codec()
        self.period = 1e-3
        #: the nodes started as processes, and those the scenario kills (expected to die)
        self.supervisor = Supervisor(
            self.out,
            tuple(n for n in NODE_ORDER if n not in played),
            {f.node for f in scenario.faults if f.kind == "kill" and f.node},
            self.progress,
        )
        self.bus: can.BusABC | None = None
        self.buslog: BusLog | None = None
        self.master: TimeMaster | None = None
        self.scenario_file = self.out / "scenario.toml"
        self.as_run = scenario  # what the nodes get (set by run())
        #: set (to the signal's name) by a SIGINT/SIGTERM handler: the run stops cleanly at the next frame
        self.interrupted: str | None = None

    # -- set-up ---------------------------------------------------------------------------------------
    def _bus_url(self) -> str:
        if self.bus_spec == "local":
            return self.supervisor.start_server()
        kwargs = parse_bus(self.bus_spec)
        if kwargs["interface"] == "virtual":
            raise BusError(
                f"--bus {self.bus_spec}: python-can's virtual bus is in-process only; nodes in separate "
                f"processes need the local bus (--bus local), a ws:// URL or socketcan"
            )
        return self.bus_spec

    def _as_run(self) -> Scenario:
        """The scenario the nodes get. Real time: the sequence starts after a pre-roll of PREROLL_S, so every
        node ticks steadily before the first request (durations are counted from the request anyway)."""
        if self.source is not None:
            return self.source.as_run(self.scenario, self.clock)
        sc = self.scenario.with_(clock=self.clock)
        if self.clock != "realtime":
            return sc
        steps = tuple(replace(step, at_s=step.at_s + PREROLL_S) for step in sc.steps)
        faults = tuple(replace(f, from_s=f.from_s + PREROLL_S, to_s=f.to_s + PREROLL_S) for f in sc.faults)
        return sc.with_(steps=steps, faults=faults, max_s=sc.max_s + PREROLL_S)

    def _timeout_limits(self) -> dict[str, float]:
        """The longest silence each receiver accepts of the frames its timeouts watch, s."""
        sc = self.as_run
        cal = load_calibration(calibration_file(sc), overrides=sc.calibration_set or None)
        cycles = {"GBX_SleevePosition": cal.input_timeout_cycles, "GBX_Pressures": cal.input_timeout_cycles}
        limits = {name: n * self.codec.period_s(name) for name, n in cycles.items()}
        limits["TCU_SyncCmd"] = command_timeout_cycles(sc) * self.codec.period_s("TCU_SyncCmd")
        return limits

    def _node_args(self, name: str, url: str) -> list[str]:
        args = [
            "--scenario",
            str(self.scenario_file),
            "--bus",
            url,
            "--clock",
            self.clock,
            "--summary",
            str(self.out / f"{name}.json"),
        ]
        args += ["--wait-start"] if self.clock == "realtime" else []
        args += ["--keep-running"] if name == "VEH" else []  # the run stops it, once all have settled
        if name == "TCU" and self._chained():
            args += ["--chain-after", ",".join(n for n in ("GBX", "VEH") if n in self.supervisor.live)]
        if name == "GBX" and self.scenario.max_s <= TRACE_MAX_S:
            args += ["--trace", str(self.out / "trace.csv")]
        return args + self.extra_node_args.get(name, [])

    def _chained(self) -> bool:
        """Lockstep on dctsim's bus with our TCU and a live GBX or VEH: the TCU runs each tick on their acks
        (with both played, the TCU's tick must follow their played frames: phase by phase)."""
        live = self.supervisor.live
        return bool(
            self.clock == "lockstep"
            and getattr(self.bus, "batches", False)
            and "TCU" in live
            and any(n in live for n in ("GBX", "VEH"))
        )

    def _observe(self, msg: can.Message, sim_time: float | None) -> None:
        if self.observer is None:
            return
        if sim_time is not None:
            self.observer(msg, sim_time)
        else:
            start = self.master.start_wall if self.master is not None else None
            self.observer(msg, time.time() - start if start is not None else 0.0)

    # -- the run ---------------------------------------------------------------------------------------
    def run(self) -> RunResult:
        start = time.perf_counter()
        check_log_format(self.log_path)
        try:  # a bus that cannot be opened is the user's mistake: raise it before anything is written
            url = self._bus_url()
            self.bus = open_bus(url)
        except (BusError, RunError):
            self.supervisor.stop_server()
            raise
        try:  # the output folder is this run's alone while it runs (a second run on it is refused)
            self.out.mkdir(parents=True, exist_ok=True)
            lock = OutputLock(self.out)
        except (OutputError, OSError) as exc:
            self.bus.shutdown()
            self.supervisor.stop_server()
            if isinstance(exc, OutputError):
                raise
            raise OutputError(
                f"{self.out}: cannot write the run's output there: {exc.strerror or exc}"
            ) from None
        try:
            return self._run_locked(start, url)
        finally:
            lock.release()

    def _run_locked(self, start: float, url: str) -> RunResult:
        errors: list[str] = []
        assert self.bus is not None  # opened by run()
        try:
            self.log_path.parent.mkdir(parents=True, exist_ok=True)
            # the nodes read the scenario as run (in-memory changes included) from the output directory
            self.as_run = self._as_run()
            write_atomic(self.scenario_file, dump_scenario(self.as_run))
            self.buslog = BusLog(self.log_path, self.codec)
            self.buslog.observers.append(self._observe)
            self.master = TimeMaster(
                self.bus,
                self.codec,
                self.buslog,
                self.supervisor,
                clock=self.clock,
                period_s=self.period,
                node_timeout_s=self.node_timeout,
                progress=self.progress,
            )
            self.master.chained = self._chained()
            if self.clock == "realtime":
                self.master.gaps = GapMonitor(self.codec, self._timeout_limits(), self.warn)
            for name in self.supervisor.live:
                self.supervisor.start_node(name, self._node_args(name, url))
            self.progress(
                f"bus {url}; nodes "
                f"{', '.join(f'{n} (pid {p.pid})' for n, p in self.supervisor.procs.items())}"
            )
            self._forward_interrupt()
            self.master.wait_ready(self.node_timeout + 30)
            self.buslog.started = True
            if self.clock == "lockstep":
                self._run_lockstep(self.master)
            else:
                self._run_realtime(self.master, url)
        except RunError as exc:
            errors.append(str(exc))
        finally:
            errors += self._shutdown()
        if self.buslog is not None and self.buslog.error is not None:
            raise OutputError(self.buslog.error)  # the log is not whole: no result stands on it
        summaries, nodes = collect_summaries(self.out, self.supervisor, self.buslog, self.codec, errors)
        engagements, requests, checks = run_results(
            summaries, self.source, self.buslog, self.scenario.expect, self.as_run.faults, self.codec
        )
        notes = summaries.notes() + self._blame_lateness(summaries, nodes)
        return RunResult(
            self.scenario.name,
            self.clock,
            engagements,
            nodes,
            str(self.log_path),
            self.buslog.frames_logged if self.buslog else 0,
            str(self.out),
            time.perf_counter() - start,
            errors,
            requests,
            checks,
            sorted(self.supervisor.killed),
            self.master.rejected if self.master is not None else {},
            notes,
        )

    def _blame_lateness(self, summaries: NodeSummaries, nodes: dict[str, ClockFigures]) -> list[str]:
        """Real time: TCU timeout faults that came with a gap of their input on the bus (the host late)."""
        gaps = self.master.gaps if self.master is not None else None
        if gaps is None or summaries.tcu is None or "start_wall_s" not in nodes.get("TCU", {}):
            return []
        t0 = nodes["TCU"]["start_wall_s"]
        faults = [(t0 + e["t"], e["fault"]) for e in summaries.tcu.get("fault_log", [])]
        return gaps.blame(faults, {f.message for f in self.as_run.faults if f.message})

    def _forward_interrupt(self) -> None:
        if self.master is not None and self.interrupted is not None:
            self.master.interrupted = self.interrupted

    def interrupt(self, signal_name: str) -> None:
        """Stop the run cleanly at the next frame (from a SIGINT/SIGTERM handler)."""
        self.interrupted = signal_name
        if self.master is not None:
            self.master.interrupted = signal_name

    def _run_lockstep(self, master: TimeMaster) -> None:
        source = self.source
        if source is None:
            master.run_lockstep(
                round(self.scenario.max_s / self.period) + 2, lambda tick, t, acks_done: acks_done
            )
            return
        end = source.end_s
        master.run_lockstep(
            math.ceil(end / self.period) + 1,
            lambda tick, t, acks_done: t >= end - self.period - 1e-9,  # the last recorded tick
            source.lockstep_frames,
        )

    def _run_realtime(self, master: TimeMaster, url: str) -> None:
        master.start_realtime()
        t0 = time.monotonic()
        source = self.source
        if source is None:
            limit = self.scenario.max_s + PREROLL_S + 5.0
            master.acks["VEH"] = (0, False, False)
            end = time.monotonic() + self.scenario.max_s + PREROLL_S
            master.pump(
                lambda: (
                    master.acks["VEH"][2] or ("VEH" in self.supervisor.killed and time.monotonic() >= end)
                ),
                "VEH to finish its sequence",
                None,
                limit,
            )
        else:
            source.start(url)
            deadline = time.monotonic() + source.end_s + 0.05
            try:
                master.pump(
                    lambda: source.finished() and time.monotonic() >= deadline,
                    "the replay to finish",
                    None,
                    source.end_s + 10.0,
                )
            finally:
                error = source.close()
            if error:
                raise RunError(error)
        self.progress(f"sequence done after {time.monotonic() - t0:.3f} s")

    def _shutdown(self) -> list[str]:
        errors: list[str] = []
        if self.bus is not None and self.master is not None:
            with contextlib.suppress(RunError):  # the bus may be gone already
                self.master.send(
                    "SIM_Control",
                    {"Command": CONTROL_STOP},
                    self.master.final_time_s if self.clock == "lockstep" else None,
                )
            # drain what the nodes still send while they stop (real time), bounded
            end = time.monotonic() + 10
            while time.monotonic() < end and self.supervisor.any_running():
                try:
                    msg = self.bus.recv(0.05)
                except can.CanError:
                    break
                if msg is not None and self.clock == "realtime" and self.buslog is not None:
                    self.buslog.record(msg, None)
        errors += self.supervisor.wait_all()
        if self.buslog is not None:
            self.buslog.close()
        if self.bus is not None:
            self.bus.shutdown()
        self.supervisor.stop_server()
        return errors


def run(scenario: Scenario, **kwargs: Any) -> RunResult:
    """Run ``scenario`` with its nodes as processes on a bus (see :class:`Runner` for the options)."""
    return Runner(scenario, **kwargs).run()
