"""Fault injection on the sending side of a node, and the checks a fault scenario makes of the reaction.

In a scenario file::

    [[fault]]
    kind = "drop"                   # drop, delay, corrupt, freeze_counter, skip_counter, stuck, out_of_range, kill
    message = "GBX_SleevePosition"  # the frames it acts on (kill: node = "TCU" instead)
    from_ms = 60                    # active in [from_ms, to_ms) of the sender's clock
    to_ms = 200                     # default: to the end
    delay_ms = 5                    # delay: how long each frame is held back
    byte = 2                        # corrupt: which payload byte is inverted (default 2)
    signal = "SleevePosition"       # stuck / out_of_range: which signal
    value = 25.0                    # out_of_range: the value sent (may lie outside the DBC range)
    skip = 3                        # skip_counter: extra counter steps per frame (default 3)

    [expect]                        # checked after the run; the run's exit status says whether they held
    fault_code = "SleeveSignalTimeout"   # the TCU logs this fault (DBC choice of TCU_SyncStatus.FaultCode)
    detected_within_ms = 10              # … at most this long after from_ms
    final_state = "SafeState"            # TCU state at the end (DBC choice of SyncState)
    vented_within_ms = 40                # the plant vents (both cylinders < 10 % supply) within this long
    engaged = false                      # whether the first engagement completed

Faults act where a real one would: on the sender's frames before they reach the bus (a node's own
stack sending bad data, a harness dropping or delaying frames). Re-encoded frames (stuck, out_of_range,
frozen or skipped counters) carry a *valid* CRC, as a sender with that fault would compute one. ``kill``
ends the node's process with SIGKILL (in batch: the node falls silent) at ``from_ms``.
"""

from __future__ import annotations

import math
import os
import signal as _signal
from dataclasses import dataclass

from dbc import Codec, Decoded

KINDS = ("drop", "delay", "corrupt", "freeze_counter", "skip_counter", "stuck", "out_of_range", "kill")


@dataclass(frozen=True)
class Fault:
    kind: str
    message: str | None = None
    node: str | None = None
    from_s: float = 0.0
    to_s: float = math.inf
    delay_s: float = 0.0
    byte: int = 2
    signal: str | None = None
    value: float | None = None
    skip: int = 3

    def active(self, t: float) -> bool:
        return self.from_s - 1e-9 <= t < self.to_s - 1e-9

    def target(self, codec: Codec) -> str:
        """The node the fault lives in: the killed one, or the sender of the message."""
        return self.node if self.kind == "kill" else codec.sender(self.message)


@dataclass(frozen=True)
class Expect:
    fault_code: str | None = None
    detected_within_ms: float | None = None
    final_state: str | None = None
    vented_within_ms: float | None = None
    engaged: bool | None = None


class FaultyNode:
    """A node with faults on what it sends (and, once killed, on everything): same interface as the node."""

    def __init__(self, node, faults: list[Fault], codec: Codec, self_kill: bool = False):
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

    name = property(lambda self: self.node.name)
    phase = property(lambda self: self.node.phase)
    receives = property(lambda self: self.node.receives)
    done = property(lambda self: self.node.done and self.killed_s is None)
    period = property(lambda self: self.node.period)
    plant = property(lambda self: getattr(self.node, "plant", None))

    def warm_up(self) -> None:
        if hasattr(self.node, "warm_up"):
            self.node.warm_up()

    def on_frame(self, frame: Decoded, t: float) -> None:
        if self.killed_s is None:
            self.node.on_frame(frame, t)

    def _count(self, kind: str) -> None:
        self.injected[kind] = self.injected.get(kind, 0) + 1

    def _reencode(self, name: str, data: bytes, changes: dict, counter: int | None = None,
                  unchecked: bool = False) -> bytes:
        decoded = self.codec.decode(self.codec.frame_id(name), data)
        signals = {k: v for k, v in decoded.signals.items() if k not in ("CRC", "AliveCounter")}
        signals.update(changes)
        counter = decoded.counter if counter is None else counter
        return self.codec.encode(name, signals, counter if self.codec.is_protected(name) else None,
                                 unchecked=unchecked)

    def step(self, t: float) -> list[tuple[str, bytes]]:
        if self.killed_s is None and any(f.kind == "kill" and f.active(t) for f in self.faults):
            self.killed_s = t
            if self.self_kill:
                os.kill(os.getpid(), _signal.SIGKILL)
        if self.killed_s is not None:
            return []
        out = []
        for name, data in self.node.step(t):
            keep = True
            for i, f in enumerate(self.faults):
                if f.kind == "kill" or f.message != name or not f.active(t):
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
                    frozen = self._frozen.setdefault(i, self.codec.decode(self.codec.frame_id(name), data).counter)
                    data = self._reencode(name, data, {}, counter=frozen)
                elif f.kind == "skip_counter":
                    self._offset[i] = self._offset.get(i, 0) + f.skip
                    original = self.codec.decode(self.codec.frame_id(name), data).counter
                    data = self._reencode(name, data, {}, counter=original + self._offset[i])
                elif f.kind == "stuck":
                    key = (i, f.signal)
                    if key not in self._held:
                        self._held[key] = self.codec.decode(self.codec.frame_id(name), data).signals[f.signal]
                    data = self._reencode(name, data, {f.signal: self._held[key]})
                elif f.kind == "out_of_range":
                    data = self._reencode(name, data, {f.signal: f.value}, unchecked=True)
                self._count(f.kind)
            if keep:
                out.append((name, data))
        due = [d for d in self._delayed if d[0] <= t + 1e-9]
        if due:
            self._delayed = [d for d in self._delayed if d[0] > t + 1e-9]
            out += [(name, data) for _, name, data in due]
        return out

    def summary(self) -> dict:
        out = self.node.summary()
        out["faults_injected"] = dict(self.injected)
        out["killed_s"] = self.killed_s
        return out


def wrap(node, faults: tuple[Fault, ...], codec: Codec, self_kill: bool = False):
    """``node`` with the faults that live in it, or the node itself if there are none."""
    mine = [f for f in faults if f.target(codec) == node.name]
    return FaultyNode(node, mine, codec, self_kill) if mine else node


# -- checks ---------------------------------------------------------------------------------------------
@dataclass
class Check:
    what: str
    ok: bool
    detail: str = ""

    def to_json(self) -> dict:
        return {"check": self.what, "ok": self.ok, "detail": self.detail}


def _label_to_name(codec: Codec, message: str, signal: str, label: str, enum) -> str:
    return enum(codec.choice_value(message, signal, label)).name


def check(expect: Expect | None, faults: tuple[Fault, ...], summaries: dict, codec: Codec,
          clock_offsets: dict | None = None) -> list[Check]:
    """The expectations of a fault scenario against the node summaries (GBX, TCU, VEH; a killed node has none).
    Times are mapped onto one clock by ``clock_offsets`` (node → its start minus the reference node's, s)."""
    from ecu.states import FaultCode, SyncState

    if expect is None:
        return []
    offsets = clock_offsets or {}
    start = min((f.from_s + offsets.get(f.target(codec), 0.0) for f in faults), default=0.0)
    tcu, gbx, veh = summaries.get("TCU"), summaries.get("GBX"), summaries.get("VEH")
    checks = []
    if expect.fault_code is not None:
        name = _label_to_name(codec, "TCU_SyncStatus", "FaultCode", expect.fault_code, FaultCode)
        hits = [e["t"] for e in (tcu or {}).get("fault_log", []) if e["fault"] == name and e["t"] >= start - 1e-9]
        if not hits:
            seen = sorted({e["fault"] for e in (tcu or {}).get("fault_log", [])})
            checks.append(Check(f"TCU reports {expect.fault_code}", False,
                                f"not logged after {start * 1e3:.1f} ms (logged: {', '.join(seen) or 'none'})"))
        else:
            took = (hits[0] - start) * 1e3
            checks.append(Check(f"TCU reports {expect.fault_code}", True, f"at {hits[0] * 1e3:.1f} ms, "
                                f"{took:.1f} ms after the fault"))
            if expect.detected_within_ms is not None:
                checks.append(Check(f"detected within {expect.detected_within_ms:g} ms",
                                    took <= expect.detected_within_ms + 1e-6, f"{took:.1f} ms"))
    if expect.final_state is not None:
        want = _label_to_name(codec, "TCU_SyncStatus", "SyncState", expect.final_state, SyncState)
        got = (tcu or {}).get("sync_state")
        checks.append(Check(f"TCU ends in {expect.final_state}", got == want, f"ends in {got}"))
    if expect.vented_within_ms is not None:
        vents = [v for v in (gbx or {}).get("vents", []) if v.get("vented_s") is not None
                 and v["t"] + offsets.get("GBX", 0.0) >= start - 1e-9]  # a vent before the fault is not its answer
        if not vents:
            checks.append(Check(f"plant vents within {expect.vented_within_ms:g} ms", False, "did not vent"))
        else:
            took = (vents[0]["vented_s"] + offsets.get("GBX", 0.0) - start) * 1e3
            loss = (vents[0]["t"] + offsets.get("GBX", 0.0) - start) * 1e3
            checks.append(Check(f"plant vents within {expect.vented_within_ms:g} ms",
                                took <= expect.vented_within_ms + 1e-6,
                                f"command lost ({vents[0]['reason']}) after {loss:.1f} ms, both cylinders < 10 % "
                                f"supply after {took:.1f} ms"))
    if expect.engaged is not None:
        steps = (veh or {}).get("steps", [])
        outcome = next((s.get("outcome") for s in steps if s["request"] == "engage"), None)
        engaged = outcome == "engaged"
        if veh is None and gbx is not None:  # the requester was the node killed: ask the plant
            engaged = any(e.get("engaged") is not None for e in gbx.get("episodes", []))
        checks.append(Check("engaged" if expect.engaged else "not engaged", engaged == expect.engaged,
                            f"first engagement: {outcome or ('engaged' if engaged else 'not engaged')}"))
    return checks
