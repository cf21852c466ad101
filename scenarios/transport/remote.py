"""The client for dctsim's local bus: python-can-remote's ``RemoteBus``, with its defects fixed and its
socket read in bulk.

Registered as the python-can interface ``dctsim`` (entry point in pyproject.toml), so any python-can
tool attaches to a running local bus by name::

    python -m can.logger -i dctsim -c ws://127.0.0.1:PORT/ -f run.blf
    python -m can.viewer -i dctsim -c ws://127.0.0.1:PORT/
    cantools monitor -i dctsim -c ws://127.0.0.1:PORT/ dbc/dctsim.dbc

Fixes over python-can-remote 0.3 (measured, see ``docs/design.md``, the local bus):
- receiving goes through ``can.BusABC.recv`` with a ``_recv_internal``, so ``set_filters()`` works — and on
  dctsim's server the filters are applied there too, so frames the client does not want never travel;
- cyclic sends use ``BusABC``'s client-side thread, so ``modify_data`` and ``modifier_callback``
  (alive counters, CRCs) work;
- a dead server surfaces as ``can.CanOperationError`` on both receive and send, never as a lost frame;
- the socket is read in blocks (many frames per system call) and frames are masked with one integer XOR,
  not a byte loop.
"""

from __future__ import annotations

import json
import select
from collections import deque
from typing import Any

import can
from can_remote.client import RemoteBus, RemoteClientProtocol
from can_remote.protocol import BINARY_MSG_STRUCT, IS_EXTENDED_ID, IS_FD, IS_REMOTE_FRAME
from can_remote.websocket import WebSocket, WebsocketClosed

from dctsim.scenarios.transport import wsframe
from dctsim.scenarios.transport.wsframe import CHANNEL_INFO


class _BufferedWebSocket(WebSocket):
    """python-can-remote's client WebSocket, reading the socket a block at a time."""

    def __init__(self, url: str, protocols: list[str]):
        self._inbuf = bytearray()
        super().__init__(url, protocols)

    def _whole_frame_buffered(self) -> bool:
        buf = self._inbuf
        if len(buf) < 2:
            return False
        n, pos = buf[1] & 0x7F, 2
        if n == 126:
            n, pos = (int.from_bytes(buf[2:4], "big"), 4) if len(buf) >= 4 else (1 << 62, 0)
        elif n == 127:
            n, pos = (int.from_bytes(buf[2:10], "big"), 10) if len(buf) >= 10 else (1 << 62, 0)
        return len(buf) >= pos + (4 if buf[1] & 0x80 else 0) + n

    def wait(self, timeout=None):
        if self._whole_frame_buffered():
            return True
        return bool(select.select([self.socket], [], [], timeout)[0])

    def _read_exactly(self, n):
        while len(self._inbuf) < n:
            chunk = self.socket.recv(1 << 16)
            if not chunk:
                raise WebsocketClosed(1006, "Socket closed unexpectedly")
            self._inbuf += chunk
        out = self._inbuf[:n]
        del self._inbuf[:n]
        return out

    def send_frame(self, opcode, data=b""):
        frame = wsframe.build(opcode, bytes(data), masked=self.mask)
        with self._send_lock:
            if not self.closed:
                self.socket.sendall(frame)


class LocalBus(RemoteBus):
    """python-can bus on a python-can-remote protocol server (``channel`` = ``ws://127.0.0.1:PORT/``)."""

    # python-can's backend interface: a bus implements _recv_internal (and may implement
    # _send_periodic_internal); RemoteBus overrides recv and the periodic sends instead, so take BusABC's back
    recv = can.BusABC.recv
    _send_periodic_internal = can.BusABC._send_periodic_internal

    def __init__(self, channel: str, **config: Any) -> None:
        url = channel if "://" in channel else "ws://" + channel
        filters = config.pop("can_filters", None)
        try:
            websocket = _BufferedWebSocket(url, ["can.binary+json.v1", "can.json.v1"])
            self.remote_protocol = RemoteClientProtocol(config, websocket)
            self.websocket = websocket  # the protocol's socket: read and written here directly
        except (OSError, WebsocketClosed, can.CanError, AssertionError) as exc:
            raise can.CanInitializationError(f"cannot connect to local bus {channel}: {exc}") from None
        self.socket = websocket.socket
        self.channel_info = self.remote_protocol.channel_info
        self.channel = channel
        self._server_filters = CHANNEL_INFO in self.channel_info
        #: dctsim's server: a tick's frames of one sender travel as one message (:meth:`send_batch`)
        self.batches = self._server_filters
        self._queued: deque[can.Message] = deque()  # the rest of a batch received
        can.BusABC.__init__(self, channel, can_filters=filters)
        if self.batches:
            self.remote_protocol.send("batches", True)

    def _apply_filters(self, filters) -> None:
        """Filters are applied here (BusABC) and, on dctsim's server, there too."""
        if getattr(self, "_server_filters", False):
            payload = (
                [
                    {"can_id": f["can_id"], "can_mask": f["can_mask"], "extended": f.get("extended")}
                    for f in filters
                ]
                if filters
                else None
            )
            try:
                self.remote_protocol.send("filters", payload)
            except (OSError, WebsocketClosed) as exc:
                raise can.CanOperationError(f"local bus {self.channel}: {exc}") from None

    def _recv_internal(self, timeout):
        # on dctsim's server the filters were applied there (a node's filters are set before it listens)
        filtered = self._server_filters
        if self._queued:
            return self._queued.popleft(), filtered
        try:
            return self._receive(timeout), filtered
        except WebsocketClosed as exc:
            raise can.CanOperationError(f"local bus {self.channel} closed: {exc}") from None
        except (OSError, ValueError) as exc:  # ValueError: a malformed batch or event
            raise can.CanOperationError(f"local bus {self.channel}: {exc}") from None

    def _receive(self, timeout) -> can.Message | None:
        """One message from the server: a frame, the first of a batch (the rest queued), or None (timeout,
        or an event that is not a frame); python-can-remote's reading, with batches."""
        ws = self.websocket
        if not ws.wait(timeout):
            return None
        data = ws.read()
        if isinstance(data, bytearray):
            if data[:1] == bytes([wsframe.BINARY_MESSAGE_TYPE]):
                return frame_message(bytes(data))
            if data[:1] == bytes([wsframe.BATCH_MESSAGE_TYPE]):
                self._queued.extend(frame_message(b) for b in wsframe.unbatch(bytes(data)))
                return self._queued.popleft()
            return None
        event = json.loads(data)
        if not isinstance(event, dict):
            return None
        if event.get("type") == "error":
            raise can.CanOperationError(f"local bus {self.channel}: {event.get('payload')}")
        if event.get("type") == "message":
            return can.Message(**event["payload"])
        return None

    def send(self, msg, timeout=None):
        try:
            self.remote_protocol.send_msg(msg)
        except (OSError, WebsocketClosed) as exc:
            raise can.CanOperationError(f"local bus {self.channel}: send failed: {exc}") from None

    def send_batch(self, msgs: list[can.Message]) -> None:
        """Send ``msgs`` in this order as one message: every client receives them together (on dctsim's
        server; elsewhere one after the other)."""
        if not self.batches or len(msgs) == 1:
            for msg in msgs:
                self.send(msg)
            return
        try:
            self.websocket.send(bytearray(wsframe.batch([frame_body(m) for m in msgs])))
        except (OSError, WebsocketClosed) as exc:
            raise can.CanOperationError(f"local bus {self.channel}: send failed: {exc}") from None

    def shutdown(self):
        if self._is_shutdown:
            return
        self.stop_all_periodic_tasks()  # before the socket closes, or a cyclic thread sends into it
        try:
            self.remote_protocol.close()
            for _ in range(50):  # drain until the server closes; bounded so a dead peer cannot hang us
                self.remote_protocol.recv(0.1)
        except (WebsocketClosed, OSError, can.CanError):
            pass
        can.BusABC.shutdown(self)


def frame_body(msg: can.Message) -> bytes:
    """A frame as python-can-remote's binary message body."""
    flags = (
        (IS_EXTENDED_ID if msg.is_extended_id else 0)
        | (IS_REMOTE_FRAME if msg.is_remote_frame else 0)
        | (wsframe.IS_ERROR_FRAME if msg.is_error_frame else 0)
        | (IS_FD if msg.is_fd else 0)
        | (wsframe.IS_BRS if msg.bitrate_switch else 0)
        | (wsframe.IS_ESI if msg.error_state_indicator else 0)
    )
    head = BINARY_MSG_STRUCT.pack(msg.timestamp, msg.arbitration_id, msg.dlc, flags)
    return bytes([wsframe.BINARY_MESSAGE_TYPE]) + head + bytes(msg.data)


def frame_message(body: bytes) -> can.Message:
    """A binary message body as a frame (python-can-remote's reading of it)."""
    timestamp, arbitration_id, dlc, flags = BINARY_MSG_STRUCT.unpack_from(body, 1)
    return can.Message(
        timestamp=timestamp,
        arbitration_id=arbitration_id,
        dlc=dlc,
        is_extended_id=bool(flags & IS_EXTENDED_ID),
        is_remote_frame=bool(flags & IS_REMOTE_FRAME),
        is_error_frame=bool(flags & wsframe.IS_ERROR_FRAME),
        is_fd=bool(flags & IS_FD),
        bitrate_switch=bool(flags & wsframe.IS_BRS),
        error_state_indicator=bool(flags & wsframe.IS_ESI),
        data=body[15:],
    )
