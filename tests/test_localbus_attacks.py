"""The local bus server against a client that does not keep to its protocol: any JSON event, any value, any
binary body, connections that never finish their handshake, too many connections, cyclic sends that would
flood. A bad client is dropped or its event refused and counted; the server lives and the well-formed
clients keep every frame, in order."""

from __future__ import annotations

import json
import os
import random
import socket
import time

import can
import pytest

from dctsim.scenarios.transport import localbus
from dctsim.scenarios.transport import wsframe as ws
from dctsim.scenarios.transport.bus import open_bus


class RawClient:
    """A WebSocket client that sends whatever it is given (masked, as a client must)."""

    def __init__(self, address: tuple, handshake: bool = True):
        self.sock = socket.create_connection(address[:2], timeout=5)
        if handshake:
            key = "dGhlIHNhbXBsZSBub25jZQ=="
            self.sock.sendall(
                b"GET / HTTP/1.1\r\nHost: x\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
                b"Sec-WebSocket-Key: " + key.encode() + b"\r\nSec-WebSocket-Protocol: can.json.v1\r\n\r\n"
            )
            reply = b""
            while b"\r\n\r\n" not in reply:
                chunk = self.sock.recv(4096)
                assert chunk, "the server closed the connection during the handshake"
                reply += chunk
            assert reply.startswith(b"HTTP/1.1 101")

    def text(self, payload: bytes | str) -> bool:
        """Send one text message; False if the server has closed the connection."""
        data = payload.encode() if isinstance(payload, str) else payload
        return self._send(ws.build(ws.TEXT, data, masked=True))

    def binary(self, payload: bytes) -> bool:
        return self._send(ws.build(ws.BINARY, payload, masked=True))

    def _send(self, data: bytes) -> bool:
        try:
            self.sock.sendall(data)
            return True
        except OSError:
            return False

    def closed(self, timeout: float = 5.0) -> bool:
        """True once the server has closed this connection (what it sends before is read and thrown away)."""
        self.sock.settimeout(timeout)
        try:
            while self.sock.recv(1 << 16):
                pass
            return True
        except TimeoutError:
            return False
        except OSError:
            return True

    def close(self) -> None:
        self.sock.close()


HOSTILE_NUMBERS = (
    "-1",
    "4294967296",
    "18446744073709551616",
    "1" + "0" * 400,
    "1e400",
    "-1e400",
    "NaN",
    "Infinity",
    "0.5",
    "300",
    "536870912",
    "2048",
    "true",
    "null",
    '"1"',
    "[]",
    "{}",
)


def _value(rng: random.Random, depth: int = 0) -> str:
    """A JSON value as text: mostly numbers at the edges, sometimes strings, lists, objects, deep nesting."""
    r = rng.random()
    if r < 0.55:
        return rng.choice(HOSTILE_NUMBERS)
    if r < 0.65:
        return str(rng.randrange(-(1 << 40), 1 << 40))
    if r < 0.72:
        return json.dumps("x" * rng.randrange(0, 50))
    if r < 0.8 and depth < 3:
        return "[" + ",".join(_value(rng, depth + 1) for _ in range(rng.randrange(0, 12))) + "]"
    if r < 0.85:
        n = rng.randrange(1, 2000)
        return "[" * n + "]" * n
    if r < 0.9:
        return str(rng.randrange(0, 8))
    return json.dumps(list(rng.randbytes(rng.choice((0, 8, 9, 64, 65, 300)))))


def _message(rng: random.Random) -> str:
    fields = {
        "arbitration_id": _value(rng),
        "data": _value(rng),
        "dlc": _value(rng),
        "timestamp": _value(rng),
        "is_extended_id": rng.choice(("true", "false", "1", "null", '"yes"')),
        "is_fd": rng.choice(("true", "false", "0")),
        "is_remote_frame": rng.choice(("false", "true")),
        "is_error_frame": rng.choice(("false", "false", "true")),
    }
    keep = [k for k in fields if rng.random() < 0.85]
    return "{" + ",".join(f'"{k}":{fields[k]}' for k in keep) + "}"


def _event(rng: random.Random) -> bytes:
    """One hostile protocol message (text), drawn from the protocol's own event kinds and beyond."""
    kind = rng.choice(
        (
            "message",
            "message",
            "message",
            "periodic_start",
            "periodic_stop",
            "filters",
            "batches",
            "bus_request",
            "nonsense",
            "raw",
            "deep",
        )
    )
    if kind == "raw":
        return rng.randbytes(rng.randrange(0, 200))
    if kind == "deep":
        return b"[" * rng.choice((1000, 60_000))
    if kind == "message":
        body = _message(rng)
    elif kind == "periodic_start":
        period = rng.choice(("0", "-1", "NaN", "1e-9", "1e400", "0.001", "null"))
        duration = rng.choice(("null", "NaN", "-5", "1e400", "0.01", '"x"'))
        body = f'{{"msg":{_message(rng)},"period":{period},"duration":{duration}}}'
    elif kind == "periodic_stop":
        body = _value(rng)
    elif kind == "filters":
        one = f'{{"can_id":{_value(rng)},"can_mask":{_value(rng)}}}'
        body = rng.choice(("null", "[]", _value(rng), f"[{one}]"))
    else:
        body = _value(rng)
    kind_text = json.dumps(kind) if rng.random() < 0.95 else _value(rng)
    return f'{{"type":{kind_text},"payload":{body}}}'.encode()


def _binary(rng: random.Random) -> bytes:
    """One hostile binary message: a type-1 frame with any header, a batch of anything, or noise."""
    r = rng.random()
    if r < 0.5:
        head = ws.CAN_HEADER.pack(
            rng.choice((0.0, float("nan"), float("inf"))),
            rng.choice((0, 0x7FF, 0x800, 0x1FFFFFFF, 0x20000000, 0xFFFFFFFF, rng.randrange(1 << 32))),
            rng.randrange(256),
            rng.randrange(256),
        )
        return b"\x01" + head + rng.randbytes(rng.choice((0, 8, 9, 64, 65, 1000)))
    if r < 0.8:
        return b"\x02" + rng.randbytes(rng.randrange(0, 300))
    return rng.randbytes(rng.randrange(0, 100))


def test_a_seeded_fuzz_of_ten_thousand_protocol_messages_leaves_the_server_up_and_good_frames_whole(server):
    """10 000 hostile messages on one connection after another (a dropped client reconnects), while a
    well-formed sender sends numbered frames that a well-formed listener filters for: every one arrives, in
    order, and the server answers a new client at the end."""
    rng = random.Random(20261222)
    good = open_bus(server.url)
    listener = open_bus(server.url, can_filters=[{"can_id": 0x7E5, "can_mask": 0x7FF, "extended": False}])
    sent = 0
    drops = 0
    raw = RawClient(server.server_address)
    raw.text('{"type":"bus_request","payload":{}}')
    try:
        for k in range(10_000):
            message = _event(rng) if rng.random() < 0.7 else None
            ok = raw.text(message) if message is not None else raw.binary(_binary(rng))
            if not ok:
                drops += 1
                raw.close()
                raw = RawClient(server.server_address)
                raw.text('{"type":"bus_request","payload":{}}')
            if k % 20 == 0:
                good.send(
                    can.Message(
                        arbitration_id=0x7E5, data=b"GOOD" + sent.to_bytes(4, "little"), is_extended_id=False
                    )
                )
                sent += 1
        got: list[int] = []
        deadline = time.monotonic() + 20
        while len(got) < sent and time.monotonic() < deadline:
            msg = listener.recv(0.2)
            if msg is not None and bytes(msg.data[:4]) == b"GOOD":
                got.append(int.from_bytes(msg.data[4:8], "little"))
        assert got == list(range(sent))
        assert server.rejected_total > 0 and drops > 0  # the fuzz was refused, and said so
        late = open_bus(server.url)  # the server still answers
        good.send(can.Message(arbitration_id=0x7E5, data=b"GOOD\xff\xff\xff\xff", is_extended_id=False))
        assert listener.recv(5) is not None
        late.shutdown()
    finally:
        raw.close()
        good.shutdown()
        listener.shutdown()


@pytest.mark.parametrize(
    "event",
    [
        '{"type":"message","payload":{"arbitration_id":4294967296,"data":[1]}}',
        '{"type":"message","payload":{"arbitration_id":-1,"data":[1]}}',
        '{"type":"message","payload":{"arbitration_id":1,"data":[1],"timestamp":1e400}}',
        '{"type":"message","payload":{"arbitration_id":1,"data":[1],"dlc":300}}',
        '{"type":"message","payload":{"arbitration_id":1,"data":1000000000}}',
        "[" * 60_000,
        '{"type":"periodic_start","payload":{"msg":{"arbitration_id":4294967296,"data":[]},"period":0.1}}',
        '{"type":"periodic_start","payload":{"msg":{"arbitration_id":1,"data":[]},"period":0}}',
        '{"type":"periodic_start","payload":{"msg":{"arbitration_id":1,"data":[]},"period":NaN}}',
        '{"type":"periodic_stop","payload":1e400}',
        '{"type":"filters","payload":[{"can_id":1e400,"can_mask":1}]}',
    ],
    ids=[
        "id-2^32",
        "id-negative",
        "timestamp-1e400",
        "dlc-300",
        "data-huge-int",
        "deep-nesting",
        "periodic-bad-id",
        "periodic-period-0",
        "periodic-period-nan",
        "stop-1e400",
        "filter-1e400",
    ],
)
def test_one_bad_event_drops_its_client_and_the_bus_goes_on(server, event):
    a, b = open_bus(server.url), open_bus(server.url)
    raw = RawClient(server.server_address)
    try:
        raw.text('{"type":"bus_request","payload":{}}')
        raw.text(event)
        assert raw.closed()
        a.send(can.Message(arbitration_id=0x10, data=b"\x01", is_extended_id=False))
        assert b.recv(5).arbitration_id == 0x10
        assert server.rejected_total == 1
    finally:
        raw.close()
        a.shutdown()
        b.shutdown()


def test_a_connection_that_never_finishes_its_handshake_is_closed(server, monkeypatch):
    monkeypatch.setattr(localbus, "HANDSHAKE_TIMEOUT_S", 0.3)
    raw = RawClient(server.server_address, handshake=False)
    try:
        raw.sock.sendall(b"GET / HTTP/1.1\r\n")  # and nothing more
        assert raw.closed(timeout=5)
        assert server.rejected.get("no handshake") == 1
    finally:
        raw.close()


def test_connections_beyond_the_cap_are_refused_and_those_within_it_are_served(server, monkeypatch):
    monkeypatch.setattr(localbus, "MAX_CLIENTS", 4)
    held = [open_bus(server.url) for _ in range(4)]
    try:
        extra = RawClient(server.server_address, handshake=False)
        assert extra.closed()
        extra.close()
        assert server.rejected.get("too many clients") == 1
        held[0].send(can.Message(arbitration_id=0x11, data=b"", is_extended_id=False))
        assert held[1].recv(5).arbitration_id == 0x11
    finally:
        for bus in held:
            bus.shutdown()


def test_a_cyclic_send_faster_than_a_millisecond_is_refused_and_a_valid_one_runs(server):
    listener = open_bus(server.url)
    raw = RawClient(server.server_address)
    try:
        raw.text('{"type":"bus_request","payload":{}}')
        msg = '{"arbitration_id":18,"data":[1,2],"is_extended_id":false}'
        raw.text(f'{{"type":"periodic_start","payload":{{"msg":{msg},"period":0.01,"duration":0.2}}}}')
        got = []
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline and len(got) < 5:
            m = listener.recv(0.5)
            if m is not None:
                got.append(m.arbitration_id)
        assert got == [18] * 5
        raw.text(f'{{"type":"periodic_start","payload":{{"msg":{msg},"period":0.00001}}}}')
        assert raw.closed()
        assert server.rejected_total == 1
    finally:
        raw.close()
        listener.shutdown()


def test_a_client_that_stops_reading_is_dropped_before_it_pins_much_memory(server, monkeypatch):
    monkeypatch.setattr(localbus, "MAX_BACKLOG", 256 << 10)
    sleeper = RawClient(server.server_address)
    sleeper.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    sleeper.text('{"type":"bus_request","payload":{}}')
    sender = open_bus(server.url)
    try:
        frame = can.Message(arbitration_id=0x123, data=os.urandom(8), is_extended_id=False)
        deadline = time.monotonic() + 20
        while len(server.clients) > 1 and time.monotonic() < deadline:
            sender.send_batch([frame] * 200)
        assert len(server.clients) == 1
        assert server.rejected.get("not reading") == 1
    finally:
        sleeper.close()
        sender.shutdown()
