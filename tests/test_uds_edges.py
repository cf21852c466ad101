"""The diagnostic transport at its edges: timers on the TCU's clock (a lockstep run with a tester is the same
whatever the wall clock does), malformed ISO-TP frames counted and told once a second, a tester that never
sends flow control, functional addressing as ISO 15765-2 and ISO 14229-1 have it, a response too long for
ISO-TP."""

from __future__ import annotations

import itertools
import logging
import random
import time

from dctsim.dbc import Decoded
from dctsim.ecu.diag.dtc import DtcMemory
from dctsim.ecu.diag.transport import FUNCTIONAL_ID, IsoTpServer
from dctsim.ecu.diag.uds import UdsServer


def _frame(data: bytes, functional: bool = False) -> Decoded:
    name = "TST_DiagFunctional" if functional else "TST_DiagRequest"
    return Decoded(name=name, signals={}, e2e_ok=None, counter=None, data=bytes(data).ljust(8, b"\xcc"))


def _server() -> tuple[IsoTpServer, UdsServer]:
    dids = {0xF189: lambda: b"dctsim 1.0" * 3, 0x0101: lambda: b"\x0c\x80"}
    uds = UdsServer(DtcMemory(), dids)
    return IsoTpServer(uds.handle), uds


def _long_response_ticks(stmin_ms: int, wall) -> list[int]:
    """Ticks at which the TCU sends each frame of a 30-byte response after a flow control of ``stmin``."""
    server, _ = _server()
    server.receive(_frame(b"\x03\x22\xf1\x89"))
    ticks = []
    for k in range(200):
        wall()
        if k == 3:
            server.receive(_frame(bytes([0x30, 0x00, stmin_ms])))  # FC: continue, no block limit, STmin
        for _name, data in server.step(k * 1e-3):
            ticks.append((k, data[0] >> 4))
    return ticks


def test_the_transports_timers_run_on_the_tcus_clock_not_the_walls(monkeypatch):
    rng = random.Random(7)
    real = time.perf_counter_ns
    skew = [0]

    def jumpy():
        return real() + skew[0]

    quiet = _long_response_ticks(5, lambda: None)
    monkeypatch.setattr(time, "perf_counter_ns", jumpy)

    def jump():
        skew[0] += rng.choice((0, 1, 50_000_000, 2_000_000_000))

    jumping = _long_response_ticks(5, jump)
    assert quiet == jumping
    cf_ticks = [k for k, kind in quiet if kind == 2]
    assert len(cf_ticks) == 4 and all(
        b - a == cf_ticks[1] - cf_ticks[0] >= 5 for a, b in itertools.pairwise(cf_ticks)
    )


def test_a_flood_of_malformed_iso_tp_frames_is_counted_and_told_at_most_once_a_second(caplog):
    server, _ = _server()
    with caplog.at_level(logging.WARNING):
        for k in range(10_000):
            server.receive(_frame(bytes([0x21 + k % 15]) + b"\x00" * 7))  # consecutive frames out of nowhere
            server.step(k * 1e-3)
    assert server.transport_errors == 10_000
    told = [r for r in caplog.records if "ISO-TP errors" in r.getMessage()]
    assert 1 <= len(told) <= 3  # the loop runs a few seconds at most
    assert not [r for r in caplog.records if r.name.startswith("isotp") or r.name == "dctsim.isotp"]


def test_a_tester_that_never_sends_flow_control_cannot_pile_responses_up():
    server, _ = _server()
    for k in range(100):
        server.receive(_frame(b"\x03\x22\xf1\x89"))  # each answer needs flow control, which never comes
        server.step(k * 1e-3)
    assert server.responses <= 5
    assert server.refused["response dropped (no flow control from the tester)"] >= 90
    assert server.layers[0x7E1].tx_queue.qsize() <= 4


def test_a_functional_request_gets_no_suppressed_negative_response_and_a_physical_one_does():
    server, _ = _server()
    server.receive(_frame(b"\x01\x23", functional=True))  # a service the TCU has not: NRC 0x11
    assert server.step(0.0) == []
    assert server.refused == {"negative response suppressed (functional request)": 1}
    server.receive(_frame(b"\x01\x23"))
    ((_, data),) = server.step(0.001)
    assert data[:4] == bytes([0x03, 0x7F, 0x23, 0x11])
    server.receive(_frame(b"\x02\x10\x01", functional=True))  # a positive answer still comes, physically
    ((_, data),) = server.step(0.002)
    assert data[1] == 0x50


def test_a_multi_frame_functional_request_is_refused_and_gets_no_flow_control():
    server, _ = _server()
    request = b"\x22" + b"\xf1\x89" * 10
    server.receive(_frame(bytes([0x10, len(request)]) + request[:6], functional=True))  # a first frame
    assert server.step(0.0) == []  # no flow control for it
    assert server.refused == {"functional frame other than a single frame": 1}
    assert FUNCTIONAL_ID == 0x7DF


def test_a_response_longer_than_iso_tp_carries_is_response_too_long():
    server, _ = _server()
    request = b"\x22" + b"\xf1\x89" * 200  # 200 times a 30-byte DID: 6 200 bytes of answer
    frames = [bytes([0x10 | len(request) >> 8, len(request) & 0xFF]) + request[:6]]
    rest = request[6:]
    seq = 1
    while rest:
        frames.append(bytes([0x20 | seq % 16]) + rest[:7])
        rest, seq = rest[7:], seq + 1
    server.receive(_frame(frames[0]))
    out = server.step(0.0)
    assert out and out[0][1][0] == 0x30  # flow control: send the rest
    sent = []
    for k, f in enumerate(frames[1:]):
        server.receive(_frame(f))
        sent += server.step((k + 1) * 1e-3)
    assert [d[:4] for _, d in sent] == [bytes([0x03, 0x7F, 0x22, 0x14])]
