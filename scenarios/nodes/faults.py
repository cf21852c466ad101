"""Fault injection on the sending side of a node: a node wrapped so that its frames are dropped, delayed,
corrupted, re-encoded with a frozen or skipping counter, a stuck or out-of-range signal — or the node killed,
or (the whole gearbox) a rail seized.

Faults act where a real one would: on the sender's frames before they reach the bus (a node's own
stack sending bad data, a harness dropping or delaying frames). Re-encoded frames (stuck, out_of_range,
frozen or skipped counters) carry a *valid* CRC, as a sender with that fault would compute one. ``kill``
ends the node's process with SIGKILL (in batch: the node falls silent) at ``from_ms``. The fault tables
of a scenario file are described in :mod:`scenarios.format.scenario`.
"""

from __future__ import annotations

import os
import signal as _signal
from collections.abc import Sequence
from typing import Any

from dctsim.dbc import Codec, Decoded
from dctsim.dbc.lockstep import Node
from dctsim.scenarios.format.spec import Fault


class FaultyNode:
    """A node with faults on what it sends (and, once killed, on everything): same interface as the node."""

    def __init__(self, node: Node, faults: list[Fault], codec: Codec, self_kill: bool = False):
        self.node = node
        self.faults = list(faults)
        self.codec = codec
        self.self_kill = self_kill  # in a node process: a kill fault is a real SIGKILL of this process
        self.killed_s: float | None = None
        self.injected: dict[str, int] = {}
        self._delayed: list[tuple[float, str, bytes]] = []
        self._held: dict[tuple[int, str], float] = {}  # stuck: (fault index, signal) → value
        self._frozen: dict[int, int] = {}  # freeze_counter: fault index → counter
        self._offset: dict[int, int] = {}  # skip_counter: fault index → counter offset so far
        self._seized: dict[int, bool] = {}  # seize: fault index → whether it holds the rail now

    @property
    def name(self) -> str:
        return self.node.name

    @property
    def phase(self) -> int:
        return self.node.phase

    @property
    def receives(self) -> Sequence[str]:
        return self.node.receives

    @property
    def done(self) -> bool:
        return self.node.done and self.killed_s is None

    def __getattr__(self, attr: str) -> Any:
        """Anything else is the wrapped node's (its plant, its TCU, its records …)."""
        if attr == "node":  # not set yet (unpickling): no recursion
            raise AttributeError(attr)
        return getattr(self.node, attr)

    def warm_up(self) -> None:
        self.node.warm_up()

    def on_frame(self, frame: Decoded, t: float) -> None:
        if self.killed_s is None:
            self.node.on_frame(frame, t)

    def _count(self, kind: str) -> None:
        self.injected[kind] = self.injected.get(kind, 0) + 1

    def _counter(self, name: str, data: bytes) -> int:
        counter = self.codec.decode_message(name, data).counter
        assert counter is not None  # counter faults are only allowed on E2E-protected messages
        return counter

    def _reencode(
        self,
        name: str,
        data: bytes,
        changes: dict[str, Any],
        counter: int | None = None,
        unchecked: bool = False,
    ) -> bytes:
        decoded = self.codec.decode_message(name, data)
        signals = {k: v for k, v in decoded.signals.items() if k not in ("CRC", "AliveCounter")}
        signals.update(changes)
        counter = decoded.counter if counter is None else counter
        return self.codec.encode(
            name, signals, counter if self.codec.is_protected(name) else None, unchecked=unchecked
        )

    def step_with(self, t: float, frames: list[tuple[str, bytes]]) -> list[tuple[str, bytes]]:
        """``frames`` through the faults, for a node whose frames are given to it (a rig's test)."""
        self.node.frames = frames  # type: ignore[attr-defined]
        return self.step(t)

    def step(self, t: float) -> list[tuple[str, bytes]]:
        if self.killed_s is None and any(f.kind == "kill" and f.active(t) for f in self.faults):
            self.killed_s = t
            if self.self_kill:
                os.kill(os.getpid(), _signal.SIGKILL)
        if self.killed_s is not None:
            return []
        self._seize(t)
        out = []
        for name, data in self.node.step(t):
            keep = True
            for i, f in enumerate(self.faults):
                if f.kind in ("kill", "seize") or f.message != name or not f.active(t):
                    continue
                if f.kind == "drop":
                    keep = False
                elif f.kind == "delay":
                    self._delayed.append((t + f.delay_s, name, data))
                    keep = False
                elif f.kind == "corrupt":
                    buf = bytearray(data)
                    buf[f.byte] ^= 0xFF
                    data = bytes(buf)
                elif f.kind == "freeze_counter":
                    frozen = self._frozen.setdefault(i, self._counter(name, data))
                    data = self._reencode(name, data, {}, counter=frozen)
                elif f.kind == "skip_counter":
                    self._offset[i] = self._offset.get(i, 0) + f.skip
                    data = self._reencode(name, data, {}, counter=self._counter(name, data) + self._offset[i])
                elif f.kind == "stuck":
                    assert f.signal is not None  # the scenario format requires it
                    key = (i, f.signal)
                    if key not in self._held:
                        self._held[key] = self.codec.decode_message(name, data).signals[f.signal]
                    data = self._reencode(name, data, {f.signal: self._held[key]})
                elif f.kind == "out_of_range":
                    assert f.signal is not None
                    data = self._reencode(name, data, {f.signal: f.value}, unchecked=True)
                self._count(f.kind)
            if keep:
                out.append((name, data))
        due = [d for d in self._delayed if d[0] <= t + 1e-9]
        if due:
            self._delayed = [d for d in self._delayed if d[0] > t + 1e-9]
            out += [(name, data) for _, name, data in due]
        return out

    def _seize(self, t: float) -> None:
        """A seized rail (the whole gearbox): its fork held while the fault is active, freed after."""
        for i, f in enumerate(self.faults):
            if f.kind != "seize":
                continue
            active = f.active(t)
            if active != self._seized.get(i, False):
                self._seized[i] = active
                self.node.seize(f.rail, active)  # type: ignore[attr-defined]
                if active:
                    self._count("seize")

    def summary(self) -> dict[str, Any]:
        out = dict(self.node.summary())
        out["faults_injected"] = dict(self.injected)
        out["killed_s"] = self.killed_s
        return out


def wrap(node: Node, faults: tuple[Fault, ...], codec: Codec, self_kill: bool = False) -> Node:
    """``node`` with the faults that live in it, or the node itself if there are none."""
    mine = [f for f in faults if f.target(codec) == node.name]
    return FaultyNode(node, mine, codec, self_kill) if mine else node
