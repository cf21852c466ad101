"""The local bus: a server for python-can-remote's protocol on 127.0.0.1, in a process of its own.

``python -m dctsim.scenarios.transport.localbus --port 0`` binds a free port and prints one line ``BUS ws://127.0.0.1:PORT/``
when it is accepting clients (the runner reads that line; ``dctsim bus`` prints it for the user).

It speaks python-can-remote 0.3's wire protocol (WebSocket, ``can.binary+json.v1`` or ``can.json.v1``), so
the ``dctsim`` interface, python-can-remote's own ``remote`` interface and every python-can tool on either
attach to it. Unlike python-can-remote's server (two threads per client around a python-can ``virtual``
channel), it is one thread with a selector: a frame is read once, stamped with the time it arrived, and
forwarded to every other client in the order the server received it — the bus's one order, which lockstep
relies on. A client may ask for its acceptance filters to be applied here (``{"type": "filters"}``, what the
``dctsim`` interface does on ``set_filters``), so it is not sent what it would throw away, and for batches
(``{"type": "batches"}``): the frames a sender put in one batch message (a node's frames and ack of one
tick) reach it as one message. What a burst of frames brings is written to each client in one system
call. Measured against python-can-remote's server in ``docs/benchmarks.md``.
"""

from __future__ import annotations

import argparse
import collections
import contextlib
import json
import selectors
import signal
import socket
import sys
import threading
import time
from typing import Any

from dctsim.ground.lifetime import die_with_parent
from dctsim.scenarios.transport import events
from dctsim.scenarios.transport import wsframe as ws
from dctsim.scenarios.transport.address import is_loopback
from dctsim.scenarios.transport.wsframe import CHANNEL_INFO

#: a client that falls this far behind (bytes not yet taken) is dropped rather than held in memory
MAX_BACKLOG = 4 << 20
MAX_HANDSHAKE = 16 << 10
#: a connection that has not asked for the bus this long after it connected is closed
HANDSHAKE_TIMEOUT_S = 5.0
#: connections at once; one more is closed at once (a run has five or six)
MAX_CLIENTS = 64
#: what a client can send that is not the protocol: it is dropped, the bus goes on
_NOT_THE_PROTOCOL = (ws.ProtocolError, ValueError, KeyError, TypeError, OverflowError, RecursionError)


class _Client:
    """One connection: its handshake, then python-can-remote events both ways."""

    def __init__(self, sock: socket.socket):
        self.sock = sock
        self.since = time.monotonic()  # when it connected: it asks for the bus within HANDSHAKE_TIMEOUT_S
        self.inbuf = bytearray()
        self.outbuf = bytearray()
        self.open = False  # True once the bus request is answered: then it receives the bus's frames
        self.upgraded = False
        self.binary = True
        self.batches = False  # it takes a tick's frames from one sender as one message (dctsim's client)
        self.filters: list[tuple[int, int, bool | None]] | None = None
        self._wanted: dict[tuple[int, bool], bool] = {}  # (ID, extended) → passes, as IDs are seen
        self.writing = False  # registered for EVENT_WRITE (a backlog the socket did not take)
        self.periodic: dict[int, list[Any]] = {}  # arbitration ID → [period s, next due, end, frame payload]

    def wants(self, arbitration_id: int, extended: bool) -> bool:
        if self.filters is None:
            return True
        key = (arbitration_id, extended)
        hit = self._wanted.get(key)
        if hit is None:
            hit = self._wanted[key] = any(
                (arbitration_id & mask) == (can_id & mask) and (ext is None or ext == extended)
                for can_id, mask, ext in self.filters
            )
        return hit

    def set_filters(self, filters: list[tuple[int, int, bool | None]] | None) -> None:
        self.filters = filters
        self._wanted = {}  # (ID, extended) → passes, as IDs are seen


class BusServer:
    """The server: ``serve_forever()`` in a thread or process, ``shutdown()`` from another thread."""

    def __init__(self, host: str = "127.0.0.1", port: int = 0):
        family = socket.AF_INET6 if ":" in host else socket.AF_INET
        self.listener = socket.create_server((host, port), family=family, backlog=64)
        self.listener.setblocking(False)
        self.server_address = self.listener.getsockname()
        self.selector = selectors.DefaultSelector()
        self.selector.register(self.listener, selectors.EVENT_READ)
        self.clients: dict[socket.socket, _Client] = {}
        self._stop = threading.Event()
        self._wake_r, self._wake_w = socket.socketpair()
        self._wake_r.setblocking(False)
        self.selector.register(self._wake_r, selectors.EVENT_READ)
        self._dirty: set[_Client] = set()
        self.frames = 0  # CAN frames received from clients
        self.rejected: collections.Counter[str] = collections.Counter()  # clients dropped, by why
        self._told = 0.0  # when a drop was last written to stderr (at most once a second)

    @property
    def rejected_total(self) -> int:
        """Clients dropped for what they sent or did not do."""
        return sum(self.rejected.values())

    @property
    def url(self) -> str:
        host, port = self.server_address[:2]
        return f"ws://[{host}]:{port}/" if ":" in host else f"ws://{host}:{port}/"

    # -- the loop -----------------------------------------------------------------------------------
    def serve_forever(self) -> None:
        try:
            while not self._stop.is_set():
                for key, ready in self.selector.select(self._next_timeout()):
                    if key.fileobj is self.listener:
                        self._accept()
                    elif key.fileobj is self._wake_r:
                        self._wake_r.recv(64)
                    else:
                        client = self.clients.get(key.fileobj)  # type: ignore[call-overload]
                        if client is None:
                            continue
                        if ready & selectors.EVENT_READ:
                            self._read(client)
                        if ready & selectors.EVENT_WRITE and client.sock in self.clients:
                            self._dirty.add(client)
                self._run_periodic()
                self._expire_handshakes()
                self._flush()
        finally:
            for client in list(self.clients.values()):
                self._drop(client)
            self.selector.close()
            self.listener.close()
            self._wake_r.close()
            self._wake_w.close()

    def shutdown(self) -> None:
        self._stop.set()
        with contextlib.suppress(OSError):
            self._wake_w.send(b"x")

    def _accept(self) -> None:
        try:
            sock, _ = self.listener.accept()
        except OSError:
            return
        if len(self.clients) >= MAX_CLIENTS:
            self._reject("too many clients")
            sock.close()
            return
        sock.setblocking(False)
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.clients[sock] = _Client(sock)
        self.selector.register(sock, selectors.EVENT_READ)

    def _reject(self, why: str, client: _Client | None = None, detail: str = "") -> None:
        """Count a client refused or dropped (and drop it); one line on stderr at most once a second."""
        self.rejected[why] += 1  # counted before the connection closes: what the peer sees comes after
        if client is not None:
            self._drop(client)
        now = time.monotonic()
        if now - self._told >= 1.0:
            self._told = now
            print(
                f"local bus: dropped a client ({why}{': ' + detail if detail else ''}); "
                f"{self.rejected_total} dropped so far",
                file=sys.stderr,
                flush=True,
            )

    def _expire_handshakes(self) -> None:
        now = time.monotonic()
        for client in [c for c in self.clients.values() if not c.open]:
            if now - client.since > HANDSHAKE_TIMEOUT_S:
                self._reject("no handshake", client)

    def _read(self, client: _Client) -> None:
        try:
            chunk = client.sock.recv(1 << 16)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            chunk = b""
        if not chunk:
            self._drop(client)
            return
        client.inbuf += chunk
        try:
            if not client.upgraded:
                self._handshake(client)
            while client.upgraded and client.sock in self.clients:
                frame = ws.take(client.inbuf)
                if frame is None:
                    break
                self._on_message(client, *frame)
        except _NOT_THE_PROTOCOL as exc:  # not the protocol: this client goes, the bus goes on
            detail = str(exc).splitlines()[0][:100] if str(exc) else type(exc).__name__
            self._reject("not the protocol", client, detail)

    def _handshake(self, client: _Client) -> None:
        end = client.inbuf.find(b"\r\n\r\n")
        if end < 0:
            if len(client.inbuf) > MAX_HANDSHAKE:
                raise ws.ProtocolError("handshake too long")
            return
        lines = bytes(client.inbuf[:end]).decode("latin-1").split("\r\n")
        del client.inbuf[: end + 4]
        headers = {k.strip().lower(): v.strip() for k, _, v in (ln.partition(":") for ln in lines[1:])}
        if headers.get("upgrade", "").lower() != "websocket" or "sec-websocket-key" not in headers:
            body = (
                b"dctsim local bus: connect with python-can, interface dctsim (or remote), channel ws://...\n"
            )
            self._write(
                client, b"HTTP/1.1 426 Upgrade Required\r\nContent-Length: %d\r\n\r\n%s" % (len(body), body)
            )
            self._flush()
            raise ws.ProtocolError("not a WebSocket request")
        offered = [p.strip() for p in headers.get("sec-websocket-protocol", "can.json.v1").split(",")]
        name = "can.binary+json.v1" if "can.binary+json.v1" in offered else "can.json.v1"
        client.binary = name == "can.binary+json.v1"
        client.upgraded = True
        reply = (
            "HTTP/1.1 101 Switching Protocols\r\nUpgrade: WebSocket\r\nConnection: Upgrade\r\n"
            f"Sec-WebSocket-Accept: {ws.accept_key(headers['sec-websocket-key'])}\r\n"
            f"Sec-WebSocket-Protocol: {name}\r\n\r\n"
        )
        self._write(client, reply.encode("latin-1"))

    def _on_message(self, client: _Client, opcode: int, payload: bytes) -> None:
        if opcode == ws.BINARY:
            if not client.open or not payload:
                return
            if payload[0] == ws.BATCH_MESSAGE_TYPE:
                self._forward(client, [events.check_body(b) for b in ws.unbatch(payload)])
            else:
                self._forward(client, [events.check_body(payload)])
            return
        if opcode == ws.PING:
            self._write(client, ws.build(ws.PONG, payload))
            return
        if opcode == ws.CLOSE:
            self._write(client, ws.build(ws.CLOSE, payload[:2]))
            self._flush()
            self._drop(client)
            return
        if opcode != ws.TEXT:
            return
        event = json.loads(payload)
        if not isinstance(event, dict):
            raise ws.ProtocolError("an event that is not a JSON object")
        kind, given = event.get("type"), event.get("payload")
        if kind == "bus_request":
            client.open = True
            self._event(client, "bus_response", {"channel_info": CHANNEL_INFO})
        elif kind == "message" and client.open:
            self._forward(client, [events.frame_body(given)])
        elif kind == "filters":
            client.set_filters(events.filters(given))
        elif kind == "batches":
            client.batches = given is True
        elif kind == "periodic_start" and client.open:
            arbitration_id, period, duration, body = events.periodic(given)
            if arbitration_id not in client.periodic and len(client.periodic) >= events.MAX_PERIODIC:
                raise ws.ProtocolError(f"more than {events.MAX_PERIODIC} cyclic sends")
            now = time.monotonic()
            end = None if duration is None else now + duration
            client.periodic[arbitration_id] = [period, now, end, body]
        elif kind == "periodic_stop":
            client.periodic.pop(events.stopped_id(given), None)

    def _event(self, client: _Client, kind: str, payload: Any) -> None:
        self._write(client, ws.build(ws.TEXT, json.dumps({"type": kind, "payload": payload}).encode()))

    # -- the bus ----------------------------------------------------------------------------------------
    def _forward(self, sender: _Client, bodies: list[bytes]) -> None:
        """CAN frames from ``sender`` to every other open client that wants them, stamped on arrival (as
        python-can's virtual bus stamps a frame it carries); frames that came as one batch go to a client
        that takes batches as one."""
        self.frames += len(bodies)
        now = time.time()
        stamped = []
        for body in bodies:
            _, arbitration_id, dlc, flags = ws.CAN_HEADER.unpack_from(body, 1)
            head = ws.CAN_HEADER.pack(now, arbitration_id, dlc, flags)
            stamped.append((arbitration_id, bool(flags & ws.IS_EXTENDED_ID), b"\x01" + head + body[15:]))
        for client in self.clients.values():
            if client is sender or not client.open:
                continue
            wanted = [b for i, ext, b in stamped if client.wants(i, ext)]
            if not wanted:
                continue
            if client.batches and len(wanted) > 1:
                self._write(client, ws.build(ws.BINARY, ws.batch(wanted)))
            elif client.binary:
                self._write(client, b"".join(ws.build(ws.BINARY, b) for b in wanted))
            else:
                self._write(client, b"".join(ws.build(ws.TEXT, events.as_json(b)) for b in wanted))

    def _write(self, client: _Client, data: bytes) -> None:
        client.outbuf += data
        self._dirty.add(client)

    def _flush(self) -> None:
        """Write what each client is owed: one send per client per pass of the loop."""
        for client in list(self._dirty):
            if client.sock not in self.clients:
                continue
            try:
                sent = client.sock.send(client.outbuf) if client.outbuf else 0
            except (BlockingIOError, InterruptedError):
                sent = 0
            except OSError:
                self._drop(client)
                continue
            del client.outbuf[:sent]
            if len(client.outbuf) > MAX_BACKLOG:
                self._reject("not reading", client)  # a client that stopped reading cannot hold the bus up
                continue
            writing = bool(client.outbuf)
            if writing != client.writing:  # a system call only when the interest changes
                client.writing = writing
                self.selector.modify(client.sock, selectors.EVENT_READ | (selectors.EVENT_WRITE * writing))
        self._dirty = {c for c in self._dirty if c.outbuf and c.sock in self.clients}

    def _drop(self, client: _Client) -> None:
        if self.clients.pop(client.sock, None) is None:
            return
        self._dirty.discard(client)
        with contextlib.suppress(KeyError, ValueError):
            self.selector.unregister(client.sock)
        client.sock.close()

    # -- server-side cyclic sends (python-can-remote's periodic_start) ------------------------------------
    def _next_timeout(self) -> float:
        due = [p[1] for c in self.clients.values() for p in c.periodic.values()]
        return max(0.0, min(due) - time.monotonic()) if due else 0.5

    def _run_periodic(self) -> None:
        now = time.monotonic()
        for client in list(self.clients.values()):
            for arbitration_id, task in list(client.periodic.items()):
                period, due, end, body = task
                if end is not None and now >= end:
                    del client.periodic[arbitration_id]
                elif now >= due:
                    self._forward(client, [body])
                    task[1] = max(due + period, now - period)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m dctsim.scenarios.transport.localbus")
    ap.add_argument("--host", default="127.0.0.1")
    ap.add_argument("--port", type=int, default=0)
    ap.add_argument("--allow-remote", action="store_true")
    args = ap.parse_args(argv)
    die_with_parent()
    if not 0 <= args.port <= 65535:
        print(f"error: local bus: --port {args.port}: a TCP port is 0 (a free one) to 65535", file=sys.stderr)
        return 2
    if not is_loopback(args.host):
        if not args.allow_remote:
            print(
                f"error: local bus: --host {args.host} is not a loopback address; binding it makes the bus "
                f"reachable from other hosts and needs --allow-remote",
                file=sys.stderr,
            )
            return 2
        print(
            f"warning: local bus bound to {args.host}: reachable from other hosts, no authentication",
            file=sys.stderr,
            flush=True,
        )
    try:
        server = BusServer(args.host, args.port)
    except OSError as exc:
        print(
            f"error: local bus: cannot bind {args.host}:{args.port}: {exc.strerror or exc}", file=sys.stderr
        )
        return 2
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: server.shutdown())
    print(f"BUS {server.url}", flush=True)
    server.serve_forever()
    return 0


if __name__ == "__main__":
    sys.exit(main())
