"""WebSocket framing (RFC 6455) as python-can-remote's protocol uses it, for the local bus server and client.

python-can-remote 0.3 sends each CAN frame as one binary WebSocket message: a type byte (1), then
``>dIBB`` (timestamp s, arbitration ID, DLC, flags), then the data; everything else is a JSON text message
(``{"type": …, "payload": …}``). A client masks what it sends, a server does not. These helpers parse whole
messages out of a byte buffer and build them, so a reader takes many frames per system call.
"""

from __future__ import annotations

import base64
import hashlib
import os
import struct

CONTINUATION, TEXT, BINARY, CLOSE, PING, PONG = 0x0, 0x1, 0x2, 0x8, 0x9, 0xA
#: python-can-remote's binary CAN frame: type byte, then timestamp, arbitration ID, DLC, flags, data
BINARY_MESSAGE_TYPE = 1
#: dctsim's extension, between dctsim's client and server only: several frames in one message — the type
#: byte, then per frame its length (one byte) and its type-1 body. Sent to a client that asked for batches.
BATCH_MESSAGE_TYPE = 2
CAN_HEADER = struct.Struct(">dIBB")
IS_EXTENDED_ID, IS_REMOTE_FRAME, IS_ERROR_FRAME, IS_FD, IS_BRS, IS_ESI = 0x1, 0x2, 0x4, 0x8, 0x10, 0x20
#: a message longer than this is not a CAN frame nor a control event: the peer is not speaking the protocol
MAX_MESSAGE = 1 << 16
GUID = b"258EAFA5-E914-47DA-95CA-C5AB0DC85B11"
#: what dctsim's server answers a bus request with; the ``dctsim`` client sends its filters when it sees this
CHANNEL_INFO = "dctsim local bus (server-side filters)"


class ProtocolError(ValueError):
    """The peer sent something that is not python-can-remote over WebSocket (the connection is closed)."""


def accept_key(key: str) -> str:
    """The ``Sec-WebSocket-Accept`` answer to a client's ``Sec-WebSocket-Key``."""
    return base64.b64encode(hashlib.sha1(key.encode("ascii") + GUID).digest()).decode()


def unmask(data: bytes, mask: bytes) -> bytes:
    """XOR ``data`` with the repeating 4-byte ``mask`` (whole-buffer integer arithmetic, not a byte loop)."""
    n = len(data)
    if n == 0:
        return b""
    key = (mask * (n // 4 + 1))[:n]
    return (int.from_bytes(data, "little") ^ int.from_bytes(key, "little")).to_bytes(n, "little")


def build(opcode: int, payload: bytes, masked: bool = False) -> bytes:
    """One final WebSocket frame carrying ``payload``; ``masked`` for a client's frames (RFC 6455 §5.3)."""
    n = len(payload)
    if n <= 125:
        head = bytes((0x80 | opcode, (0x80 if masked else 0) | n))
    elif n <= 0xFFFF:
        head = bytes((0x80 | opcode, (0x80 if masked else 0) | 126)) + struct.pack(">H", n)
    else:
        head = bytes((0x80 | opcode, (0x80 if masked else 0) | 127)) + struct.pack(">Q", n)
    if not masked:
        return head + payload
    mask = os.urandom(4)
    return head + mask + unmask(payload, mask)


def take(buf: bytearray) -> tuple[int, bytes] | None:
    """Remove one whole frame from the front of ``buf``: (opcode, unmasked payload), or None if ``buf`` does
    not hold a whole frame yet. Raises :class:`ProtocolError` for fragmented or oversized messages."""
    if len(buf) < 2:
        return None
    b1, b2 = buf[0], buf[1]
    if not b1 & 0x80 or b1 & 0xF == CONTINUATION:
        raise ProtocolError("fragmented WebSocket messages are not part of the protocol")
    n = b2 & 0x7F
    pos = 2
    if n == 126:
        if len(buf) < 4:
            return None
        n = struct.unpack_from(">H", buf, 2)[0]
        pos = 4
    elif n == 127:
        if len(buf) < 10:
            return None
        n = struct.unpack_from(">Q", buf, 2)[0]
        pos = 10
    if n > MAX_MESSAGE:
        raise ProtocolError(f"a WebSocket message of {n} bytes")
    masked = b2 & 0x80
    end = pos + (4 if masked else 0) + n
    if len(buf) < end:
        return None
    if masked:
        payload = unmask(bytes(buf[pos + 4 : end]), bytes(buf[pos : pos + 4]))
    else:
        payload = bytes(buf[pos:end])
    del buf[:end]
    return b1 & 0xF, payload


def batch(bodies: list[bytes]) -> bytes:
    """Type-1 frame bodies as one batch message body."""
    out = bytearray([BATCH_MESSAGE_TYPE])
    for body in bodies:
        out.append(len(body))
        out += body
    return bytes(out)


def unbatch(payload: bytes) -> list[bytes]:
    """A batch message body's type-1 frame bodies; ProtocolError if it is cut short or holds no frame."""
    bodies = []
    pos = 1
    while pos < len(payload):
        n = payload[pos]
        body = payload[pos + 1 : pos + 1 + n]
        if n < 15 or len(body) != n or body[0] != BINARY_MESSAGE_TYPE:
            raise ProtocolError("a malformed frame batch")
        bodies.append(body)
        pos += 1 + n
    return bodies
