"""What a replay plays: the recorded frames of the driven nodes in a window, filtered, time-scaled, looped;
and the recorded frames of the live nodes it compares with."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import cast

from dctsim.dbc import Codec
from dctsim.dbc.lockstep import NODE_ORDER
from dctsim.ground.errors import DbcError, ReplayError
from dctsim.scenarios.nodes.requester import RequestStep
from dctsim.scenarios.replay.recording import Recorded, Recording

NODES = NODE_ORDER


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


#: frames one replay plays at most (each pass of a loop is held in memory, ≈ 100 bytes a frame)
MAX_PLAYED_FRAMES = 2_000_000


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
        raise ReplayError(
            f"{rec.path}: no frames between {sel.start_s:g} s and {end_rec:g} s of the recording"
        )

    def mapped(f: Recorded, shift: float = 0.0) -> Recorded:
        return Recorded((f.t - sel.start_s) / sel.speed + shift, f.arbitration_id, f.data, f.name, f.sender)

    span = (min(end_rec, rec.duration_s + 1e-3) - sel.start_s) / sel.speed
    played = [f for f in inside if f.sender in sel.drive and (only is None or f.arbitration_id in only)]
    if not played:
        raise ReplayError(
            f"{rec.path}: the recording has no frames from {', '.join(sel.drive)} to play "
            f"(in the window, through the filter)"
        )
    if len(played) * sel.loop > MAX_PLAYED_FRAMES:
        raise ReplayError(
            f"--loop {sel.loop}: {len(played)} frames a pass, {len(played) * sel.loop} in all — more than a "
            f"replay plays ({MAX_PLAYED_FRAMES}); loop fewer times"
        )
    out = [mapped(f, span * k) for k in range(sel.loop) for f in played]
    reference = [mapped(f) for f in inside if f.sender not in sel.drive]
    return out, reference, span * sel.loop


def requests_from_frames(frames: list[Recorded], codec: Codec) -> list[RequestStep]:
    """The requester's steps as the recorded VEH_ShiftRequest frames show them (for a replay driving VEH)."""
    names = {0: "none", 1: "engage", 2: "disengage"}
    steps: list[RequestStep] = []
    last = 0
    for f in frames:
        if f.name == "VEH_ShiftRequest":
            value = int(codec.decode_message(f.name, f.data).signals["SyncRequest"])
            if value != last:
                steps.append({"request": names.get(value, str(value)), "requested_s": f.t})
                last = value
    return steps


#: the TCU's state at the end of a request → the requester's outcome for it
_OUTCOMES = {"Engaged": "engaged", "Idle": "neutral"}


def with_outcomes(steps: list[RequestStep], tcu: dict | None) -> list[RequestStep]:
    """The played requests with their outcomes as the live TCU reports them (its k-th request record for the
    k-th Engage or Disengage): a replay that drives VEH has no requester of its own to say whether a request
    was served, and the lines it prints must agree with the engagements and the exit code."""
    if tcu is None:  # the TCU is played too: each request went as the recording has it
        return [cast(RequestStep, {**step, "outcome": "as recorded"}) for step in steps]
    records = list(tcu.get("requests", []))
    out: list[RequestStep] = []
    k = 0
    for step in steps:
        step = cast(RequestStep, dict(step))
        if step["request"] == "none":
            step["outcome"] = "done"
        else:
            record = records[k] if k < len(records) else None
            k += 1
            if record is None:
                step["outcome"] = "not served"
            elif "completed_s" in record:
                step["outcome"] = _OUTCOMES.get(record.get("state", ""), "failed")
                step["completed_s"] = record["completed_s"]
            else:
                step["outcome"] = "timeout"  # still open when the replay ended
        out.append(step)
    return out
