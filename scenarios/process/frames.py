"""A node's frames on the bus: a frame of the DBC, a received frame as a node may act on it (refusals
counted, never raised), and the timer slack a real-time node asks for."""

from __future__ import annotations

import contextlib
import ctypes
import sys

import can

from dctsim.dbc.codec import Codec, Decoded
from dctsim.ground.errors import FrameRejected


def frame(codec: Codec, name: str, data: bytes, timestamp: float = 0.0) -> can.Message:
    return can.Message(
        arbitration_id=codec.frame_id(name), data=data, is_extended_id=False, timestamp=timestamp
    )


def accept_frame(codec: Codec, msg: can.Message, rejected: dict[str, dict[str, int]]) -> Decoded | None:
    """``msg`` as a node may act on it (:meth:`Codec.accept`), or None: an ID the DBC lacks, or a frame
    refused and counted in ``rejected`` (message name, or ``other``, → reason → count). Never raises for
    what a frame holds: what another node sends never stops this one."""
    try:
        return codec.accept(
            msg.arbitration_id,
            msg.data,
            extended=msg.is_extended_id,
            remote=msg.is_remote_frame,
            error=msg.is_error_frame,
            fd=msg.is_fd,
        )
    except FrameRejected as exc:
        name = (None if msg.is_extended_id else codec.name_of(msg.arbitration_id)) or "other"
        reasons = rejected.setdefault(name, {})
        reasons[exc.reason] = reasons.get(exc.reason, 0) + 1
        return None


def low_timer_slack() -> None:
    """Ask Linux for 1 ns timer slack: halves sleep lateness (the bus notes). No-op elsewhere."""
    if sys.platform.startswith("linux"):
        with contextlib.suppress(OSError, AttributeError):
            ctypes.CDLL(None).prctl(29, 1, 0, 0, 0)  # PR_SET_TIMERSLACK
