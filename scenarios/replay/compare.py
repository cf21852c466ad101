"""Back-to-back comparison of a replay: every frame the live nodes sent against the recorded frame of the same
message in the same slot, signal by signal, within per-signal tolerances.

Lockstep: by tick and occurrence within it — exact. Real time: in order, at the best-fitting shift of
whole frames (reported in ms), E2E counter and CRC left out (a live node's counters start with its clock).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from dctsim.dbc import Codec
from dctsim.ground.errors import ReplayError
from dctsim.scenarios.replay.recording import Recorded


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
    """``SIGNAL=VALUE`` or ``Message.Signal=VALUE`` over the defaults; a name that matches nothing is an
    error."""
    tol = dict(defaults)
    for item in items:
        key, sep, value = item.partition("=")
        try:
            val = float(value)
        except ValueError:
            val = math.nan
        if not sep or not val >= 0 or not math.isfinite(val):
            raise ReplayError(f"--tolerance {item}: expected SIGNAL=VALUE with VALUE ≥ 0")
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
    time_shift_ms: dict[str, float] = field(
        default_factory=dict
    )  # real time: live − recorded start, per message

    @property
    def diverged(self) -> bool:
        return any(r.diverged for r in self.signals.values()) or bool(self.missing) or bool(self.extra)

    def first(self) -> SignalReport | None:
        hits = [r for r in self.signals.values() if r.diverged]
        return min(hits, key=lambda r: (r.first_divergence_s, r.signal)) if hits else None

    def to_json(self) -> dict:
        return {
            "diverged": self.diverged,
            "signals": {
                k: {
                    "tolerance": r.tolerance,
                    "compared": r.compared,
                    "max_error": r.max_error,
                    "first_divergence_s": r.first_divergence_s,
                    "recorded": r.recorded,
                    "live": r.live,
                }
                for k, r in self.signals.items()
            },
            "missing_frames": self.missing,
            "extra_frames": self.extra,
            "first_missing_s": self.first_missing_s,
            "time_shift_ms": self.time_shift_ms,
        }

    def table(self) -> str:
        rows = [
            f"{'signal':36s} {'tol':>8s} {'n':>6s} {'max err':>10s} {'first div.':>11s} {'recorded':>10s} "
            f"{'live':>10s}"
        ]
        for key, r in sorted(self.signals.items(), key=lambda kv: (not kv[1].diverged, kv[0])):
            first = "—" if r.first_divergence_s is None else f"{r.first_divergence_s * 1e3:8.1f} ms"
            rec = "" if r.recorded is None else f"{r.recorded:10.4g}"
            live = "" if r.live is None else f"{r.live:10.4g}"
            rows.append(
                f"{key:36s} {r.tolerance:8.4g} {r.compared:6d} {r.max_error:10.4g} {first:>11s} {rec:>10s} "
                f"{live:>10s}"
            )
        for name, count in sorted(self.missing.items()):
            rows.append(
                f"{name}: {count} recorded frames not sent by the live node (first at "
                f"{self.first_missing_s[name] * 1e3:.1f} ms)"
            )
        for name, count in sorted(self.extra.items()):
            rows.append(f"{name}: {count} live frames with no recorded counterpart")
        if self.time_shift_ms:
            rows.append(
                "live frames aligned on the recording by "
                + ", ".join(f"{name} {ms:+.3f} ms" for name, ms in sorted(self.time_shift_ms.items()))
            )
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
            tick = math.floor(t / period + 1e-6)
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
        return sum(
            close(rec_frames[i][1], live_frames[i - d][1])
            for i in range(len(rec_frames))
            if 0 <= i - d < len(live_frames)
        )

    best = max(range(-MAX_SHIFT_FRAMES, MAX_SHIFT_FRAMES + 1), key=lambda d: (score(d), -abs(d)))
    pairs = [
        (rec_frames[i], live_frames[i - best] if 0 <= i - best < len(live_frames) else None)
        for i in range(len(rec_frames))
    ]
    used = {i - best for i in range(len(rec_frames))}
    pairs += [(None, live_frames[j]) for j in range(len(live_frames)) if j not in used]
    return pairs, best


def compare(
    reference: list[Recorded],
    live: list[tuple[float, int, bytes]],
    codec: Codec,
    tolerances: dict[str, float],
    *,
    lockstep: bool,
    end_s: float,
    period: float = 1e-3,
) -> Comparison:
    """Match the live frames (t, id, data) with the recorded frames of the same message and compare signals.

    Lockstep: by tick and occurrence within it — exact. Real time: in order, at the best-fitting shift of
    whole frames (reported in ms), E2E counter and CRC left out."""
    rec_by: dict[str, list[tuple[float, bytes]]] = {}
    live_by: dict[str, list[tuple[float, bytes]]] = {}
    for f in reference:
        rec_by.setdefault(f.name, []).append((f.t, f.data))
    for t, arb, data in live:
        name = codec.name_of(arb)
        if name is not None and t < end_s - 1e-9:
            live_by.setdefault(name, []).append((t, data))
    names = sorted(set(rec_by) | set(live_by))
    reports = {
        key: SignalReport(key, tol)
        for key, tol in tolerances.items()
        if key.split(".")[0] in names and (lockstep or key.split(".")[1] not in E2E_FIELDS)
    }
    result = Comparison(reports)
    for name in names:
        _compare_message(
            name,
            rec_by.get(name, []),
            live_by.get(name, []),
            codec,
            reports,
            result,
            lockstep=lockstep,
            period=period,
        )
    return result


def _compare_message(
    name: str,
    rec_frames: list[tuple[float, bytes]],
    live_frames: list[tuple[float, bytes]],
    codec: Codec,
    reports: dict[str, SignalReport],
    result: Comparison,
    *,
    lockstep: bool,
    period: float,
) -> None:
    """Pair one message's recorded and live frames and compare them signal by signal into ``result``."""
    decoded: dict[bytes, dict[str, Any]] = {}

    def signals(data: bytes) -> dict[str, Any]:
        if data not in decoded:
            decoded[data] = codec.decode_message(name, data).signals
        return decoded[data]

    keys = [k for k in reports if k.split(".")[0] == name]

    def close(da: bytes, db: bytes) -> bool:
        sa, sb = signals(da), signals(db)
        return all(
            abs(float(sa[k.split(".")[1]]) - float(sb[k.split(".")[1]])) <= reports[k].tolerance + 1e-12
            for k in keys
        )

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
