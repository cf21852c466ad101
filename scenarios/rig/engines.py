"""What runs under a :class:`~scenarios.rig.rig.Rig`: the nodes in process, or as processes on a bus.

Both take the frames the test plays for a tick and return every frame of that tick on the rig's bus, as
(time s, message name, payload), in the order a lockstep bus log lists them (GBX, VEH — the test's own —,
TCU; in real time as they came):

- :class:`InProcess`: the gearbox and the ECU objects stepped here in the lockstep order (the batch wiring);
- :class:`OverTheBus`: the gearbox (``dctsim plant``) and the ECU (``dctsim ecu``, or a user's command) as
  processes, this process the time master — and, for our own nodes in lockstep, the bus itself (the
  lockstep hub, :mod:`scenarios.transport.hub`); a user's ECU and real time use the local bus server.
  Lockstep: a tick is SIM_Tick as ``dctsim run`` sends it (chained with our TCU). Real time: the nodes keep
  their own clocks and the test's steps are paced by the wall clock. Faults reach our node processes at run
  time through their control pipes (:mod:`scenarios.process.control`); so does the plant's state.
"""

from __future__ import annotations

import contextlib
import os
import shlex
import shutil
import tempfile
import time
from pathlib import Path
from typing import Any

import can

from dctsim.dbc import Codec
from dctsim.dbc.codec import DEFAULT_DBC
from dctsim.dbc.lockstep import CLOCK_MESSAGES, NODE_ORDER, Node
from dctsim.ground.errors import RigSetupError, RunError
from dctsim.ground.files import write_atomic
from dctsim.scenarios.format.dump import dump_scenario
from dctsim.scenarios.format.scenario import Scenario
from dctsim.scenarios.format.spec import Fault
from dctsim.scenarios.nodes.assembly import build_nodes, played_messages
from dctsim.scenarios.nodes.faults import FaultyNode
from dctsim.scenarios.nodes.snapshots import RECORDS, read_snapshot, snapshot_values
from dctsim.scenarios.process.control import fault_line
from dctsim.scenarios.results.summaries import ClockFigures, NodeSummaries
from dctsim.scenarios.run.gaps import GapMonitor, lateness_note, timeout_limits
from dctsim.scenarios.run.session import BusSession
from dctsim.scenarios.run.stepper import Stepper
from dctsim.scenarios.run.supervisor import startup_timeout

#: how long an ECU command has, by default, to announce itself in lockstep (TCU_TickAck Ready), s
#: (``Rig(ecu_ready_s=…)``, the plugin's ``dctsim_ecu_ready_s``)
ECU_READY_S = 20.0

TickFrames = list[tuple[float, str, bytes]]


class InProcess:
    """The gearbox and the ECU stepped in this process on the in-process lockstep loop (the batch
    wiring's), frames exchanged through the codec."""

    clock = "inprocess"

    def __init__(self, scenario: Scenario, codec: Codec, ecu: Any, trace: bool, nvm: Path | None = None):
        self.codec = codec
        # the nodes see a one-second run: the plant's trace starts that small and is taken once a second
        rig = build_nodes(scenario.with_(max_s=1.0), codec, trace=trace, nvm=nvm)
        self.gearbox = rig.gearbox
        gbx = rig.gbx if isinstance(rig.gbx, FaultyNode) else FaultyNode(rig.gbx, [], codec)
        nodes: list[Node] = [gbx]
        self.ecu: Node | None = None
        if ecu == "tcu":
            tcu = rig.tcu if isinstance(rig.tcu, FaultyNode) else FaultyNode(rig.tcu, [], codec)
            self.ecu = tcu
            nodes.append(tcu)
        elif ecu is not None:
            self.ecu = ecu
            nodes.append(ecu)
        self.nodes = nodes
        self.stepper = Stepper(nodes, codec)

    @property
    def rejected(self) -> int:
        """Frames put on the rig's bus that the DBC refuses (they reached no node)."""
        return sum(self.stepper.rejected.values())

    def tick(self, k: int, t: float, played: list[tuple[str, bytes]]) -> TickFrames:
        return [(t, name, data) for _, name, _, data, _ in self.stepper.tick(t, played)]

    def inject(self, fault: Fault, sender: str) -> None:
        node = next((n for n in self.nodes if n.name == sender and isinstance(n, FaultyNode)), None)
        if node is None:
            raise RigSetupError(
                f"inject({fault.kind!r}, {fault.message!r}): its sender {sender} is not one of "
                f"the rig's nodes"
            )
        node.faults.append(fault)

    def plant_state(self) -> dict[str, Any]:
        return snapshot_values(self.gearbox)

    def close(self) -> list[str]:
        return []


def stop_session(session: BusSession) -> list[str]:
    """Stop a rig's processes and its bus (see :meth:`BusSession.stop`, which sends Stop): their control
    pipes closed first — no more faults in, no more records out. What went wrong; the folder stays."""
    for proc in session.supervisor.procs.values():
        for stream in (proc.stdin, proc.stdout):
            if stream is not None:
                with contextlib.suppress(OSError):
                    stream.close()
    return session.stop(drain=False)


def _external_argv(ecu: str | list[str] | tuple[str, ...], url: str, dbc: Path) -> list[str]:
    argv = shlex.split(ecu) if isinstance(ecu, str) else [str(a) for a in ecu]
    return [a.replace("{bus}", url).replace("{dbc}", str(dbc)) for a in argv]


class OverTheBus:
    """The bus, the gearbox and the ECU as processes on a :class:`~scenarios.run.session.BusSession`; this
    process the time master (see the module)."""

    def __init__(
        self,
        scenario: Scenario,
        codec: Codec,
        *,
        ecu: Any,
        clock: str | None,
        node_timeout_s: float = 30.0,
        nvm: Path | None = None,
        ecu_ready_s: float = ECU_READY_S,
    ):
        self.codec = codec
        self.ecu_ready_s = ecu_ready_s
        external = ecu not in ("tcu", None)
        if external and not isinstance(ecu, str | list | tuple):
            raise RigSetupError("Rig(ecu=…): over the bus the ECU is 'tcu', None, or a command (str or list)")
        self.external = external
        self.configuration = scenario.configuration
        #: real time: the watched frames' silences (the rig's own played frames too), the rig's own lateness,
        #: what the host's lateness made the monitor say, and the nodes' clock figures (after close)
        self.gaps: GapMonitor | None = None
        self.late_ticks = 0  # ticks the rig began more than one period after their time
        self.lateness_max_s = 0.0
        self.notes: list[str] = []
        self.node_figures: dict[str, ClockFigures] = {}
        self.session = self._session(ecu)
        self.out = self.session.out
        self.supervisor = self.session.supervisor
        self._pending: TickFrames = []
        self._snapshot: bytes | None = None
        self._snap_buf = b""
        self.ecu = ecu
        self._t0 = 0.0  # real time: perf_counter() of the rig's t = 0
        self.clock = clock or "lockstep"  # never changed: an ECU that does not answer in lockstep fails
        self._snap_fd = -1
        try:
            # our own nodes in lockstep: the rig is the bus (a hub); a user's ECU, or real time: the local
            # bus, which any program attaches to
            own = ecu in ("tcu", None) and clock in (None, "lockstep")
            self.url = self.session.url or self.session.open("hub" if own else "local")
            assert self.session.bus is not None
            self.bus: can.BusABC = self.session.bus
            self.master = self.session.begin(None, clock="lockstep", node_timeout_s=node_timeout_s)
            assert self.session.log is not None
            self.log = self.session.log  # the rig keeps the frames itself (write_log)
            self.log.observers.append(self._seen)
            self.clock, self._snap_fd = self._start(scenario, ecu, clock, node_timeout_s, nvm)
        except RunError as exc:  # a server or a node that does not start: one line
            self.close()
            raise RigSetupError(f"the rig over the bus: {exc}") from None
        except BaseException:
            self.close()
            raise

    def _session(self, ecu: Any) -> BusSession:
        """The bus session this rig runs on: a new one, in a folder of its own."""
        return BusSession(Path(tempfile.mkdtemp(prefix="dctsim-rig-")), self._processes(ecu), self.codec)

    def _processes(self, ecu: Any) -> tuple[str, ...]:
        """The nodes that run as processes."""
        return ("GBX", "TCU") if ecu is not None else ("GBX",)

    def _scenario_file(self, scenario: Scenario, node_clock: str) -> Path:
        """The scenario as the node processes read it (``--scenario``)."""
        path = self.out / "scenario.toml"
        write_atomic(path, dump_scenario(scenario.with_(clock=node_clock)))
        return path

    def _node_args(self, scenario_file: Path, name: str, node_clock: str) -> list[str]:
        """A node process's arguments: the scenario, the rig's bus, its clock, its summary, control pipes."""
        args = ["--scenario", str(scenario_file), "--bus", self.url, "--clock", node_clock]
        args += ["--summary", str(self.out / f"{name}.json"), "--control"]
        return args + (["--wait-start"] if node_clock == "realtime" else [])

    def _tcu_args(self, scenario_file: Path, node_clock: str, nvm: Path | None) -> list[str]:
        """Our TCU's: a node's, and the file its fault memory is kept in (if any)."""
        return self._node_args(scenario_file, "TCU", node_clock) + (["--nvm", str(nvm)] if nvm else [])

    def _start(
        self, scenario: Scenario, ecu: Any, clock: str | None, node_timeout_s: float, nvm: Path | None
    ) -> tuple[str, int]:
        """Start the nodes and wait until they are up: the clock the rig runs, the gearbox's snapshot pipe."""
        url = self.url
        chosen = clock or "lockstep"
        node_clock = "realtime" if chosen == "realtime" else "lockstep"
        scenario_file = self._scenario_file(scenario, node_clock)
        if self.external:
            argv = _external_argv(ecu, url, DEFAULT_DBC)
            self.supervisor.start_command("TCU", argv, env={"DCTSIM_BUS": url})
            if chosen == "realtime":  # it keeps its own time: the ECU runs outside the tick protocol
                self.supervisor.live = ("GBX",)
            elif not self._announces("TCU", self.ecu_ready_s):
                raise RigSetupError(
                    f"Rig(ecu={ecu!r}): the ECU did not announce itself in lockstep (no TCU_TickAck Ready "
                    f"within {self.ecu_ready_s:g} s, Rig(ecu_ready_s=…)); an ECU on its own clock runs "
                    f"with Rig(clock='realtime')"
                )
        elif ecu == "tcu":  # in real time (in lockstep our TCU runs under GearboxHere)
            self.supervisor.start_node("TCU", self._tcu_args(scenario_file, node_clock, nvm), control=True)
        gbx_clock = "realtime" if chosen == "realtime" else "lockstep"  # an ECU that is silent: real time
        self.supervisor.start_node("GBX", self._node_args(scenario_file, "GBX", gbx_clock), control=True)
        gbx = self.supervisor.procs["GBX"]
        assert gbx.stdout is not None
        snap_fd = gbx.stdout.fileno()
        os.set_blocking(snap_fd, False)
        try:
            self.session.ready(startup_timeout(node_timeout_s + 30))
        except RunError as exc:
            raise RigSetupError(f"the rig's nodes did not come up: {exc}") from None
        self.master.clock = chosen
        if chosen == "realtime":
            played = played_messages(scenario, with_ecu=ecu is not None)
            limits = timeout_limits(scenario, self.codec, played)
            if self.external:  # a user's ECU: its own timeouts are not ours to know; the gearbox's are
                limits = {name: limit for name, limit in limits.items() if self.codec.sender(name) == "TCU"}
            self.gaps = GapMonitor(self.codec, limits, self.notes.append)
            self.master.start_realtime()
            self._t0 = time.perf_counter()
        return chosen, snap_fd

    def _announces(self, node: str, within_s: float) -> bool:
        """Wait up to ``within_s`` for ``node``'s Ready; False if it does not come (the node may live on)."""
        deadline = time.monotonic() + within_s
        try:
            self.master.pump(
                lambda: self.master.is_ready(node) or time.monotonic() > deadline,
                f"{node} to announce itself",
                0.0,
                within_s + 5,
            )
        except RunError as exc:
            raise RigSetupError(f"the ECU: {exc}") from None
        return self.master.is_ready(node)

    def _seen(self, msg: can.Message, sim_time: float | None) -> None:
        if self.master.is_ack(msg.arbitration_id) or msg.is_extended_id:
            return
        if self.gaps is not None:
            self.gaps.see(msg.arbitration_id, time.perf_counter())
        name = self.codec.name_of(msg.arbitration_id)
        if name is None or name in CLOCK_MESSAGES:
            return
        t = sim_time if sim_time is not None else time.perf_counter() - self._t0
        self._pending.append((t, name, bytes(msg.data)))

    def tick(self, k: int, t: float, played: list[tuple[str, bytes]]) -> TickFrames:
        msgs = [
            can.Message(arbitration_id=self.codec.frame_id(n), data=d, is_extended_id=False)
            for n, d in played
        ]
        try:
            if self.clock == "lockstep":
                self.master.run_tick(k, t, lambda _k, phase, _t: msgs if phase == 0 else [])
            else:
                self._realtime_tick(t, msgs)
        except RunError as exc:
            raise RigSetupError(f"the rig stopped at t = {t * 1e3:.1f} ms: {exc}") from None
        self._read_snapshots()
        frames = self._pending
        self._pending = []
        if self.clock == "lockstep":  # the log's order: by sender, stable within one
            rank = {n: i for i, n in enumerate(NODE_ORDER)}
            frames.sort(key=lambda f: rank.get(self.codec.sender(f[1]), len(NODE_ORDER)))
        return frames

    def _realtime_tick(self, t: float, msgs: list[can.Message]) -> None:
        now = time.perf_counter()
        late = now - (self._t0 + t)  # how long after its time the rig begins this tick
        self.lateness_max_s = max(self.lateness_max_s, late)
        if late > self.master.period:
            self.late_ticks += 1
        self.master.inject(msgs, None)  # type: ignore[arg-type]
        if self.gaps is not None:
            if self.gaps.start_wall is None:
                self.gaps.start_wall = self._t0
            for played in msgs:  # the rig's own frames: a late rig silences what the TCU waits for
                self.gaps.see(played.arbitration_id, now)
        deadline = self._t0 + t + self.master.period
        while True:
            remaining = deadline - time.perf_counter()
            if remaining <= 0:
                break
            msg = self.bus.recv(remaining)
            if msg is not None:
                self.log.record(msg, None)
        self.supervisor.check_alive()

    def _read_snapshots(self) -> None:
        while True:
            try:
                chunk = os.read(self._snap_fd, 1 << 16)
            except BlockingIOError:
                break
            if not chunk:
                break
            self._snap_buf += chunk
        n = RECORDS[self.configuration].size
        whole = len(self._snap_buf) // n * n
        if whole:
            self._snapshot = self._snap_buf[whole - n : whole]
            self._snap_buf = self._snap_buf[whole:]

    def inject(self, fault: Fault, sender: str) -> None:
        proc = self.supervisor.procs.get(sender)
        if proc is None or proc.stdin is None:
            what = (
                "a user's ECU (its frames are its own)" if sender == "TCU" else "not one of the rig's nodes"
            )
            raise RigSetupError(f"inject({fault.kind!r}, {fault.message!r}): its sender {sender} is {what}")
        proc.stdin.write(fault_line(fault))
        proc.stdin.flush()

    def plant_state(self) -> dict[str, Any]:
        if self._snapshot is None:
            raise RigSetupError("rig.plant: no tick has run yet")
        return read_snapshot(self._snapshot, self.configuration)

    def close(self) -> list[str]:
        """Stop the rig's processes and the bus (:func:`stop_session`); what went wrong."""
        errors = stop_session(self.session)
        if self.clock == "realtime":  # the nodes' own lateness and overruns, from their summaries
            summaries = NodeSummaries.read(self.out, tuple(self.supervisor.procs))
            self.node_figures = {
                name: summaries.clock(name) for name in self.supervisor.procs if summaries.clock(name)
            }
        shutil.rmtree(self.out, ignore_errors=True)
        return errors

    def invalid(self, excused: set[str]) -> str | None:
        """Real time: why the rig's run cannot be judged (:meth:`GapMonitor.invalid`, with the rig's own
        lateness and, once closed, the nodes'), or None."""
        if self.gaps is None:
            return None
        reason = self.gaps.invalid(excused) or self.gaps.late_nodes(self.node_figures)
        if reason is None:
            return None
        late = f"the rig {self.late_ticks} ticks late, up to {self.lateness_max_s * 1e3:.1f} ms"
        return f"{reason} ({'; '.join(filter(None, (late, lateness_note(self.node_figures))))})"

    def figures(self) -> dict[str, Any]:
        """Real time: the rig's lateness, the watched frames' silences beyond their receivers' timeouts, the
        nodes' clock figures (after close) and the monitor's warnings; empty in lockstep."""
        if self.gaps is None:
            return {}
        return {
            "rig": {"late_ticks": self.late_ticks, "lateness_max_ms": round(self.lateness_max_s * 1e3, 3)},
            "silences": self.gaps.count,
            "nodes": dict(self.node_figures),
            "notes": list(self.notes),
        }
