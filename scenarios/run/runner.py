"""``dctsim run`` over a bus: a scenario of either configuration with its GBX, TCU and VEH as separate
processes, the runner as the time master (SIM) and the bus logger.

A run is its :class:`~scenarios.run.session.BusSession` (the bus, the node processes, the time master —
lockstep ticks or the real-time start — and the bus log) and the results, collected from the summaries the
nodes write when they stop (:mod:`.outputs`). Both clocks end when VEH reports its sequence done; the session
then sends Stop, waits for every node to write its summary and exit, and stops the bus. A replay is a run in
which some nodes are played from a recording by a :class:`FrameSource` instead of started as processes.
"""

from __future__ import annotations

import math
import signal
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any, cast

import can

from dctsim.dbc import Codec
from dctsim.dbc.lockstep import LOCKSTEP_MAX_S, NODE_ORDER
from dctsim.ground.errors import OutputError, OutputLost, RunError, ScenarioError
from dctsim.ground.files import FileLock, OutputLock, write_atomic
from dctsim.scenarios.format.dump import dump_scenario
from dctsim.scenarios.format.scenario import Scenario
from dctsim.scenarios.results.outcome import outcome
from dctsim.scenarios.results.run import RunResult
from dctsim.scenarios.results.summaries import ClockFigures, NodeSummaries
from dctsim.scenarios.run.buslog import check_log_format
from dctsim.scenarios.run.gaps import GapMonitor, lateness_note, timeout_limits
from dctsim.scenarios.run.outputs import collect_summaries
from dctsim.scenarios.run.session import BusSession
from dctsim.scenarios.run.source import FrameSource
from dctsim.scenarios.run.supervisor import startup_timeout
from dctsim.scenarios.run.timemaster import Interrupted, TimeMaster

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
        stop_on_signals: bool = False,
    ):
        self.scenario = scenario
        #: SIGINT/SIGTERM stop the run cleanly while it runs (the command line's; a library caller keeps its
        #: own handlers)
        self.stop_on_signals = stop_on_signals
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
        #: the bus session: the nodes started as processes, and those the scenario kills (expected to die)
        self.session = BusSession(
            self.out,
            tuple(n for n in NODE_ORDER if n not in played),
            self.codec,
            expected_kills={f.node for f in scenario.faults if f.kind == "kill" and f.node},
            progress=self.progress,
        )
        self.supervisor = self.session.supervisor
        self.scenario_file = self.out / "scenario.toml"
        self.as_run = scenario  # what the nodes get (set by run())
        #: set (to the signal's name) by a SIGINT/SIGTERM handler: the run stops cleanly at the next frame
        self.interrupted: str | None = None

    @property
    def master(self) -> TimeMaster | None:
        return self.session.master

    # -- set-up ---------------------------------------------------------------------------------------
    def _as_run(self) -> Scenario:
        """The scenario the nodes get. Real time: a single synchroniser's sequence starts after a pre-roll of
        PREROLL_S, so every node ticks steadily before the first request (durations are counted from the
        request anyway); a whole-gearbox drive starts at once, as its vehicle has it."""
        if self.source is not None:
            return self.source.as_run(self.scenario, self.clock)
        sc = self.scenario.with_(clock=self.clock)
        if self.clock != "realtime" or sc.gearbox:
            return sc
        steps = tuple(replace(step, at_s=step.at_s + PREROLL_S) for step in sc.steps)
        faults = tuple(replace(f, from_s=f.from_s + PREROLL_S, to_s=f.to_s + PREROLL_S) for f in sc.faults)
        return sc.with_(steps=steps, faults=faults, max_s=sc.max_s + PREROLL_S)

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
        if name == "GBX" and not self.scenario.gearbox and self.scenario.max_s <= TRACE_MAX_S:
            args += ["--trace", str(self.out / "trace.csv")]
        return args + self.extra_node_args.get(name, [])

    def _chained(self) -> bool:
        """Lockstep on dctsim's bus with our TCU and a live GBX or VEH: the TCU runs each tick on their acks
        (with both played, the TCU's tick must follow their played frames: phase by phase). The whole
        gearbox keeps the two-phase protocol: its logs hold a phase-1 SIM_Tick a tick."""
        live = self.supervisor.live
        return bool(
            self.clock == "lockstep"
            and not self.scenario.gearbox
            and getattr(self.session.bus, "batches", False)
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
        """Run the scenario over the bus; with ``stop_on_signals``, SIGINT/SIGTERM stop it cleanly (the
        result says :attr:`RunResult.interrupted`)."""
        if not self.stop_on_signals or threading.current_thread() is not threading.main_thread():
            return self._run()
        before = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
        for sig in before:
            signal.signal(sig, lambda signum, _frame: self.interrupt(signal.Signals(signum).name))
        try:
            return self._run()
        finally:
            for sig, handler in before.items():
                signal.signal(sig, handler)

    def _run(self) -> RunResult:
        start = time.perf_counter()
        check_log_format(self.log_path)
        length = self._as_run().max_s
        if self.clock == "lockstep" and length > LOCKSTEP_MAX_S:
            raise ScenarioError(
                f"{self.scenario.name}: a lockstep run lasts at most {LOCKSTEP_MAX_S * 1e3:.0f} ms "
                f"(SIM_Tick's time is 32 bits of µs), not {length * 1e3:.0f}; run it in batch or real time"
            )
        url = self.session.open(self.bus_spec)  # the user's mistake: raised before anything is written
        try:  # the output folder and the log are this run's alone while it runs (a second run is refused)
            self.out.mkdir(parents=True, exist_ok=True)
            self.log_path.parent.mkdir(parents=True, exist_ok=True)
            lock = OutputLock(self.out)
            try:
                log_lock = FileLock(self.log_path)
            except OutputError:
                lock.release()
                raise
        except (OutputError, OSError) as exc:
            self.session.stop(drain=False)
            if isinstance(exc, OutputError):
                raise
            raise OutputError(
                f"{self.out}: cannot write the run's output there: {exc.strerror or exc}"
            ) from None
        try:
            return self._run_locked(start, url)
        finally:
            log_lock.release()
            lock.release()

    def _run_locked(self, start: float, url: str) -> RunResult:
        errors: list[str] = []
        session = self.session
        try:
            self.log_path.parent.mkdir(parents=True, exist_ok=True)
            # the nodes read the scenario as run (in-memory changes included) from the output directory
            self.as_run = self._as_run()
            write_atomic(self.scenario_file, dump_scenario(self.as_run))
            master = session.begin(
                self.log_path, clock=self.clock, period_s=self.period, node_timeout_s=self.node_timeout
            )
            assert session.log is not None  # made by begin()
            session.log.observers.append(self._observe)
            master.chained = self._chained()
            if self.clock == "realtime":
                master.gaps = GapMonitor(self.codec, timeout_limits(self.as_run, self.codec), self.warn)
            for name in self.supervisor.live:
                session.start_node(name, self._node_args(name, url))
            self.progress(
                f"bus {url}; nodes "
                f"{', '.join(f'{n} (pid {p.pid})' for n, p in self.supervisor.procs.items())}"
            )
            self._forward_interrupt()
            session.ready(startup_timeout(self.node_timeout + 30))
            if self.clock == "lockstep":
                self._run_lockstep(master)
            else:
                self._run_realtime(master, url)
        except Interrupted:
            pass  # said by the verdict; the nodes are stopped as at the end of any run
        except RunError as exc:
            errors.append(str(exc))
        finally:
            errors += session.stop(interrupted=self.interrupted is not None)
        buslog = session.log
        if buslog is not None and buslog.error is not None:
            raise OutputLost(buslog.error)  # the log is not whole: no result stands on it
        summaries, nodes = collect_summaries(
            self.out, self.supervisor, buslog, self.codec, errors, self.interrupted is not None
        )
        played = None
        if self.source is not None and "VEH" in self.source.nodes and not self.scenario.gearbox:
            played = self.source.requests(cast(dict, summaries.tcu))  # the requests as the recording has them
        frames = buslog.per_request.counts if buslog is not None else []
        result = outcome(self.as_run, summaries, self.codec, frames, played)
        notes = summaries.notes() + self._blame_lateness(summaries, nodes)
        notes += buslog.notes() if buslog is not None else []
        if self.master is not None and self.master.spoofed:
            lockstep = (
                "; this lockstep log is not the run's deterministic one" if self.clock == "lockstep" else ""
            )
            notes.append(
                f"{self.master.spoofed_text()} on the bus from another sender, none acted on{lockstep}"
            )
        return RunResult(
            self.scenario.name,
            self.clock,
            result.engagements,
            nodes,
            str(self.log_path),
            buslog.frames_logged if buslog else 0,
            str(self.out),
            time.perf_counter() - start,
            errors,
            result.requests,
            result.checks,
            sorted(self.supervisor.killed),
            self.master.rejected if self.master is not None else {},
            notes,
            configuration=self.scenario.configuration,
            rails=result.rails,
            shifts=result.shifts,
            faults=result.faults,
            interrupted=self.interrupted,
            invalid=self._invalid(nodes),
        )

    def _invalid(self, nodes: dict[str, ClockFigures]) -> str | None:
        """Real time: why the run cannot be judged (:meth:`GapMonitor.invalid`), the messages a fault of
        the scenario silences or a node it kills sends excused; with the nodes' lateness and overruns."""
        gaps = self.master.gaps if self.master is not None else None
        if gaps is None:
            return None
        killed = {f.node for f in self.as_run.faults if f.kind == "kill"}
        silenced = {m.name for m in self.codec.db.messages if m.senders and m.senders[0] in killed}
        reason = gaps.invalid(self._faulted_messages() | silenced) or gaps.late_nodes(nodes)
        late = lateness_note(nodes)
        return f"{reason} ({late})" if reason and late else reason

    def _blame_lateness(self, summaries: NodeSummaries, nodes: dict[str, ClockFigures]) -> list[str]:
        """Real time: TCU timeout faults that came with a gap of their input on the bus (the host late)."""
        gaps = self.master.gaps if self.master is not None else None
        if gaps is None or summaries.tcu is None or "start_wall_s" not in nodes.get("TCU", {}):
            return []
        t0 = nodes["TCU"]["start_wall_s"]
        faults = [(t0 + e["t"], e["fault"]) for e in summaries.tcu.get("fault_log", [])]
        return gaps.blame(faults, self._faulted_messages())

    def _faulted_messages(self) -> set[str]:
        """The messages a fault of the scenario acts on: their silence is the scenario's, not the host's."""
        return {f.message for f in self.as_run.faults if f.message}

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
            master.await_done("VEH")
            end = time.monotonic() + self.scenario.max_s + PREROLL_S
            master.pump(
                lambda: (
                    master.is_done("VEH") or ("VEH" in self.supervisor.killed and time.monotonic() >= end)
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


def run(scenario: Scenario, **kwargs: Any) -> RunResult:
    """Run ``scenario`` with its nodes as processes on a bus (see :class:`Runner` for the options)."""
    return Runner(scenario, **kwargs).run()
