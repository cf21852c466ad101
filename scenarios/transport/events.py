"""The local bus server's reading (and writing) of python-can-remote's events: each field checked for its
type and range before it becomes a frame, a filter or a cyclic send, so what a client sends is a CAN frame
or a :class:`~dctsim.scenarios.transport.wsframe.ProtocolError` (its client is dropped), never an exception
from ``struct``, ``int()`` or ``bytes()`` in the server's loop."""

from __future__ import annotations

import json
import math
from typing import Any

from dctsim.scenarios.transport import wsframe as ws
from dctsim.scenarios.transport.wsframe import ProtocolError

#: CAN FD's data lengths (ISO 11898-1); a classic frame carries at most 8 bytes
FD_LENGTHS = frozenset((0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64))
MAX_STANDARD_ID = 0x7FF
MAX_EXTENDED_ID = 0x1FFFFFFF
#: a cyclic send faster than this is a flood, not a CAN message's cycle
MIN_PERIOD_S = 0.001
#: cyclic sends one client may hold at once
MAX_PERIODIC = 256
#: acceptance filters one client may set
MAX_FILTERS = 1024


def _whole(value: Any, what: str, low: int, high: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
        raise ProtocolError(f"{what} {value!r:.40} is not a whole number in [{low}, {high}]")
    return value


def _seconds(value: Any, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ProtocolError(f"{what} {value!r:.40} is not a number")
    seconds = float(value) if abs(value) < 1e300 else math.inf
    if not math.isfinite(seconds) or seconds < 0:
        raise ProtocolError(f"{what} {value!r:.40} is not a finite time")
    return seconds


def _check_frame(arbitration_id: Any, extended: bool, fd: bool, length: int) -> int:
    """The frame's arbitration ID, checked with its data length for the frame's class."""
    checked = _whole(arbitration_id, "arbitration ID", 0, MAX_EXTENDED_ID if extended else MAX_STANDARD_ID)
    if length not in FD_LENGTHS or (not fd and length > 8):
        raise ProtocolError(f"{length} data bytes is no {'CAN FD' if fd else 'classic CAN'} frame")
    return checked


def frame_body(msg: Any) -> bytes:
    """A JSON ``message`` event's payload (python-can-remote's dict of a ``can.Message``) as the binary
    frame body the server forwards; its timestamp is the server's to stamp."""
    if not isinstance(msg, dict):
        raise ProtocolError("a message event without a message")
    data = msg.get("data", [])
    if not isinstance(data, list) or len(data) > 64:
        raise ProtocolError("a message's data is not a list of at most 64 bytes")
    payload = bytes(_whole(b, "a data byte", 0, 255) for b in data)
    flags = (
        (ws.IS_EXTENDED_ID if msg.get("is_extended_id") is True else 0)
        | (ws.IS_REMOTE_FRAME if msg.get("is_remote_frame") is True else 0)
        | (ws.IS_ERROR_FRAME if msg.get("is_error_frame") is True else 0)
        | (ws.IS_FD if msg.get("is_fd") is True else 0)
        | (ws.IS_BRS if msg.get("bitrate_switch") is True else 0)
        | (ws.IS_ESI if msg.get("error_state_indicator") is True else 0)
    )
    arbitration_id = _check_frame(
        msg.get("arbitration_id"), bool(flags & ws.IS_EXTENDED_ID), bool(flags & ws.IS_FD), len(payload)
    )
    dlc = _whole(msg.get("dlc", len(payload)), "DLC", 0, 64)
    _seconds(msg.get("timestamp", 0.0), "timestamp")
    return bytes([ws.BINARY_MESSAGE_TYPE]) + ws.CAN_HEADER.pack(0.0, arbitration_id, dlc, flags) + payload


def check_body(body: bytes) -> bytes:
    """A binary type-1 frame body, checked to be a CAN frame: its ID, data length and DLC in range."""
    if len(body) < 15 or body[0] != ws.BINARY_MESSAGE_TYPE:
        raise ProtocolError("a binary message that is no CAN frame")
    _, arbitration_id, dlc, flags = ws.CAN_HEADER.unpack_from(body, 1)
    _check_frame(arbitration_id, bool(flags & ws.IS_EXTENDED_ID), bool(flags & ws.IS_FD), len(body) - 15)
    _whole(dlc, "DLC", 0, 64)
    return body


def filters(given: Any) -> list[tuple[int, int, bool | None]] | None:
    """A ``filters`` event's payload: None (every frame) or a list of ``{can_id, can_mask, extended}``."""
    if given is None:
        return None
    if not isinstance(given, list) or len(given) > MAX_FILTERS:
        raise ProtocolError(f"filters are not a list of at most {MAX_FILTERS}")
    out = []
    for f in given:
        if not isinstance(f, dict):
            raise ProtocolError("a filter is not an object")
        extended = f.get("extended")
        if extended is not None and not isinstance(extended, bool):
            raise ProtocolError("a filter's 'extended' is not true, false or null")
        can_id = _whole(f.get("can_id"), "filter ID", 0, MAX_EXTENDED_ID)
        out.append((can_id, _whole(f.get("can_mask"), "filter mask", 0, MAX_EXTENDED_ID), extended))
    return out


def periodic(payload: Any) -> tuple[int, float, float | None, bytes]:
    """A ``periodic_start`` event's payload: (arbitration ID, period s, duration s or None, frame body)."""
    if not isinstance(payload, dict):
        raise ProtocolError("a periodic_start without its message")
    body = frame_body(payload.get("msg"))
    period = _seconds(payload.get("period"), "period")
    if period < MIN_PERIOD_S:
        raise ProtocolError(f"a cyclic send every {period:g} s (at least {MIN_PERIOD_S:g} s)")
    duration = payload.get("duration")
    return (
        ws.CAN_HEADER.unpack_from(body, 1)[1],
        period,
        None if duration is None else _seconds(duration, "duration"),
        body,
    )


def stopped_id(payload: Any) -> int:
    """A ``periodic_stop`` event's payload: the arbitration ID whose cyclic send ends."""
    return _whole(payload, "arbitration ID", 0, MAX_EXTENDED_ID)


def as_json(body: bytes) -> bytes:
    """A binary CAN message body as python-can-remote's JSON ``message`` event (for ``can.json.v1``)."""
    timestamp, arbitration_id, dlc, flags = ws.CAN_HEADER.unpack_from(body, 1)
    payload = {
        "timestamp": timestamp,
        "arbitration_id": arbitration_id,
        "is_extended_id": bool(flags & ws.IS_EXTENDED_ID),
        "is_remote_frame": bool(flags & ws.IS_REMOTE_FRAME),
        "is_error_frame": bool(flags & ws.IS_ERROR_FRAME),
        "dlc": dlc,
        "data": list(body[15:]),
    }
    if flags & ws.IS_FD:
        payload.update(
            is_fd=True,
            bitrate_switch=bool(flags & ws.IS_BRS),
            error_state_indicator=bool(flags & ws.IS_ESI),
        )
    return json.dumps({"type": "message", "payload": payload}).encode()
