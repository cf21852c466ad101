"""``dctsim replay``: play some nodes from a recorded bus log, run the others live, compare back to back.

The frames of the log whose DBC sender is one of the driven nodes are put on the bus with their recorded
timing; the other nodes (GBX, TCU, VEH) run live as processes, configured from the recording's scenario.

- Lockstep: recorded times map onto simulated ticks (tick k holds the frames recorded in [k, k+1) ms after
  the recording's origin) and each is delivered in its sender's phase, so the replay is deterministic.
- Real time: the frames are sent from a second bus connection through python-can's ``MessageSync``
  against absolute deadlines from the log timestamps; send-time errors are measured.

The recording's origin is its ``SIM_Control`` Start frame (real-time recordings), else its first
``SIM_Tick`` (lockstep), else its first frame. Clock frames are never replayed. Counters and CRCs go out as
recorded. ``--compare`` matches every frame the live nodes send with the recorded frame of the same
message in the same slot (tick, or cycle-time slot in real time) and compares signal by signal.
"""

from __future__ import annotations

import math
import statistics
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import can

from dbc import Codec, DbcError
from dbc.bus import open_bus
from dbc.node import CLOCK_MESSAGES, low_timer_slack
from scenarios.runner import NODE_ORDER, NODE_PHASE, RunError, Runner
from scenarios.scenario import Scenario

NODES = NODE_ORDER


class ReplayError(ValueError):
    """A log, option or recording that cannot be replayed; one line naming the file, frame or option."""


@dataclass(frozen=True)
class Recorded:
    t: float  # s after the recording's origin
    arbitration_id: int
    data: bytes
    name: str
    sender: str


@dataclass
class Recording:
    path: Path
    frames: list[Recorded]  # clock frames removed, in log order
    origin: float  # log timestamp of t = 0
    clock: str  # "lockstep" or "realtime": how the recording was made (SIM_Tick present or not)
    unknown_ids: int = 0

    @property
    def duration_s(self) -> float:
        return self.frames[-1].t if self.frames else 0.0


def read_recording(path: str | Path, codec: Codec) -> Recording:
    """Read any python-can log format; a log that is missing, unknown, corrupt or empty is a ReplayError."""
    path = Path(path)
    if not path.exists():
        raise ReplayError(f"{path}: log file not found")
    clock_ids = {codec.frame_id(n): n for n in CLOCK_MESSAGES}
    tick_id, control_id = codec.frame_id("SIM_Tick"), codec.frame_id("SIM_Control")
    raw = []
    origin_start = origin_tick = None
    n = 0
    try:
        reader = can.LogReader(str(path))
    except ValueError as exc:
        raise ReplayError(f"{path}: {exc}") from None
    except Exception as exc:  # a format reader that fails on the header
        raise ReplayError(f"{path}: cannot read: {exc}") from None
    try:
        for n, msg in enumerate(reader, 1):
            if msg.is_error_frame or msg.is_remote_frame:
                continue
            data = bytes(msg.data)
            name = clock_ids.get(msg.arbitration_id)
            if name is not None:
                try:
                    signals = codec.decode(msg.arbitration_id, data).signals
                except DbcError as exc:
                    raise ReplayError(f"{path}: frame {n}: {exc}") from None
                if msg.arbitration_id == control_id and signals["Command"] == 1 and origin_start is None:
                    origin_start = msg.timestamp
                if msg.arbitration_id == tick_id and origin_tick is None:
                    origin_tick = msg.timestamp - signals["SimTime"] * 1e-6
                continue
            raw.append((n, msg.timestamp, msg.arbitration_id, data))
    except ReplayError:
        raise
    except Exception as exc:  # truncated or corrupt: the reader's own exception, whatever its type
        raise ReplayError(f"{path}: corrupt or truncated after frame {n}: {type(exc).__name__}: {exc}") from None
    finally:
        stop = getattr(reader, "stop", None)
        if stop:
            stop()
    if not raw:
        raise ReplayError(f"{path}: no frames to replay (empty, or clock frames only)")
    origin = origin_start if origin_start is not None else origin_tick if origin_tick is not None else raw[0][1]
    frames, unknown = [], 0
    for n, ts, arb, data in raw:
        name = codec.name_of(arb)
        if name is None:
            unknown += 1
            continue
        if len(data) < codec.message(name).length:
            raise ReplayError(f"{path}: frame {n} ({name}, 0x{arb:03X}): {len(data)} bytes, the DBC says "
                              f"{codec.message(name).length}")
        frames.append(Recorded(ts - origin, arb, data, name, codec.sender(name)))
    clock = "lockstep" if origin_tick is not None and origin_start is None else "realtime"
    return Recording(path, frames, origin, clock, unknown)


@dataclass(frozen=True)
class Selection:
    """Which recorded frames to play and how: window [start, start + window) s of the recording, message
    filter (names or IDs; empty = all), time scale ``speed`` (2 = twice as fast), ``loop`` passes."""

    drive: tuple[str, ...]
    start_s: float = 0.0
    window_s: float | None = None
    only: tuple[str, ...] = ()
    speed: float = 1.0
    loop: int = 1


def parse_filter(items, codec: Codec) -> set[int]:
    ids = set()
    for item in items:
        text = item.strip()
        try:
            ids.add(int(text, 0) if text[:1].isdigit() else codec.frame_id(text))
        except (ValueError, DbcError):
            raise ReplayError(f"--filter {item}: not a message name or frame ID of the DBC") from None
    return ids


def select(rec: Recording, sel: Selection, codec: Codec) -> tuple[list[Recorded], list[Recorded], float]:
    """(frames to play, recorded frames of the live nodes to compare with, end time), times mapped onto the
    replay's clock. Looping repeats the played frames; the comparison covers the first pass."""
    for name in sel.drive:
        if name not in NODES:
            raise ReplayError(f"--drive {name}: unknown node (choose from {', '.join(NODES)})")
    if sel.speed <= 0 or not math.isfinite(sel.speed):
        raise ReplayError(f"--speed {sel.speed}: must be > 0")
    if sel.loop < 1:
        raise ReplayError(f"--loop {sel.loop}: must be ≥ 1")
    if sel.start_s < 0 or (sel.window_s is not None and sel.window_s <= 0):
        raise ReplayError("--start must be ≥ 0 and --window > 0")
    only = parse_filter(sel.only, codec) if sel.only else None
    end_rec = sel.start_s + sel.window_s if sel.window_s is not None else math.inf
    inside = [f for f in rec.frames if sel.start_s - 1e-9 <= f.t < end_rec - 1e-9]
    if not inside:
        raise ReplayError(f"{rec.path}: no frames between {sel.start_s:g} s and {end_rec:g} s of the recording")

    def mapped(f: Recorded, shift: float = 0.0) -> Recorded:
        return Recorded((f.t - sel.start_s) / sel.speed + shift, f.arbitration_id, f.data, f.name, f.sender)

    span = ((min(end_rec, rec.duration_s + 1e-3) - sel.start_s) / sel.speed)
    played = [f for f in inside if f.sender in sel.drive and (only is None or f.arbitration_id in only)]
    if not played:
        raise ReplayError(f"{rec.path}: the recording has no frames from {', '.join(sel.drive)} to play "
                          f"(in the window, through the filter)")
    out = [mapped(f, span * k) for k in range(sel.loop) for f in played]
    reference = [mapped(f) for f in inside if f.sender not in sel.drive]
    return out, reference, span * sel.loop


# -- comparison --------------------------------------------------------------------------------------------
def default_tolerances(codec: Codec, names) -> dict[str, float]:
    """Per signal ("Message.Signal"): 0 for what must be equal — choices, counters, CRCs, flags, integer
    signals without a unit — and ten quanta (10 × the DBC scale) for physical signals (with a unit): above
    quantisation and float noise, well below anything a calibration change moves."""
    tol = {}
    for name in names:
        for sig in codec.message(name).signals:
            exact = bool(sig.choices) or not sig.unit or sig.name in ("CRC", "AliveCounter")
            tol[f"{name}.{sig.name}"] = 0.0 if exact else 10.0 * abs(float(sig.scale))
    return tol


def parse_tolerances(items, defaults: dict[str, float]) -> dict[str, float]:
    """``SIGNAL=VALUE`` or ``Message.Signal=VALUE`` over the defaults; a name that matches nothing is an error."""
    tol = dict(defaults)
    for item in items:
        key, sep, value = item.partition("=")
        try:
            val = float(value)
            if not sep or val < 0 or not math.isfinite(val):
                raise ValueError
        except ValueError:
            raise ReplayError(f"--tolerance {item}: expected SIGNAL=VALUE with VALUE ≥ 0") from None
        hits = [k for k in tol if k == key or k.split(".", 1)[1] == key]
        if not hits:
            raise ReplayError(f"--tolerance {item}: no signal {key!r} among the compared messages")
        for k in hits:
            tol[k] = val
    return tol


@dataclass
class SignalReport:
    signal: str
    tolerance: float
    compared: int = 0
    max_error: float = 0.0
    first_divergence_s: float | None = None
    recorded: float | None = None
    live: float | None = None

    @property
    def diverged(self) -> bool:
        return self.first_divergence_s is not None


@dataclass
class Comparison:
    signals: dict[str, SignalReport]
    missing: dict[str, int] = field(default_factory=dict)  # recorded frames the live nodes did not send
    extra: dict[str, int] = field(default_factory=dict)  # live frames with no recorded counterpart
    first_missing_s: dict[str, float] = field(default_factory=dict)
    time_shift_ms: dict[str, float] = field(default_factory=dict)  # real time: live − recorded start, per message

    @property
    def diverged(self) -> bool:
        return any(r.diverged for r in self.signals.values()) or bool(self.missing) or bool(self.extra)

    def first(self) -> SignalReport | None:
        hits = [r for r in self.signals.values() if r.diverged]
        return min(hits, key=lambda r: (r.first_divergence_s, r.signal)) if hits else None

    def to_json(self) -> dict:
        return {"diverged": self.diverged,
                "signals": {k: {"tolerance": r.tolerance, "compared": r.compared, "max_error": r.max_error,
                                "first_divergence_s": r.first_divergence_s, "recorded": r.recorded,
                                "live": r.live} for k, r in self.signals.items()},
                "missing_frames": self.missing, "extra_frames": self.extra, "first_missing_s": self.first_missing_s,
                "time_shift_ms": self.time_shift_ms}

    def table(self) -> str:
        rows = [f"{'signal':36s} {'tol':>8s} {'n':>6s} {'max err':>10s} {'first div.':>11s} {'recorded':>10s} "
                f"{'live':>10s}"]
        for key, r in sorted(self.signals.items(), key=lambda kv: (not kv[1].diverged, kv[0])):
            first = "—" if r.first_divergence_s is None else f"{r.first_divergence_s * 1e3:8.1f} ms"
            rec = "" if r.recorded is None else f"{r.recorded:10.4g}"
            live = "" if r.live is None else f"{r.live:10.4g}"
            rows.append(f"{key:36s} {r.tolerance:8.4g} {r.compared:6d} {r.max_error:10.4g} {first:>11s} {rec:>10s} "
                        f"{live:>10s}")
        for name, count in sorted(self.missing.items()):
            rows.append(f"{name}: {count} recorded frames not sent by the live node (first at "
                        f"{self.first_missing_s[name] * 1e3:.1f} ms)")
        for name, count in sorted(self.extra.items()):
            rows.append(f"{name}: {count} live frames with no recorded counterpart")
        if self.time_shift_ms:
            rows.append("live frames aligned on the recording by " + ", ".join(
                f"{name} {ms:+.3f} ms" for name, ms in sorted(self.time_shift_ms.items())))
        return "\n".join(rows)


#: real time: how many frames either way the live stream may be shifted against the recording when aligning
MAX_SHIFT_FRAMES = 20
#: E2E fields: a live node's counters start when its clock does, so in real time they are not compared
E2E_FIELDS = ("CRC", "AliveCounter")


def _pairs_lockstep(rec_frames, live_frames, period):
    """(recorded, live) pairs by (tick, occurrence in the tick); unmatched on either side as None."""
    def keyed(items):
        out, seen = {}, {}
        for t, data in items:
            tick = int(math.floor(t / period + 1e-6))
            n = seen.get(tick, 0)
            seen[tick] = n + 1
            out[(tick, n)] = (t, data)
        return out

    rec, got = keyed(rec_frames), keyed(live_frames)
    pairs = [(rec[k], got.get(k)) for k in sorted(rec)]
    pairs += [(None, got[k]) for k in sorted(got) if k not in rec]
    return pairs, 0


def _pairs_realtime(rec_frames, live_frames, close):
    """Real time: the live node's clock started when it heard Start, so its frames are matched in order with
    the recorded ones at the shift (in frames, ±MAX_SHIFT_FRAMES) where most of them agree."""
    def score(d):
        return sum(close(rec_frames[i][1], live_frames[i - d][1]) for i in range(len(rec_frames))
                   if 0 <= i - d < len(live_frames))

    best = max(range(-MAX_SHIFT_FRAMES, MAX_SHIFT_FRAMES + 1), key=lambda d: (score(d), -abs(d)))
    pairs = [(rec_frames[i], live_frames[i - best] if 0 <= i - best < len(live_frames) else None)
             for i in range(len(rec_frames))]
    used = {i - best for i in range(len(rec_frames))}
    pairs += [(None, live_frames[j]) for j in range(len(live_frames)) if j not in used]
    return pairs, best


def compare(reference: list[Recorded], live: list[tuple[float, int, bytes]], codec: Codec,
            tolerances: dict[str, float], *, lockstep: bool, end_s: float, period: float = 1e-3) -> Comparison:
    """Match the live frames (t, id, data) with the recorded frames of the same message and compare signals.

    Lockstep: by tick and occurrence within it — exact. Real time: in order, at the best-fitting shift of
    whole frames (reported in ms), E2E counter and CRC left out."""
    rec_by, live_by = {}, {}
    for f in reference:
        rec_by.setdefault(f.name, []).append((f.t, f.data))
    for t, arb, data in live:
        if t < end_s - 1e-9:
            live_by.setdefault(codec.name_of(arb), []).append((t, data))
    names = sorted(set(rec_by) | set(live_by))
    reports = {key: SignalReport(key, tol) for key, tol in tolerances.items() if key.split(".")[0] in names
               and (lockstep or key.split(".")[1] not in E2E_FIELDS)}
    result = Comparison(reports)
    for name in names:
        frame_id = codec.frame_id(name)
        decoded = {}

        def signals(data):
            if data not in decoded:
                decoded[data] = codec.decode(frame_id, data).signals
            return decoded[data]

        keys = [k for k in reports if k.split(".")[0] == name]

        def close(da, db):
            sa, sb = signals(da), signals(db)
            return all(abs(float(sa[k.split(".")[1]]) - float(sb[k.split(".")[1]])) <= reports[k].tolerance + 1e-12
                       for k in keys)

        rec_frames, live_frames = rec_by.get(name, []), live_by.get(name, [])
        if lockstep:
            pairs, shift = _pairs_lockstep(rec_frames, live_frames, period)
        else:
            pairs, shift = _pairs_realtime(rec_frames, live_frames, close)
            cycle = codec.cycle_time_s(name) or period
            result.time_shift_ms[name] = round(-shift * cycle * 1e3, 3)
        for recorded, got in pairs:
            if recorded is None:
                result.extra[name] = result.extra.get(name, 0) + 1
                continue
            if got is None:
                result.missing[name] = result.missing.get(name, 0) + 1
                result.first_missing_s.setdefault(name, recorded[0])
                continue
            sa, sb = signals(recorded[1]), signals(got[1])
            for key in keys:
                sig = key.split(".")[1]
                r = reports[key]
                err = abs(float(sb[sig]) - float(sa[sig]))
                r.compared += 1
                r.max_error = max(r.max_error, err)
                if r.first_divergence_s is None and err > r.tolerance + 1e-12:
                    r.first_divergence_s, r.recorded, r.live = recorded[0], float(sa[sig]), float(sb[sig])
    return result


def requests_from_frames(frames: list[Recorded], codec: Codec) -> list[dict]:
    """The requester's steps as the recorded VEH_ShiftRequest frames show them (for a replay driving VEH)."""
    names = {0: "none", 1: "engage", 2: "disengage"}
    steps, last = [], 0
    for f in frames:
        if f.name == "VEH_ShiftRequest":
            value = int(codec.decode(f.arbitration_id, f.data).signals["SyncRequest"])
            if value != last:
                steps.append({"request": names.get(value, str(value)), "requested_s": f.t})
                last = value
    return steps


# -- the run -----------------------------------------------------------------------------------------------
def _stats_ms(errors: list[float]) -> dict:
    if not errors:
        return {}
    ordered = sorted(errors)
    return {"frames": len(ordered), "median_ms": statistics.median(ordered) * 1e3,
            "p99_ms": ordered[min(len(ordered) - 1, int(0.99 * len(ordered)))] * 1e3,
            "max_ms": max(abs(ordered[0]), abs(ordered[-1])) * 1e3, "drift_end_ms": errors[-1] * 1e3}


class ReplayRunner(Runner):
    """The runner with the driven nodes played from ``frames`` instead of started as processes."""

    def __init__(self, scenario: Scenario, frames: list[Recorded], reference: list[Recorded], end_s: float,
                 *, drive: tuple[str, ...], **kwargs):
        super().__init__(scenario, live=tuple(n for n in NODE_ORDER if n not in drive), **kwargs)
        self.drive = drive
        self.frames = frames
        self.reference = reference
        self.end_s = end_s
        self.live_frames: list[tuple[float, int, bytes]] = []
        self.send_errors: list[float] = []
        self._live_ids = {self.codec.frame_id(m.name) for m in self.codec.db.messages
                          if m.senders and m.senders[0] in self.live and m.name not in CLOCK_MESSAGES}
        self._by_tick: dict[tuple[int, int], list[Recorded]] = {}
        for f in frames:
            key = (int(math.floor(f.t / self.period + 1e-6)), NODE_PHASE[f.sender])
            self._by_tick.setdefault(key, []).append(f)
        self._sender: threading.Thread | None = None
        self._sender_error: str | None = None
        self._sender_done = threading.Event()

    def _as_run(self) -> Scenario:
        # the recording holds its own timing (a real-time one its pre-roll): no pre-roll added here
        return self.scenario.with_(clock=self.clock, max_s=max(self.scenario.max_s, self.end_s + 0.05))

    def _observe(self, msg: can.Message, sim_time: float | None) -> None:
        if msg.arbitration_id in self._live_ids:
            t = sim_time if sim_time is not None else time.time() - self.start_wall
            self.live_frames.append((t, msg.arbitration_id, bytes(msg.data)))

    def _max_ticks(self) -> int:
        return int(math.ceil(self.end_s / self.period)) + 1

    def _inject(self, tick: int, phase: int, t: float) -> None:
        for f in self._by_tick.get((tick, phase), ()):
            msg = can.Message(arbitration_id=f.arbitration_id, data=f.data, is_extended_id=False, timestamp=t)
            try:
                self.bus.send(msg)
            except can.CanError as exc:
                raise RunError(f"cannot send recorded {f.name}: {exc}") from None
            self._log(msg, t)

    def _lockstep_done(self, tick: int, t: float, acks_done: bool) -> bool:
        return t >= self.end_s - self.period - 1e-9  # the last tick that holds recorded frames

    def _realtime_started(self) -> None:
        # the sender shares the GIL with the logging loop: hand it over every 0.2 ms, not every 5 ms
        self._switch_interval = sys.getswitchinterval()
        sys.setswitchinterval(2e-4)
        self._sender = threading.Thread(target=self._send_recorded, name="replay-sender", daemon=True)
        self._sender.start()

    def _send_recorded(self) -> None:
        """Send the played frames at start + t (absolute deadlines through MessageSync) from a bus of its own."""
        low_timer_slack()  # per thread: without it every sleep overshoots by the default 50 µs slack
        try:
            bus = open_bus(self._url)
        except Exception as exc:  # reported by the main thread
            self._sender_error = f"replay sender cannot open the bus: {exc}"
            self._sender_done.set()
            return
        try:
            start = time.perf_counter()
            first = self.frames[0].t
            time.sleep(max(0.0, first - (time.perf_counter() - start)))  # MessageSync's clock starts at frame 1
            msgs = (can.Message(arbitration_id=f.arbitration_id, data=f.data, is_extended_id=False, timestamp=f.t)
                    for f in self.frames)
            for msg in can.MessageSync(msgs, timestamps=True, skip=3600.0):
                now = time.perf_counter() - start
                bus.send(msg)
                self.send_errors.append(now - msg.timestamp)
                if self.interrupted is not None:
                    break
        except can.CanError as exc:
            self._sender_error = f"replay sender: {exc}"
        finally:
            bus.shutdown()
            self._sender_done.set()

    def _realtime_wait(self) -> None:
        limit = self.end_s + 10.0
        deadline = time.monotonic() + self.end_s + 0.05
        try:
            self._pump(lambda: self._sender_done.is_set() and time.monotonic() >= deadline,
                       "the replay to finish", None, limit)
        finally:
            sys.setswitchinterval(self._switch_interval)
        if self._sender_error:
            raise RunError(self._sender_error)

    def _bus_url(self) -> str:
        self._url = super()._bus_url()
        return self._url

    def _veh_summary(self, summaries: dict) -> dict:
        if "VEH" in summaries:
            return summaries["VEH"]
        return {"steps": requests_from_frames(self.frames + self.reference, self.codec)}


@dataclass
class ReplayResult:
    run: object  # RunResult
    comparison: Comparison | None
    send_timing: dict
    drive: tuple[str, ...]
    played: int

    @property
    def ok(self) -> bool:
        return not self.run.errors and (self.comparison is None or not self.comparison.diverged)

    def to_json(self) -> dict:
        out = {"ok": self.ok, "drive": list(self.drive), "live": [n for n in NODES if n not in self.drive],
               "played_frames": self.played, "send_timing": self.send_timing, "run": self.run.to_json()}
        if self.comparison is not None:
            out["comparison"] = self.comparison.to_json()
        return out


def replay(recording: Recording, scenario: Scenario, sel: Selection, *, clock: str = "lockstep",
           compare_live: bool = False, tolerances: list[str] = (), codec: Codec | None = None, **runner_kwargs
           ) -> ReplayResult:
    codec = codec or Codec()
    frames, reference, end_s = select(recording, sel, codec)
    live_names = sorted({codec.name_of(f.arbitration_id) for f in reference})
    tol = parse_tolerances(tolerances, default_tolerances(codec, live_names)) if compare_live else {}
    if compare_live and not reference:
        raise ReplayError(f"{recording.path}: nothing to compare: the recording has no frames from the live nodes")
    runner = ReplayRunner(scenario, frames, reference, end_s, drive=sel.drive, clock=clock, **runner_kwargs)
    result = runner.run()
    comparison = None
    if compare_live:
        comparison = compare(reference, runner.live_frames, codec, tol, lockstep=clock == "lockstep",
                             end_s=min(end_s, reference[-1].t + 1e-3) if reference else end_s)
    return ReplayResult(result, comparison, _stats_ms(runner.send_errors), sel.drive, len(frames))
