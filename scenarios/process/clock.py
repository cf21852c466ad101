"""Running one node on a bus: the lockstep clock (SIM_Tick, the protocol of :mod:`dbc.lockstep`) and the
real-time clock (absolute deadlines). The same node object runs in all three wirings; only this module (or
the batch loop) knows about clocks. Real time: each node paces itself with absolute ``perf_counter``
deadlines, measures its lateness at every tick and counts overruns (ticks started more than one period late).
"""

from __future__ import annotations

import math
import signal
import threading
import time
from collections.abc import Callable
from typing import Any

import can

from dctsim.dbc.codec import Codec, Decoded
from dctsim.dbc.lockstep import (
    CONTROL_RESET,
    CONTROL_START,
    CONTROL_STOP,
    PHASE_INPUTS,
    TICK_COUNTER_MODULO,
    Node,
)
from dctsim.ground.errors import NodeError, UsageError
from dctsim.scenarios.process.clockstats import ClockStats
from dctsim.scenarios.process.frames import accept_frame, frame, low_timer_slack
from dctsim.scenarios.process.garbage import collect_due, collector_off

#: real time: the last part of each period is waited by polling the bus instead of sleeping in it, s
SPIN_S = 150e-6
#: real time: the vehicle, an input node like the plant, runs this fraction of the control task's offset after
#: the tick — its frames still reach the control task first, but no longer reach the bus at the instant the
#: plant's tick starts (on two cores that burst made the plant's ticks late, docs/benchmarks.md)
VEHICLE_OFFSET_FRACTION = 0.5
#: real time: a message the node receives that has not come for this long (s) is reported as a silent peer
PEER_SILENCE_S = 5.0


class NodeRunner:
    """Runs ``node`` on ``bus`` with the lockstep or the real-time clock."""

    def __init__(
        self,
        node: Node,
        bus: can.BusABC,
        codec: Codec,
        *,
        period_s: float = 1e-3,
        idle_timeout_s: float = 60.0,
        stop_event: threading.Event | None = None,
        duration_s: float | None = None,
        end_when_done: bool = False,
        each_tick: Callable[[], None] | None = None,
        warn: Callable[[str], None] | None = None,
        control: Any = None,
        chain_after: tuple[str, ...] = (),
        reset: Callable[[], Node] | None = None,
    ):
        self.node = node
        #: lockstep, a node a rig keeps: SIM_Control Reset builds the node afresh with this (else ignored)
        self.reset = reset
        #: a rig's control pipes (:class:`~scenarios.process.control.NodeControl`): faults in, snapshots out
        self.control = control
        #: stop at this node time (s); real time: also stop once the node is done (a requester's sequence)
        self.duration = duration_s
        self.end_when_done = end_when_done
        self.each_tick = each_tick  # called after every tick (the plant's trace streamed out)
        self.warn = warn or (lambda text: None)
        #: why the node stopped by itself (None: Stop, a signal, or an error)
        self.ended: str | None = None
        self._heard: dict[str, float] = {}  # real time: wall time each received message was last accepted
        self._silent: set[str] = set()
        self.bus = bus
        self.codec = codec
        self.period = period_s
        self.idle_timeout = idle_timeout_s
        self.stop = stop_event or threading.Event()
        self.tick_id = codec.frame_id("SIM_Tick")
        self.control_id = codec.frame_id("SIM_Control")
        self.ack_name = f"{node.name}_TickAck"
        self.now = 0.0  # simulated time of the latest tick seen (lockstep) / since start (real time)
        self.wanted: set[int] = set()
        self.stats: ClockStats | None = None
        self.rejected: dict[str, dict[str, int]] = {}  # shared by the stats of whichever clock runs
        self._last_tick: int | None = None  # lockstep: the TickCounter of the last tick this node ran
        self._out: list[can.Message] = []  # frames of this tick not yet sent
        self._batches = bool(getattr(bus, "batches", False))
        #: lockstep, a later-phase node: runs tick k once these nodes have acked it (see run_lockstep)
        self.chain_after = tuple(chain_after)
        self._chain_ids = {codec.frame_id(f"{n}_TickAck"): n for n in self.chain_after}
        self._chained: tuple[int, float, set[str]] | None = None  # (tick, its time, acks still awaited)
        self._listen()

    def _listen(self) -> None:
        """Receive what the node takes, the clock's frames and the acks it is chained after (bus filters)."""
        codec = self.codec
        wanted = {codec.frame_id(n) for n in self.node.receives} | {self.tick_id, self.control_id}
        self.wanted = wanted | set(self._chain_ids)
        self.bus.set_filters(
            [{"can_id": i, "can_mask": 0x7FF, "extended": False} for i in sorted(self.wanted)]
        )

    def _start_over(self) -> None:
        """SIM_Control Reset: the node built afresh (:attr:`reset`), the clock before its first tick again."""
        assert self.reset is not None
        self.node = self.reset()
        if self.control is not None:
            self.control.node = self.node
        self._listen()
        self._last_tick, self._chained, self.now, self.ended = None, None, 0.0, None
        self._heard, self._silent = {}, set()

    # -- helpers ----------------------------------------------------------------------------------
    def _send(self, name: str, data: bytes) -> None:
        """Queue a frame; :meth:`_flush` puts the queue on the bus (one batch where the bus takes batches)."""
        self._out.append(frame(self.codec, name, data))
        if name != self.ack_name and self.stats is not None:
            self.stats.sent[name] = self.stats.sent.get(name, 0) + 1

    def _flush(self) -> None:
        msgs, self._out = self._out, []
        try:
            if self._batches and len(msgs) > 1:
                self.bus.send_batch(msgs)  # type: ignore[attr-defined]
            else:
                for msg in msgs:
                    self.bus.send(msg)
        except can.CanError as exc:
            names = ", ".join(sorted({self.codec.name_of(m.arbitration_id) or "?" for m in msgs}))
            raise NodeError(f"{self.node.name}: cannot send {names}: {exc}") from None

    def _ack(self, tick: int, ready: bool = False) -> None:
        """Queue the node's ack of ``tick`` (or its Ready announce) and send what is queued."""
        self._send(
            self.ack_name,
            self.codec.encode(
                self.ack_name,
                {"TickCounter": tick % TICK_COUNTER_MODULO, "Ready": int(ready), "Done": int(self.node.done)},
            ),
        )
        self._flush()

    def _recv(self, timeout: float):
        try:
            return self.bus.recv(timeout)
        except can.CanError as exc:
            raise NodeError(f"{self.node.name}: bus lost: {exc}") from None

    def _accept(self, msg: can.Message) -> Decoded | None:
        return accept_frame(self.codec, msg, self.rejected)

    def _deliver(self, msg: can.Message, t: float) -> None:
        """A frame for the node: refused ones are counted and never arrive (the COM layer sees a gap)."""
        if msg.arbitration_id not in self.wanted:
            return
        decoded = self._accept(msg)
        if decoded is not None and decoded.name in self.node.receives:
            self._heard[decoded.name] = time.monotonic()
            self.node.on_frame(decoded, t)

    def _step(self) -> None:
        """Step the node to ``now`` and send its frames (a rig's faults taken first, its snapshot after)."""
        if self.control is not None:
            self.control.before_step()
        for name, data in self.node.step(self.now):
            self._send(name, data)
        if self.control is not None:
            self.control.after_step()

    def _after_tick(self, ticks: int, realtime: bool) -> None:
        """Once a tick has run: the trace's new rows, the end conditions, a peer that fell silent."""
        per_second = max(1, round(1.0 / self.period))
        if self.each_tick is not None:
            self.each_tick()
        if self.duration is not None and self.now + 0.5 * self.period >= self.duration:
            self.ended = f"its --duration of {self.duration:g} s is over"
        elif realtime and self.end_when_done and self.node.done:
            self.ended = "it has nothing left to do"
        if self.ended is not None:
            self.stop.set()
        if realtime and ticks % per_second == 0:
            self._check_silence()

    def _check_silence(self) -> None:
        """Say once when a cyclic message it receives has not come for PEER_SILENCE_S, and when it is back."""
        now = time.monotonic()
        for name in (n for n in self.node.receives if self.codec.cycle_time_s(n) is not None):  # no event
            last = self._heard.setdefault(name, now)
            if now - last >= PEER_SILENCE_S and name not in self._silent:
                self._silent.add(name)
                self.warn(f"no {name} for {now - last:.0f} s: is its sender on the bus?")
            elif now - last < PEER_SILENCE_S and name in self._silent:
                self._silent.discard(name)
                self.warn(f"{name} is back")

    def _control(self, msg: can.Message) -> int | None:
        """The command of a SIM_Control frame, or None if the frame is refused (an error frame on its ID, a
        remote or short one: never taken as Stop)."""
        decoded = self._accept(msg)
        return int(decoded.signals["Command"]) if decoded is not None else None

    def _tick(self, msg: can.Message) -> int | None:
        """Take a SIM_Tick: its time becomes the node's time (frames of the phase are stamped with it), and
        the TickCounter is returned if this node must run the tick now. None for another phase's tick (its
        time taken only if it is this tick's or the next's), a refused frame, or a tick out of sequence
        (counted as ``sequence``: a forged one's time never becomes the node's)."""
        decoded = self._accept(msg)
        if decoded is None:
            return None
        counter = int(decoded.signals["TickCounter"])
        phase = int(decoded.signals["Phase"])
        if phase != self.node.phase:
            if not (self._next(counter) or counter == self._last_tick):  # neither this tick nor the next:
                self._out_of_sequence()  # its time is no time of this run's
                return None
            self.now = decoded.signals["SimTime"] * 1e-6
            if self.chain_after and self._next(counter) and phase == PHASE_INPUTS:
                self._chained = (counter, self.now, set(self.chain_after))  # runs once they have acked it
            return None
        if not self._next(counter):
            self._out_of_sequence()
            return None
        self._last_tick = counter
        self._chained = None
        self.now = decoded.signals["SimTime"] * 1e-6
        return counter

    def _out_of_sequence(self) -> None:
        """A SIM_Tick refused as out of sequence: counted (``rejected["SIM_Tick"]["sequence"]``)."""
        reasons = self.rejected.setdefault("SIM_Tick", {})
        reasons["sequence"] = reasons.get("sequence", 0) + 1

    def _next(self, counter: int) -> bool:
        """``counter`` is the tick after the one this node ran last."""
        return self._last_tick is None or (counter - self._last_tick) % TICK_COUNTER_MODULO == 1

    def _chain_ack(self, msg: can.Message) -> int | None:
        """Chained lockstep (a later-phase node on dctsim's bus): an earlier-phase node's ack. The tick to run
        once every awaited node has acked it (their frames came before their acks: all are here)."""
        decoded = self._accept(msg)
        if decoded is None or self._chained is None or decoded.signals["Ready"]:
            return None
        counter, at, awaited = self._chained
        if int(decoded.signals["TickCounter"]) != counter % TICK_COUNTER_MODULO:
            return None
        awaited.discard(self._chain_ids[msg.arbitration_id])
        if awaited:
            return None
        self._chained = None
        self._last_tick = counter
        self.now = at
        return counter

    def _wait(self, predicate, what: str, announce: bool) -> None:
        """Receive (delivering frames) until ``predicate(msg)``; announce Ready every 0.2 s meanwhile."""
        deadline = time.monotonic() + self.idle_timeout
        next_announce = 0.0
        while not self.stop.is_set():
            if announce and time.monotonic() >= next_announce:
                self._ack(0, ready=True)
                next_announce = time.monotonic() + 0.2
            msg = self._recv(0.05)
            if msg is None:
                if time.monotonic() > deadline:
                    raise NodeError(f"{self.node.name}: no {what} within {self.idle_timeout:.0f} s")
                continue
            if predicate(msg):
                return
            command = self._control(msg) if msg.arbitration_id == self.control_id else None
            if command == CONTROL_STOP:
                self.stop.set()
                return
            if command == CONTROL_RESET and self.reset is not None:  # a rig that closed before its first tick
                self._start_over()
                next_announce = 0.0  # ready again: say so at once
            if msg.arbitration_id != self.tick_id:
                self._deliver(msg, self.now)

    # -- lockstep -----------------------------------------------------------------------------------
    def run_lockstep(self) -> ClockStats:
        stats = self.stats = ClockStats("lockstep", rejected=self.rejected)
        wake_on = getattr(self.bus, "set_wake_ids", None)
        if wake_on is not None:  # the lockstep hub: woken by what this node waits on, the rest comes with it
            wake_on([self.control_id, self.tick_id, *self._chain_ids])
        first = []

        def is_tick(msg):
            if msg.arbitration_id == self.tick_id:
                first.append(msg)
                return True
            return False

        self._wait(is_tick, "SIM_Tick", announce=True)
        pending = first[:1]
        last_seen = time.monotonic()
        while not self.stop.is_set():
            msg = pending.pop() if pending else self._recv(0.1)
            if msg is None:
                if time.monotonic() - last_seen > self.idle_timeout:
                    raise NodeError(f"{self.node.name}: time master silent for {self.idle_timeout:.0f} s")
                continue
            last_seen = time.monotonic()
            if msg.arbitration_id == self.tick_id or msg.arbitration_id in self._chain_ids:
                counter = self._tick(msg) if msg.arbitration_id == self.tick_id else self._chain_ack(msg)
                if counter is not None:
                    self._step()
                    stats.ticks += 1
                    self._ack(counter)
                    self._after_tick(stats.ticks, realtime=False)
            elif msg.arbitration_id == self.control_id:
                command = self._control(msg)
                if command == CONTROL_STOP:
                    break
                if command == CONTROL_RESET and self.reset is not None:
                    self._start_over()
                    first.clear()
                    self._wait(is_tick, "SIM_Tick", announce=True)
                    pending = first[:1]
            else:
                self._deliver(msg, self.now)
        return stats

    # -- real time ------------------------------------------------------------------------------------
    def run_realtime(self, wait_start: bool = False, phase_offset_s: float = 0.5e-3) -> ClockStats:
        """Tick every period against absolute deadlines. Nodes of phase 1 (control) run ``phase_offset_s``
        after the tick, as production schedulers offset a task from the sampling task: the inputs of the
        same tick have arrived by then, so real time follows the lockstep order whenever the bus is faster
        than the offset. The vehicle runs half way between (:data:`VEHICLE_OFFSET_FRACTION`)."""
        low_timer_slack()
        stats = self.stats = ClockStats("realtime", rejected=self.rejected)
        if wait_start:
            self._wait(
                lambda m: m.arbitration_id == self.control_id and self._control(m) == CONTROL_START,
                "SIM_Control Start",
                announce=True,
            )
        else:
            self._ack(0, ready=True)
        t0 = time.perf_counter() + self.node.phase * phase_offset_s
        if self.node.name == "VEH" and self.node.phase == PHASE_INPUTS:
            t0 += VEHICLE_OFFSET_FRACTION * phase_offset_s
        stats.start_wall_s = time.time() + (t0 - time.perf_counter())
        with collector_off():  # collected after each tick's work instead, not in the wait for a deadline
            self._ticks_realtime(stats, t0)
        return stats

    def _ticks_realtime(self, stats: ClockStats, t0: float) -> None:
        k = 0
        done_sent_at = -math.inf
        while not self.stop.is_set():
            deadline = t0 + k * self.period
            while True:  # receive until this tick's deadline
                remaining = deadline - time.perf_counter()
                # sleep in the receive until SPIN_S before the deadline, then poll: a sleep overshoots by
                # the scheduler's wake-up latency (≈ 50–150 µs here), a poll by the time of one call
                msg = self._recv(remaining - SPIN_S if remaining > SPIN_S else 0.0)
                if msg is None:
                    if remaining <= 0:
                        break
                    continue
                if msg.arbitration_id == self.control_id:
                    if self._control(msg) == CONTROL_STOP:
                        self.stop.set()
                        break
                    continue
                self._deliver(msg, time.perf_counter() - t0)
                if time.perf_counter() >= deadline:
                    break
            if self.stop.is_set():
                break
            lateness = time.perf_counter() - deadline
            stats.lateness.add(lateness)
            if lateness > self.period:
                stats.overruns += 1
            self.now = k * self.period
            self._step()
            stats.ticks += 1
            if self.node.done and self.now - done_sent_at >= 0.01:  # tell the runner, at 100 Hz
                self._ack(k)
                done_sent_at = self.now
            self._flush()
            self._after_tick(stats.ticks, realtime=True)
            collect_due()
            k += 1

    def run(self, clock: str, wait_start: bool = False, phase_offset_s: float = 0.5e-3) -> ClockStats:
        if clock == "lockstep":
            return self.run_lockstep()
        if clock == "realtime":
            return self.run_realtime(wait_start, phase_offset_s)
        raise UsageError(f"--clock {clock!r}: a node runs lockstep or realtime")


def stop_on_signals(stop: threading.Event) -> None:
    """SIGINT/SIGTERM set ``stop``: the node finishes its tick, writes its summary and exits."""
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
