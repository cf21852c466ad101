"""UDS requests over ISO-TP (ISO 15765-2, the ``can-isotp`` package's ``TransportLayerLogic``) on the DBC's
diagnostic messages, inside an ECU's fast task: frames received during a tick are taken at its start, a
complete request is answered in the same tick, a long response's consecutive frames go out as the
tester's flow control allows (in lockstep at its separation time in ticks, so runs stay deterministic).

Requests come on ``TST_DiagRequest`` (0x7E1, physical) and ``TST_DiagFunctional`` (0x7DF, functional,
single frames); responses go on ``TCU_DiagResponse`` (0x7E9), padded to 8 bytes with 0xCC.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable

import isotp

from dctsim.dbc import Decoded

PHYSICAL_ID, FUNCTIONAL_ID, RESPONSE_ID = 0x7E1, 0x7DF, 0x7E9
ISOTP_PARAMS = {
    "stmin": 0,
    "blocksize": 0,
    "tx_padding": 0xCC,
    "tx_data_min_length": 8,
    "rx_flowcontrol_timeout": 1000,
    "rx_consecutive_frame_timeout": 1000,
    "max_frame_size": 4095,
    "blocking_send": False,
    # the layer is stepped here (process() once a tick), never waits: can-isotp's default, time.sleep, is
    # only called by its parameter check, 1 ms each time (4 ms a TCU made)
    "wait_func": lambda seconds: None,
}


class IsoTpServer:
    """The diagnostic transport of one ECU: ``handle(request, t)`` gives a request's response bytes (None:
    none), as :meth:`~ecu.diag.uds.UdsServer.handle` does."""

    def __init__(self, handle: Callable[[bytes, float], bytes | None]):
        self.handle = handle
        self._rx: dict[int, deque[isotp.CanMessage]] = {PHYSICAL_ID: deque(), FUNCTIONAL_ID: deque()}
        self._tx: list[tuple[str, bytes]] = []
        self.layers = {
            rxid: isotp.TransportLayerLogic(
                self._reader(rxid),
                self._write,
                isotp.Address(isotp.AddressingMode.Normal_11bits, rxid=rxid, txid=RESPONSE_ID),
                error_handler=self._transport_error,
                params=ISOTP_PARAMS,
            )
            for rxid in (PHYSICAL_ID, FUNCTIONAL_ID)
        }
        self.transport_errors = 0
        self.responses = 0
        #: the layers were idle at the end of the last step and nothing has come since: a layer only changes
        #: state in our calls (its timers run in process()), so the next step has nothing to do either
        self._quiet = False

    def _reader(self, rxid: int) -> Callable[[float], isotp.CanMessage | None]:
        queue = self._rx[rxid]

        def read(timeout: float = 0.0) -> isotp.CanMessage | None:
            return queue.popleft() if queue else None

        return read

    def _write(self, msg: isotp.CanMessage) -> None:
        self._tx.append(("TCU_DiagResponse", bytes(msg.data)))

    def _transport_error(self, error: Exception) -> None:
        self.transport_errors += 1  # an ISO-TP frame out of sequence, a timeout: counted, never raised

    def receive(self, frame: Decoded) -> None:
        frame_id = PHYSICAL_ID if frame.name == "TST_DiagRequest" else FUNCTIONAL_ID
        self._rx[frame_id].append(
            isotp.CanMessage(arbitration_id=frame_id, data=frame.data, dlc=len(frame.data))
        )
        self._quiet = False

    def step(self, t: float) -> list[tuple[str, bytes]]:
        """Serve the requests complete at ``t`` (s); the frames to send."""
        physical = self.layers[PHYSICAL_ID]
        if self._quiet:
            return []
        if not any(self._rx.values()) and all(_idle(layer) for layer in self.layers.values()):
            self._quiet = True
            return []  # nothing came, nothing is on its way: no tick pays for ISO-TP
        for layer in self.layers.values():
            layer.process()
            while layer.available():
                request = layer.recv()
                response = self.handle(bytes(request), t) if request else None
                if response is not None:  # to a functional request too: physically, as ISO 14229 asks
                    physical.send(response)
                    self.responses += 1
        physical.process()
        out, self._tx = self._tx, []
        return out


def _idle(layer: isotp.TransportLayerLogic) -> bool:
    """The layer neither receives nor sends anything (its timers then have nothing to watch)."""
    return (
        layer.rx_state == layer.RxState.IDLE
        and layer.tx_state == layer.TxState.IDLE
        and layer.tx_queue.empty()
    )
