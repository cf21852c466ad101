"""The time master (SIM): the runner's one connection to the bus, which paces the nodes and hears everything.

Lockstep: for every tick it sends SIM_Tick for phase 0 (GBX, VEH), waits for their acks, then for phase 1
(TCU); the frames of each phase go to the bus log in a fixed order. Real time: it sends SIM_Control Start
and listens while the nodes pace themselves. Either way every frame it receives is logged, and a silent
bus is a reason to look for dead nodes.
"""

from __future__ import annotations

import functools
import time
from collections.abc import Callable, Sequence
from typing import NamedTuple

import can

from dctsim.dbc import Codec
from dctsim.dbc.lockstep import CONTROL_START, NODE_ORDER, TICK_COUNTER_MODULO
from dctsim.ground.errors import RunError
from dctsim.scenarios.process.frames import accept_frame, frame
from dctsim.scenarios.run.buslog import BusLog
from dctsim.scenarios.run.gaps import GapMonitor
from dctsim.scenarios.run.supervisor import Supervisor


class Interrupted(RunError):
    """The run was stopped by a signal (its name is the message): not an error of the run's own."""


class Ack(NamedTuple):
    """A node's latest ``<NODE>_TickAck``: the tick it acknowledged, whether it was its Ready announce, and
    whether the node has nothing more to do (Done)."""

    tick: int
    ready: bool
    done: bool


#: no ack heard yet
NO_ACK = Ack(-1, False, False)


class TimeMaster:
    """Sends the clock frames of a run, receives and logs every frame, keeps the nodes' latest acks.

    ``interrupted`` is set (to the signal's name) by a SIGINT/SIGTERM handler: the run then stops cleanly at
    the next frame."""

    def __init__(
        self,
        bus: can.BusABC,
        codec: Codec,
        log: BusLog,
        supervisor: Supervisor,
        *,
        clock: str,
        period_s: float = 1e-3,
        node_timeout_s: float = 30.0,
        progress=None,
    ):
        self.bus = bus
        self.codec = codec
        self.log = log
        self.supervisor = supervisor
        self.clock = clock
        self.period = period_s
        self.node_timeout = node_timeout_s
        self.progress = progress or (lambda text: None)
        self.acks: dict[str, Ack] = {}  # node → its latest ack
        #: acks refused (a short or remote TickAck, an error frame on its ID): message → reason → count
        self.rejected: dict[str, dict[str, int]] = {}
        #: real time: watches the gaps of the frames the timeouts depend on (set by the runner)
        self.gaps: GapMonitor | None = None
        self._ack_ids = {codec.frame_id(f"{n}_TickAck"): n for n in supervisor.live}
        self._clock_ids = {codec.frame_id(n): n for n in ("SIM_Tick", "SIM_Control")}
        self._tick: int | None = None  # lockstep: the tick being run
        self._acked_in_tick: set[str] = set()  # … and the nodes that have acked it
        self.interrupted: str | None = None
        #: lockstep on dctsim's bus with our own phase-1 nodes (started with ``--chain-after``): one SIM_Tick
        #: a tick, the phase-1 nodes running on the phase-0 nodes' acks — a hop and a frame less per tick
        self.chained = False
        self.final_time_s = 0.0  # lockstep: the simulated time of the last tick
        self.start_wall: float | None = None  # real time: wall-clock time of SIM_Control Start

    # -- frames ---------------------------------------------------------------------------------------
    def send(self, name: str, signals: dict, sim_time: float | None) -> None:
        """Send one clock frame; lockstep frames (``sim_time``) go to the log at once, ahead of their
        phase."""
        msg = frame(
            self.codec,
            name,
            self.codec.encode(name, signals),
            timestamp=sim_time if sim_time is not None else time.time(),
        )
        try:
            self.bus.send(msg)
        except can.CanError as exc:
            raise RunError(f"cannot send {name}: {exc}") from None
        if sim_time is not None:
            self.log.write_now(msg)
        else:
            self.log.record(msg, None)

    def inject(self, msgs: Sequence[can.Message], sim_time: float) -> None:
        """Put frames of nodes the runner plays itself on the bus (a replay), logged like the nodes' own."""
        for msg in msgs:
            try:
                self.bus.send(msg)
            except can.CanError as exc:
                name = self.codec.name_of(msg.arbitration_id) or hex(msg.arbitration_id)
                raise RunError(f"cannot send recorded {name}: {exc}") from None
            self.log.record(msg, sim_time, injected=True)

    def pump(self, until: Callable[[], bool], what: str, sim_time: float | None, timeout_s: float) -> None:
        """Receive and log frames until ``until()``; a silent bus is checked for dead nodes every 50 ms."""
        deadline = time.monotonic() + timeout_s
        checked = time.monotonic()
        while not until():
            self.log.flush_if_due()
            if self.log.error is not None:
                raise RunError(self.log.error)
            if self.interrupted is not None:
                raise Interrupted(self.interrupted)
            try:
                msg = self.bus.recv(0.05)
            except can.CanError as exc:
                raise RunError(f"bus lost: {exc}") from None
            now = time.monotonic()
            if msg is None or now - checked > 0.5:
                self.supervisor.check_alive()
                checked = now
                if now > deadline:
                    raise RunError(f"timed out after {timeout_s:.0f} s waiting for {what}{self._hint()}")
            if msg is None:
                continue
            if self.gaps is not None:
                self.gaps.see(msg.arbitration_id, time.time())
            if msg.arbitration_id in self._clock_ids:  # the master's own messages: someone else's copy
                self._spoof(self._clock_ids[msg.arbitration_id])
                self.log.record(msg, sim_time)
                continue
            node = self._ack_ids.get(msg.arbitration_id)
            decoded = accept_frame(self.codec, msg, self.rejected) if node is not None else None
            if node is not None and decoded is not None:
                sig = decoded.signals
                if self._out_of_turn(node, sig):
                    self._spoof(f"{node}_TickAck")
                    self.log.record(msg, sim_time)
                    continue
                self.acks[node] = Ack(int(sig["TickCounter"]), bool(sig["Ready"]), bool(sig["Done"]))
                if sig["Ready"] and self.clock == "lockstep":
                    continue  # a node's Ready announce (every 0.2 s until it sees the first tick) can cross
                    # the start: part of the handshake, never logged, so lockstep logs stay deterministic
            self.log.record(msg, sim_time)

    def _out_of_turn(self, node: str, sig: dict) -> bool:
        """Lockstep: a TickAck no node sends — not the running tick's counter, or a second one in it (a
        node acks each tick once; its Ready announces are the handshake's)."""
        if self.clock != "lockstep" or self._tick is None or sig["Ready"]:
            return False
        if int(sig["TickCounter"]) != self._tick % TICK_COUNTER_MODULO or node in self._acked_in_tick:
            return True
        self._acked_in_tick.add(node)
        return False

    @property
    def spoofed(self) -> dict[str, int]:
        """Frames forged on the clock protocol's IDs (message → count, the ``forged`` of :attr:`rejected`): a
        SIM_Tick or SIM_Control from another sender, a lockstep TickAck out of turn (not the tick's counter, a
        second one in a tick) — never acted on; a lockstep log that holds them is not the run's deterministic
        one."""
        return {name: r["forged"] for name, r in self.rejected.items() if "forged" in r}

    def _spoof(self, name: str) -> None:
        if not self.spoofed:
            self.progress(f"a forged {name} on the bus (another sender on the clock protocol's IDs)")
        reasons = self.rejected.setdefault(name, {})
        reasons["forged"] = reasons.get("forged", 0) + 1

    def _hint(self) -> str:
        if not self.spoofed:
            return ""
        return f" ({self.spoofed_text()}: the nodes may be out of step)"

    def spoofed_text(self) -> str:
        """The forged clock frames seen, in a few words ('' if none)."""
        spoofed = self.spoofed
        what = ", ".join(f"{n} {name}" for name, n in sorted(spoofed.items()))
        return f"{sum(spoofed.values())} forged clock frames ({what})" if spoofed else ""

    def _begin_tick(self, k: int) -> None:
        self._tick = k
        self._acked_in_tick = set()

    # -- the clocks -------------------------------------------------------------------------------------
    def wait_ready(self, timeout_s: float) -> None:
        """Wait until every live node has announced itself (Ready)."""
        live = self.supervisor
        try:
            self.pump(
                lambda: all(self.is_ready(n) for n in live.live),
                "the nodes to come up (Ready)",
                0.0 if self.clock == "lockstep" else None,
                timeout_s,
            )
        except RunError as exc:
            missing = [n for n in live.live if not self.is_ready(n)]
            if not missing or not str(exc).startswith("timed out"):
                raise
            raise RunError(
                f"{', '.join(missing)} did not announce itself (Ready) within {timeout_s:g} s{self._hint()}"
            ) from None

    def run_lockstep(
        self,
        max_ticks: int,
        done: Callable[[int, float, bool], bool],
        played: Callable[[int, int, float], Sequence[can.Message]] | None = None,
    ) -> None:
        """Tick phase by phase until ``done(tick, t, any node said Done)``; ``played(tick, phase, t)`` gives
        the
        frames of played nodes for that phase. Ends with ``final_time_s`` set; RunError after ``max_ticks``
        unless the requester was killed (nobody is left to say the sequence is over: it ends at max_ms)."""
        report_every = 100
        for k in range(max_ticks + 1):
            t = k * self.period
            any_done = self.run_tick(k, t, played)
            if k % report_every == 0:
                self.progress(f"t = {t * 1e3:6.0f} ms")
            if done(k, t, any_done):
                self.final_time_s = t
                return
        if "VEH" in self.supervisor.killed:
            self.final_time_s = max_ticks * self.period
            return
        raise RunError(f"VEH did not finish within {max_ticks} ticks")

    def run_tick(
        self,
        k: int,
        t: float,
        played: Callable[[int, int, float], Sequence[can.Message]] | None = None,
    ) -> bool:
        """One lockstep tick, phase by phase (its frames logged in the fixed order); True if a node said
        Done."""
        self._begin_tick(k)
        if self.chained:
            done = self._chained_tick(k, t, played)
            if done is not None:
                return done
        any_done = False
        for phase, phase_nodes in ((0, ("GBX", "VEH")), (1, ("TCU",))):
            nodes = tuple(n for n in phase_nodes if n in self.supervisor.live)
            if nodes:
                self.send("SIM_Tick", {"SimTime": round(t * 1e6), "TickCounter": k, "Phase": phase}, t)
            if played is not None:
                self.inject(played(k, phase, t), t)
            self.pump(
                functools.partial(self._acked, k, nodes),
                f"{'/'.join(nodes)} to finish tick {k} phase {phase}",
                t,
                self.node_timeout,
            )
            self.log.end_phase()
            any_done = any_done or any(self.is_done(n) for n in nodes if n in self.supervisor.live)
        self.final_time_s = t
        return any_done

    def _chained_tick(
        self, k: int, t: float, played: Callable[[int, int, float], Sequence[can.Message]] | None
    ) -> bool | None:
        """One chained tick (the nodes of phase 1 run on the acks of phase 0, see ``chained``): the tick and
        the played frames of phase 0 as one batch, then every node's ack; True if a node said Done. None if a
        node of phase 0 died in it (the chain waits for its ack): the tick then ends phase by phase, and so
        do the ticks after it."""
        tick = frame(
            self.codec,
            "SIM_Tick",
            self.codec.encode("SIM_Tick", {"SimTime": round(t * 1e6), "TickCounter": k, "Phase": 0}),
            timestamp=t,
        )
        msgs = [tick, *(played(k, 0, t) if played is not None else ())]
        try:
            self.bus.send_batch(msgs)  # type: ignore[attr-defined]
        except can.CanError as exc:
            raise RunError(f"cannot send SIM_Tick: {exc}") from None
        self.log.write_now(tick)
        for msg in msgs[1:]:
            self.log.record(msg, t, injected=True)
        nodes = tuple(n for n in NODE_ORDER if n in self.supervisor.live)
        alive = len(self.supervisor.live)
        self.pump(
            lambda: self._acked(k, nodes) or len(self.supervisor.live) < alive,
            f"{'/'.join(nodes)} to finish tick {k}",
            t,
            self.node_timeout,
        )
        if not self._acked(k, nodes):  # a node died: phase 1 is sent its tick, as every tick from now
            self.chained = False
            self.pump(
                functools.partial(self._acked, k, ("GBX", "VEH")), f"tick {k} phase 0", t, self.node_timeout
            )
            self.log.end_phase()
            return None if "TCU" not in self.supervisor.live else self._phase_one(k, t)
        self.log.end_phase()
        if played is not None:  # what a played node sends in phase 1 reaches everyone before the next tick
            self.inject(played(k, 1, t), t)
            self.log.end_phase()
        self.final_time_s = t
        return any(self.is_done(n) for n in nodes if n in self.supervisor.live)

    def _phase_one(self, k: int, t: float) -> bool:
        self.send("SIM_Tick", {"SimTime": round(t * 1e6), "TickCounter": k, "Phase": 1}, t)
        self.pump(
            functools.partial(self._acked, k, ("TCU",)),
            f"TCU to finish tick {k} phase 1",
            t,
            self.node_timeout,
        )
        self.log.end_phase()
        self.final_time_s = t
        return any(self.is_done(n) for n in NODE_ORDER if n in self.supervisor.live)

    def _acked(self, tick: int, nodes: tuple[str, ...]) -> bool:
        """Every one of ``nodes`` still live has acknowledged ``tick``."""
        return all(self.has_acked(n, tick) for n in nodes if n in self.supervisor.live)

    # -- the nodes' acks --------------------------------------------------------------------------------
    def ack(self, node: str) -> Ack:
        """``node``'s latest ack (:data:`NO_ACK` before the first)."""
        return self.acks.get(node, NO_ACK)

    def has_acked(self, node: str, tick: int) -> bool:
        """``node`` has acknowledged ``tick`` (the counter as the DBC carries it; a Ready announce is
        none)."""
        ack = self.ack(node)
        return ack.tick == tick and not ack.ready

    def is_ready(self, node: str) -> bool:
        """``node`` has announced itself (Ready)."""
        return self.ack(node).ready

    def is_done(self, node: str) -> bool:
        """``node``'s latest ack says it has nothing more to do."""
        return self.ack(node).done

    def await_done(self, node: str) -> None:
        """From now on :meth:`is_done` waits for a Done ``node`` sends next (real time: a node's earlier
        acks, its Ready announce among them, say nothing of its sequence)."""
        self.acks[node] = Ack(0, False, False)

    def is_ack(self, arbitration_id: int) -> bool:
        """A frame on ``arbitration_id`` is one of the live nodes' acks (the clock protocol's own)."""
        return arbitration_id in self._ack_ids

    def start_realtime(self) -> None:
        """Real time: SIM_Control Start (the nodes waiting for it start their clocks)."""
        self.send("SIM_Control", {"Command": CONTROL_START}, None)
        self.start_wall = time.time()
        if self.gaps is not None:
            self.gaps.start_wall = self.start_wall
