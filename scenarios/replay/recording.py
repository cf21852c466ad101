"""Reading a recorded bus log for a replay: any python-can format, the clock frames set aside, the time origin
found, every frame checked against the DBC.

The recording's origin is its ``SIM_Control`` Start frame (real-time recordings), else its first
``SIM_Tick`` (lockstep), else its first frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import can

from dctsim.dbc import Codec
from dctsim.dbc.lockstep import CLOCK_MESSAGES
from dctsim.ground.errors import DbcError, ReplayError
from dctsim.ground.inputs import check_regular_file

#: a log's time stamps, s: a wall-clock epoch time or a run's own; beyond ±1e10 s (the year 2286) a float
#: no longer holds microseconds, and no recording is from there
MAX_TIMESTAMP_S = 1e10
#: a log's time may step back this much (frames of two interfaces merged a little out of order), no more
MAX_BACKWARDS_S = 1.0
#: one recording spans at most a week
MAX_SPAN_S = 7 * 24 * 3600.0


def _check_time(path: Path, n: int, t: float, before: float | None) -> None:
    if not math.isfinite(t) or abs(t) > MAX_TIMESTAMP_S:
        raise ReplayError(f"{path}: frame {n}: time stamp {t!r} is no time of a recording (s, within ±1e10)")
    if before is not None and t < before - MAX_BACKWARDS_S:
        raise ReplayError(f"{path}: frame {n}: the time goes back {before - t:.6g} s (not one recording)")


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
    #: what the reader noticed but could replay anyway (a truncated BLF: the frames before the cut)
    warnings: tuple[str, ...] = ()
    #: which frame made t = 0: "SIM_Control Start", "the first SIM_Tick" or "the first frame"
    origin_from: str = "the first frame"

    @property
    def duration_s(self) -> float:
        return self.frames[-1].t if self.frames else 0.0


def read_recording(path: str | Path, codec: Codec) -> Recording:
    """Read any python-can log format; a log that is missing, unknown, corrupt or empty is a ReplayError."""
    path = Path(path)
    check_regular_file(path, ReplayError, "log")
    clock_ids = {codec.frame_id(n): n for n in CLOCK_MESSAGES}
    tick_id, control_id = codec.frame_id("SIM_Tick"), codec.frame_id("SIM_Control")
    raw = []
    origin_start = origin_tick = None
    n = 0
    latest: float | None = None  # the latest time stamp read
    try:
        reader = can.LogReader(str(path))
    except ValueError as exc:
        raise ReplayError(f"{path}: {exc}") from None
    except Exception as exc:  # a format reader that fails on the header
        raise ReplayError(f"{path}: cannot read: {exc}") from None
    try:
        for n, msg in enumerate(reader, 1):
            _check_time(path, n, msg.timestamp, latest)
            latest = msg.timestamp if latest is None else max(latest, msg.timestamp)
            if msg.is_error_frame or msg.is_remote_frame:
                continue
            data = bytes(msg.data)
            name = clock_ids.get(msg.arbitration_id)
            if name is not None:
                try:
                    signals = codec.decode_message(name, data).signals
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
        raise ReplayError(
            f"{path}: corrupt or truncated after frame {n}: {type(exc).__name__}: {exc}"
        ) from None
    finally:
        stop = getattr(reader, "stop", None)
        if stop:
            stop()
    warnings = []
    expected_size = getattr(reader, "file_size", 0) if isinstance(reader, can.BLFReader) else 0
    if expected_size and path.stat().st_size < expected_size:  # python-can stops at the cut, silently
        warnings.append(
            f"{path}: truncated ({path.stat().st_size} of {expected_size} bytes): replaying the {n} frames "
            f"read before the cut"
        )
    if not raw:
        raise ReplayError(f"{path}: no frames to replay (empty, or clock frames only)")
    span = max(ts for _, ts, _, _ in raw) - min(ts for _, ts, _, _ in raw)
    if span > MAX_SPAN_S:
        raise ReplayError(f"{path}: its frames span {span:.6g} s, more than one recording does (a week)")
    origin = (
        origin_start if origin_start is not None else origin_tick if origin_tick is not None else raw[0][1]
    )
    frames, unknown = [], 0
    for n, ts, arb, data in raw:
        name = codec.name_of(arb)
        if name is None:
            unknown += 1
            continue
        if len(data) < codec.message(name).length:
            raise ReplayError(
                f"{path}: frame {n} ({name}, 0x{arb:03X}): {len(data)} bytes, the DBC says "
                f"{codec.message(name).length}"
            )
        frames.append(Recorded(ts - origin, arb, data, name, codec.sender(name)))
    clock = "lockstep" if origin_tick is not None and origin_start is None else "realtime"
    origin_from = (
        "SIM_Control Start"
        if origin_start is not None
        else "the first SIM_Tick"
        if origin_tick is not None
        else "the first frame"
    )
    return Recording(path, frames, origin, clock, unknown, tuple(warnings), origin_from)
