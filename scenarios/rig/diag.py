"""``rig.diag``: a udsoncan client whose connection is the rig — a diagnostic tester on the rig's bus, in
lockstep as in real time.

The tester's ISO-TP layer is can-isotp's (``TransportLayerLogic``, physical addressing 0x7E1 → 0x7E9,
padded to 8 bytes). Its frames go out with the rig's next tick as the test's own; while the client waits for
a response the connection steps the rig, a tick at a time, and hands the TCU's frames to ISO-TP — so a
request costs simulated time, as on a real bus, and its timeouts are counted in it.
"""

from __future__ import annotations

from typing import Any, cast

import isotp
import udsoncan
from udsoncan.client import Client
from udsoncan.configs import ClientConfig
from udsoncan.connections import BaseConnection

from dctsim.ecu.diag import security_key
from dctsim.ecu.diag.tester import tester_data_identifiers

TESTER_PARAMS = {
    "stmin": 0,
    "blocksize": 0,
    "tx_padding": 0xCC,
    "tx_data_min_length": 8,
    "blocking_send": False,
}


class RigConnection(BaseConnection):
    """A udsoncan connection that is a tester on ``rig``'s bus; ``wait_frame`` steps the rig."""

    def __init__(self, rig: Any):
        super().__init__("dctsim rig")
        self.rig = rig
        self._opened = False
        self._inbox: list[isotp.CanMessage] = []
        self._seen = rig.count("TCU_DiagResponse")
        self.layer = isotp.TransportLayerLogic(
            self._read,
            self._write,
            isotp.Address(isotp.AddressingMode.Normal_11bits, txid=0x7E1, rxid=0x7E9),
            params=TESTER_PARAMS,
        )

    def _read(self, timeout: float = 0.0) -> isotp.CanMessage | None:
        return self._inbox.pop(0) if self._inbox else None

    def _write(self, msg: isotp.CanMessage) -> None:
        self.rig.send_frame("TST_DiagRequest", bytes(msg.data))

    def _pump(self) -> None:
        """Hand the TCU's new response frames to ISO-TP and let it send what it has."""
        for data in self.rig.payloads_since("TCU_DiagResponse", self._seen):
            self._inbox.append(isotp.CanMessage(arbitration_id=0x7E9, data=data, dlc=len(data)))
        self._seen = self.rig.count("TCU_DiagResponse")
        self.layer.process()

    def open(self) -> RigConnection:
        self._opened = True
        return self

    def close(self) -> None:
        self._opened = False

    def is_open(self) -> bool:
        return self._opened

    def empty_rxqueue(self) -> None:
        self._seen = self.rig.count("TCU_DiagResponse")
        self._inbox.clear()
        while self.layer.available():
            self.layer.recv()

    def specific_send(self, payload: bytes, timeout: float | None = None) -> None:
        self.layer.send(payload)
        self._pump()

    def specific_wait_frame(self, timeout: float | None = None) -> bytes | None:
        """Step the rig until a whole response is there, at most ``timeout`` s of simulated time."""
        ticks = max(1, round((timeout if timeout is not None else 1.0) / self.rig.period))
        for _ in range(ticks):
            self._pump()
            if self.layer.available():
                return bytes(self.layer.recv() or b"")
            self.rig.step(self.rig.period * 1e3)
        self._pump()
        if self.layer.available():
            return bytes(self.layer.recv() or b"")
        return None


def rig_client(rig: Any) -> Client:
    """An opened udsoncan client on ``rig``, configured for the TCU's identifiers and records."""
    settings: dict[str, Any] = dict(udsoncan.configs.default_client_config)
    settings.update(
        data_identifiers=tester_data_identifiers(),
        request_timeout=5.0,
        p2_timeout=1.0,
        p2_star_timeout=5.0,
        use_server_timing=False,
        dtc_snapshot_did_size=2,
        extended_data_size=1,
        security_algo=_security_algo,
    )
    config = cast(ClientConfig, settings)
    client = Client(RigConnection(rig), config=config)
    client.open()
    return client


def _security_algo(level: int, seed: bytes, params: Any = None) -> bytes:
    return security_key(int.from_bytes(seed, "big")).to_bytes(4, "big")
