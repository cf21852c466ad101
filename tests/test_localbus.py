"""The local bus server: python-can-remote's protocol, one order for every frame, filters applied at the
server, and a client that misbehaves dropped without stopping the bus."""

from __future__ import annotations

import socket
import time

import can

from dctsim.scenarios.transport import wsframe
from dctsim.scenarios.transport.bus import open_bus


def _frame(arbitration_id: int, data: bytes = b"\x01") -> can.Message:
    return can.Message(arbitration_id=arbitration_id, data=data, is_extended_id=False)


def _drain(bus: can.BusABC, n: int, timeout: float = 5.0) -> list[can.Message]:
    got: list[can.Message] = []
    deadline = time.monotonic() + timeout
    while len(got) < n and time.monotonic() < deadline:
        msg = bus.recv(0.2)
        if msg is not None:
            got.append(msg)
    return got


def test_frames_from_two_senders_reach_every_other_client_in_the_one_order_the_server_saw(server):
    a, b, listener = (open_bus(server.url) for _ in range(3))
    try:
        for k in range(200):
            (a if k % 2 else b).send(_frame(0x100 + k % 2, k.to_bytes(2, "little")))
            if k % 2:
                time.sleep(0)
        got = _drain(listener, 200)
        assert len(got) == 200
        per_sender = {0x100: [], 0x101: []}
        for msg in got:
            per_sender[msg.arbitration_id].append(int.from_bytes(msg.data, "little"))
        assert per_sender[0x100] == list(range(0, 200, 2))  # each sender's frames in the order sent
        assert per_sender[0x101] == list(range(1, 200, 2))
        assert a.recv(0.2).arbitration_id == 0x100  # a sender does not get its own frames back
        stamps = [m.timestamp for m in got]
        assert stamps == sorted(stamps) and abs(stamps[-1] - time.time()) < 60  # stamped on arrival
    finally:
        for bus in (a, b, listener):
            bus.shutdown()


def test_a_clients_filters_are_applied_at_the_server_so_it_is_never_sent_what_it_does_not_want(server):
    sender, wants_one = open_bus(server.url), open_bus(server.url)
    try:
        wants_one.set_filters([{"can_id": 0x200, "can_mask": 0x7FF, "extended": False}])
        time.sleep(0.1)  # the filters reach the server before the frames do (another connection)
        for k in range(50):
            sender.send(_frame(0x200 if k % 10 == 0 else 0x300))
        got = _drain(wants_one, 5)
        assert [m.arbitration_id for m in got] == [0x200] * 5
        assert wants_one.recv(0.2) is None
        # the server sent nothing else: the client's socket holds no further frame
        assert not wants_one.remote_protocol._ws._inbuf
    finally:
        sender.shutdown()
        wants_one.shutdown()


def test_python_can_remotes_own_client_json_and_binary_works_on_the_server(server):
    from can_remote.protocol import RemoteProtocolBase
    from can_remote.websocket import WebSocket

    stock = can.Bus(server.url, interface="remote")  # python-can-remote's own client (binary protocol)
    ours = open_bus(server.url)
    ws = WebSocket(server.url, ["can.json.v1"])  # a JSON-only client
    json_client = RemoteProtocolBase(ws)
    json_client.send("bus_request", {"config": {}})
    try:
        assert json_client.recv(5)["type"] == "bus_response"
        time.sleep(0.1)
        ours.send(_frame(0x321, b"\x01\x02\x03"))
        msg = stock.recv(5)
        assert (msg.arbitration_id, bytes(msg.data)) == (0x321, b"\x01\x02\x03")
        event = json_client.recv(5)
        assert (event.arbitration_id, bytes(event.data)) == (0x321, b"\x01\x02\x03")
        json_client.send_msg(_frame(0x322, b"\x09"))  # a JSON message event, to the binary clients
        assert bytes(ours.recv(5).data) == b"\x09"
        # python-can-remote's server-side cyclic send
        task = stock.send_periodic(_frame(0x330, b"\x07"), 0.01)
        got = [m for m in _drain(ours, 30) if m.arbitration_id == 0x330]
        task.stop()
        assert len(got) >= 5
    finally:
        stock.shutdown()
        ours.shutdown()
        ws.close()


def test_a_client_speaking_something_else_is_dropped_and_the_bus_goes_on(server):
    a, b = open_bus(server.url), open_bus(server.url)
    try:
        with socket.create_connection(server.server_address[:2], timeout=5) as http:
            http.sendall(b"GET / HTTP/1.1\r\nHost: x\r\n\r\n")
            assert http.recv(4096).startswith(b"HTTP/1.1 426")
        with socket.create_connection(server.server_address[:2], timeout=5) as raw:
            raw.sendall(b"\x00" * 5000 + b"\r\n\r\n")  # not a request at all
            raw.sendall(wsframe.build(wsframe.BINARY, b"\xff" * 10, masked=True))
        a.send(_frame(0x10))
        assert b.recv(5).arbitration_id == 0x10
        deadline = time.monotonic() + 5
        while len(server.clients) > 2 and time.monotonic() < deadline:
            time.sleep(0.02)
        assert len(server.clients) == 2
    finally:
        a.shutdown()
        b.shutdown()


def test_websocket_masking_round_trips_any_payload():
    for n in (0, 1, 3, 4, 5, 125, 126, 300, 70_000 // 2):
        payload = bytes(range(256)) * (n // 256) + bytes(range(n % 256))
        buf = bytearray(wsframe.build(wsframe.BINARY, payload, masked=True))
        assert wsframe.take(buf[:-1] if n else bytearray(buf[:1])) is None  # not whole yet
        assert wsframe.take(buf) == (wsframe.BINARY, payload) and not buf


def test_a_batch_reaches_a_client_that_takes_batches_as_one_and_others_frame_by_frame(server):
    sender, ours = open_bus(server.url), open_bus(server.url)
    stock = can.Bus(server.url, interface="remote")
    try:
        time.sleep(0.1)
        frames = [_frame(0x100 + k, bytes([k])) for k in range(5)]
        sender.send_batch(frames)
        got = _drain(ours, 5)
        assert [(m.arbitration_id, bytes(m.data)) for m in got] == [(0x100 + k, bytes([k])) for k in range(5)]
        assert len({m.timestamp for m in got}) == 1  # one arrival
        stock_got = _drain(stock, 5)
        assert [m.arbitration_id for m in stock_got] == [0x100 + k for k in range(5)]
    finally:
        sender.shutdown()
        ours.shutdown()
        stock.shutdown()


def test_the_lockstep_hub_forwards_each_nodes_frames_to_the_others_and_to_its_time_master(tmp_path):
    from dctsim.scenarios.transport.hub import Hub

    hub = Hub(tmp_path / "bus.sock")
    a, b = open_bus(hub.spec), open_bus(hub.spec)
    try:
        b.set_filters([{"can_id": 0x100, "can_mask": 0x7FF, "extended": False}])
        assert hub.recv(0.2) is None  # (accepting the two, reading b's filters)
        hub.send(_frame(0x1, b"\x00"))  # the master's tick: both nodes get it
        assert a.recv(2).arbitration_id == 0x1
        a.send_batch([_frame(0x100, b"\x01"), _frame(0x200, b"\x02")])
        got = [hub.recv(2), hub.recv(2)]
        assert [m.arbitration_id for m in got] == [0x100, 0x200]  # the master hears everything, in order
        assert b.recv(2).arbitration_id == 0x100 and b.recv(0.2) is None  # b only what it asked for
        assert a.recv(0.2) is None  # not its own
        a.shutdown()
        deadline = time.monotonic() + 5
        while len(hub.clients) > 1 and time.monotonic() < deadline:
            hub.recv(0.05)
        assert len(hub.clients) == 1  # a node that left is dropped; the hub goes on
        b.send(_frame(0x100, b"\x03"))
        assert hub.recv(2).data == b"\x03"
    finally:
        b.shutdown()
        hub.shutdown()
    assert not (tmp_path / "bus.sock").exists()
