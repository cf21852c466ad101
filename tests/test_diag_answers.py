"""``dctsim diag`` against a TCU that answers what it should not: an answer cut short, another service's, a
DID it was not asked for, noise. Each is one line and exit 1 — the tester's input was good, the answer
not — never a traceback."""

from __future__ import annotations

import subprocess
import sys
import threading

import isotp
import pytest

from dctsim.scenarios.run.supervisor import LocalBusServer
from dctsim.scenarios.transport.bus import open_bus

ANSWERS = {
    "cut short": bytes([0x62, 0xF1]),
    "another service": bytes([0x50, 0x01, 0x00, 0x32, 0x01, 0xF4]),
    "another DID": bytes([0x62, 0xF1, 0x90]) + b"dctsim-tcu 1.0",
    "a short NRC": bytes([0x7F, 0x22]),
    "noise": bytes([0xFF, 0x00, 0x13, 0x37]),
    "a DTC list cut mid-record": bytes([0x59, 0x02, 0x7F, 0x17, 0x12]),
}


class FakeTcu:
    """Answers every request on 0x7E1 with one fixed payload (ISO-TP, 0x7E9)."""

    def __init__(self, url: str, answer: bytes):
        self.bus = open_bus(url)
        address = isotp.Address(isotp.AddressingMode.Normal_11bits, txid=0x7E9, rxid=0x7E1)
        self.stack = isotp.CanStack(
            self.bus, address=address, params={"tx_padding": 0xCC, "tx_data_min_length": 8}
        )
        self.answer = answer
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._serve, daemon=True)
        self.thread.start()

    def _serve(self) -> None:
        while not self.stop.is_set():
            self.stack.process()
            if self.stack.available():
                self.stack.recv()
                self.stack.send(self.answer)
            self.stop.wait(0.001)

    def close(self) -> None:
        self.stop.set()
        self.thread.join(5)
        self.bus.shutdown()


@pytest.mark.parametrize("what", [["read", "0xF189"], ["dtc", "--mask", "0x08"]], ids=["read", "dtc"])
@pytest.mark.parametrize("answer", ANSWERS.values(), ids=ANSWERS.keys())
def test_a_malformed_answer_is_one_line_and_exit_1(answer, what):
    server = LocalBusServer()
    tcu = FakeTcu(server.url, answer)
    try:
        proc = subprocess.run(
            [sys.executable, "-m", "dctsim", "diag", "--bus", server.url, "--timeout", "1", *what],
            capture_output=True,
            text=True,
            timeout=60,
        )
    finally:
        tcu.close()
        server.stop()
    assert proc.returncode == 1, (proc.returncode, proc.stderr)
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr
