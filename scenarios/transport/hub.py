"""The lockstep hub: the bus hosted by the time master itself, for its own nodes, over Unix domain sockets.

A lockstep tick is a chain — the time master's tick, the gearbox's frames, the TCU's commands — and through
the local bus server every link is two socket hops and a process between (a tick's three links cost
≈ 270 µs there with no work at all; ≈ 40 µs through a hub in the master, ``docs/benchmarks.md``). So when a
rig runs its own nodes in lockstep, the time master is the bus: :class:`Hub` listens on a socket file in the
run's folder (``hub:PATH`` as a ``--bus`` value; a file, so nothing on any network can reach it), forwards
every frame a node sends to every other node that wants it, in the one order it read them, and hands it to
the time master, for which it is a python-can bus (``send``, ``send_batch``, ``recv``). The nodes'
:class:`HubBus` is a python-can bus too. Tools that attach to a bus by URL (``can.logger``, a user's ECU)
need the local bus server; runs with them use it.

A message on the socket: its length (2 bytes, little-endian), then a frame batch as the local bus server's
batches are (:func:`~scenarios.transport.wsframe.batch`), or (type 3) a client's acceptance filters as JSON,
or (type 4) the frame IDs it waits on, as JSON.

A client that names the frames it waits on (a lockstep node: its tick, the acks it is chained after, and
SIM_Control) is woken only by them: what else comes for it is held and goes out, in order, in one write with
the next of them — a node then wakes once a tick instead of once for the other node's frames and again for
its tick (each wake-up costs a process switch and a read on a 2-core machine). Held frames also go out once
the hub has had nothing to read for :data:`HOLD_S`, so a client that waits on something else still gets
everything, late.
"""

from __future__ import annotations

import contextlib
import json
import os
import selectors
import socket
import struct
import time
from collections import deque
from typing import Any

import can

from dctsim.scenarios.transport import wsframe
from dctsim.scenarios.transport.remote import frame_body, frame_message

LENGTH = struct.Struct("<H")
FILTERS_TYPE = 3
WAKE_TYPE = 4
HOLD_S = 1e-3  # s: held frames go out after this long with nothing to read


def _take(buf: bytearray) -> bytes | None:
    """One whole message from the front of ``buf``, or None."""
    if len(buf) < 2:
        return None
    n = LENGTH.unpack_from(buf)[0]
    if len(buf) < 2 + n:
        return None
    payload = bytes(buf[2 : 2 + n])
    del buf[: 2 + n]
    return payload


def _frame(payload: bytes) -> bytes:
    return LENGTH.pack(len(payload)) + payload


class _Client:
    def __init__(self, sock: socket.socket):
        self.sock = sock
        self.inbuf = bytearray()
        self.filters: list[tuple[int, int]] | None = None
        self._wanted: dict[int, bool] = {}
        self.wake: frozenset[int] | None = None  # the frame IDs that wake it (None: every frame)
        self.held: list[bytes] = []  # frame bodies waiting for one that wakes it

    def wants(self, arbitration_id: int) -> bool:
        if self.filters is None:
            return True
        hit = self._wanted.get(arbitration_id)
        if hit is None:
            hit = self._wanted[arbitration_id] = any(
                arbitration_id & mask == can_id & mask for can_id, mask in self.filters
            )
        return hit


class Hub(can.BusABC):
    """The time master's bus: a Unix socket server whose loop runs inside :meth:`recv`."""

    def __init__(self, path: str | os.PathLike[str]):
        self.batches = True
        self.path = os.fspath(path)
        self.listener = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        self.listener.bind(self.path)
        os.chmod(self.path, 0o600)  # this user's processes only
        self.listener.listen(16)
        self.listener.setblocking(False)
        self.selector = selectors.DefaultSelector()
        self.selector.register(self.listener, selectors.EVENT_READ)
        self.clients: dict[socket.socket, _Client] = {}
        self._received: deque[can.Message] = deque()
        self.channel_info = f"dctsim lockstep hub {self.path}"
        super().__init__(self.path)

    @property
    def spec(self) -> str:
        """The ``--bus`` value of this hub."""
        return f"hub:{self.path}"

    # -- the time master's side: a python-can bus ---------------------------------------------------------
    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.send_batch([msg])

    def send_batch(self, msgs: list[can.Message]) -> None:
        bodies = [frame_body(m) for m in msgs]
        self._forward(None, bodies)

    def _recv_internal(self, timeout):
        """The next frame a node sent (forwarded to the others as it was read), waiting up to ``timeout``."""
        deadline = None if timeout is None else time.monotonic() + timeout
        while not self._received:
            remaining = None if deadline is None else max(0.0, deadline - time.monotonic())
            holding = any(c.held for c in self.clients.values())
            wait = HOLD_S if holding and (remaining is None or remaining > HOLD_S) else remaining
            ready = self.selector.select(wait)
            if holding and not ready:
                self._release()
            for key, _ in ready:
                if key.fileobj is self.listener:
                    self._accept()
                else:
                    self._read(self.clients[key.fileobj])
            if deadline is not None and time.monotonic() >= deadline:
                break
        return (self._received.popleft() if self._received else None), False

    def shutdown(self) -> None:
        if self._is_shutdown:
            return
        self._release()
        for client in list(self.clients.values()):
            self._drop(client)
        self.selector.close()
        self.listener.close()
        with contextlib.suppress(OSError):
            os.unlink(self.path)
        super().shutdown()

    # -- the nodes' side ----------------------------------------------------------------------------------
    def _accept(self) -> None:
        try:
            sock, _ = self.listener.accept()
        except OSError:
            return
        self.clients[sock] = _Client(sock)
        self.selector.register(sock, selectors.EVENT_READ)

    def _read(self, client: _Client) -> None:
        try:
            chunk = client.sock.recv(1 << 16)
        except OSError:
            chunk = b""
        if not chunk:
            self._drop(client)
            return
        client.inbuf += chunk
        while (payload := _take(client.inbuf)) is not None:
            try:
                if payload[:1] == bytes([FILTERS_TYPE]):
                    given = json.loads(payload[1:])
                    client.filters = None if given is None else [(int(i), int(m)) for i, m in given]
                    client._wanted = {}
                elif payload[:1] == bytes([WAKE_TYPE]):
                    given = json.loads(payload[1:])
                    client.wake = None if given is None else frozenset(int(i) for i in given)
                else:
                    self._forward(client, wsframe.unbatch(payload))
            except (ValueError, TypeError, wsframe.ProtocolError):
                self._drop(client)  # not the hub's protocol: that client goes, the run goes on
                return

    def _forward(self, sender: _Client | None, bodies: list[bytes]) -> None:
        """Frames to every node but their sender (filtered, one write each), and to the time master unless it
        sent them, stamped with the time of arrival."""
        now = time.time()
        stamped = []
        for body in bodies:
            _, arbitration_id, dlc, flags = wsframe.CAN_HEADER.unpack_from(body, 1)
            stamped.append(
                (
                    arbitration_id,
                    b"\x01" + wsframe.CAN_HEADER.pack(now, arbitration_id, dlc, flags) + body[15:],
                )
            )
        for client in list(self.clients.values()):
            if client is sender:
                continue
            wanted = [(i, b) for i, b in stamped if client.wants(i)]
            if not wanted:
                continue
            client.held += [b for _, b in wanted]
            if client.wake is None or any(i in client.wake for i, _ in wanted):
                self._send_held(client)
        if sender is not None:
            self._received.extend(frame_message(b) for _, b in stamped)

    def _send_held(self, client: _Client) -> None:
        bodies, client.held = client.held, []
        for start in range(0, len(bodies), 255):  # a message's length is 2 bytes: 255 bodies of ≤ 256 fit
            try:
                client.sock.sendall(_frame(wsframe.batch(bodies[start : start + 255])))
            except OSError:
                self._drop(client)
                return

    def _release(self) -> None:
        """Every held frame out (nothing to read for a while, or the hub closing)."""
        for client in list(self.clients.values()):
            if client.held:
                self._send_held(client)

    def _drop(self, client: _Client) -> None:
        if self.clients.pop(client.sock, None) is None:
            return
        with contextlib.suppress(KeyError, ValueError):
            self.selector.unregister(client.sock)
        client.sock.close()


class HubBus(can.BusABC):
    """A node's python-can bus on a :class:`Hub` (``channel`` = the hub's socket file)."""

    def __init__(self, channel: str, **kwargs: Any):
        self.channel_info = f"dctsim lockstep hub {channel}"
        self.batches = True
        self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        try:
            self._sock.connect(channel)
        except OSError as exc:
            self._sock.close()
            raise can.CanInitializationError(f"cannot connect to the lockstep hub {channel}: {exc}") from None
        self._inbuf = bytearray()
        self._queued: deque[can.Message] = deque()
        super().__init__(channel, **kwargs)

    def fileno(self) -> int:
        return self._sock.fileno()

    def _apply_filters(self, filters) -> None:
        given = [[f["can_id"], f["can_mask"]] for f in filters] if filters else None
        self._write(bytes([FILTERS_TYPE]) + json.dumps(given).encode())

    def set_wake_ids(self, ids: list[int] | None) -> None:
        """Be woken only by frames with these IDs (others are held for the next of them); None: by every
        frame."""
        self._write(bytes([WAKE_TYPE]) + json.dumps(None if ids is None else sorted(ids)).encode())

    def _write(self, payload: bytes) -> None:
        try:
            self._sock.sendall(_frame(payload))
        except OSError as exc:
            raise can.CanOperationError(f"lockstep hub: {exc}") from None

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.send_batch([msg])

    def send_batch(self, msgs: list[can.Message]) -> None:
        self._write(wsframe.batch([frame_body(m) for m in msgs]))

    def _recv_internal(self, timeout):
        while not self._queued:
            payload = _take(self._inbuf)
            if payload is not None:
                self._queued.extend(frame_message(b) for b in wsframe.unbatch(payload))
                continue
            if timeout is not None:
                import select

                if not select.select([self._sock], [], [], timeout)[0]:
                    return None, False
            try:
                chunk = self._sock.recv(1 << 16)
            except OSError as exc:
                raise can.CanOperationError(f"lockstep hub: {exc}") from None
            if not chunk:
                raise can.CanOperationError("lockstep hub closed")
            self._inbuf += chunk
        return self._queued.popleft(), True  # the hub applied this bus's filters already

    def shutdown(self) -> None:
        if self._is_shutdown:
            return
        self._sock.close()
        super().shutdown()
