"""UDS requests over ISO-TP (ISO 15765-2, the ``can-isotp`` package's ``TransportLayerLogic``) on the DBC's
diagnostic messages, inside an ECU's fast task: frames received during a tick are taken at its start, a
complete request is answered in the same tick, a long response's consecutive frames go out as the
tester's flow control allows. The transport's timers (separation time, flow control and consecutive
frame timeouts) run on the ECU's own clock, not the wall's, so a lockstep run with a tester is the same
run to run.

Requests come on ``TST_DiagRequest`` (0x7E1, physical) and ``TST_DiagFunctional`` (0x7DF, functional:
single frames only, ISO 15765-2 §9.6.1); responses go on ``TCU_DiagResponse`` (0x7E9), padded to 8 bytes
with 0xCC. To a functional request the negative responses ISO 14229-1 §7.5 says to suppress (0x11, 0x12,
0x31, 0x7E, 0x7F) are not sent; a response longer than ISO-TP carries (4095 bytes) is ``responseTooLong``.
"""

from __future__ import annotations

import logging
import time
from collections import deque
from collections.abc import Callable

import isotp
from isotp.tools import Timer

from dctsim.dbc import Decoded

log = logging.getLogger("dctsim.ecu.diag")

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
    # can-isotp logs every transport error as a warning: here they are counted and told once a second
    "logger_name": "dctsim.isotp",
}
logging.getLogger("dctsim.isotp").disabled = True
#: ISO-TP's largest message without the escape sequence (a 12-bit length): a longer response is too long
MAX_RESPONSE = 4095
#: responses waiting for a tester's flow control beyond this are dropped (counted): one that never sends
#: flow control cannot make them pile up
MAX_PENDING_RESPONSES = 4
#: the NRCs ISO 14229-1 §7.5 says an ECU does not send to a functionally addressed request
SUPPRESSED_FUNCTIONAL_NRCS = frozenset({0x11, 0x12, 0x31, 0x7E, 0x7F})
RESPONSE_TOO_LONG = 0x14


class _ClockTimer(Timer):
    """can-isotp's timer on the ECU's clock (``clock()``: ns) instead of ``time.perf_counter_ns``."""

    start_time: int | None  # can-isotp's: when it was started, ns

    def __init__(self, timeout: float, clock: Callable[[], int]):
        self._clock = clock
        super().__init__(timeout)

    def start(self, timeout: float | None = None) -> None:
        if timeout is not None:
            self.set_timeout(timeout)
        self.start_time = self._clock()

    def elapsed_ns(self) -> int:
        return self._clock() - self.start_time if self.start_time is not None else 0

    def elapsed(self) -> float:
        return self.elapsed_ns() / 1e9


class _ClockedLayer(isotp.TransportLayerLogic):
    """can-isotp's transport layer with every timer on the ECU's clock."""

    timer_rx_fc: Timer  # can-isotp's: made anew at each start
    timer_rx_cf: Timer

    def __init__(self, *args, clock: Callable[[], int], **kwargs):
        self._clock = clock
        super().__init__(*args, **kwargs)
        self.timer_tx_stmin = _ClockTimer(0, clock)

    def load_params(self) -> None:
        super().load_params()
        self.timer_rx_fc = _ClockTimer(self.params.rx_flowcontrol_timeout / 1000, self._clock)
        self.timer_rx_cf = _ClockTimer(self.params.rx_consecutive_frame_timeout / 1000, self._clock)

    def _start_rx_fc_timer(self) -> None:
        self.timer_rx_fc = _ClockTimer(self.params.rx_flowcontrol_timeout / 1000, self._clock)
        self.timer_rx_fc.start()

    def _start_rx_cf_timer(self) -> None:
        self.timer_rx_cf = _ClockTimer(self.params.rx_consecutive_frame_timeout / 1000, self._clock)
        self.timer_rx_cf.start()


class IsoTpServer:
    """The diagnostic transport of one ECU: ``handle(request, t)`` gives a request's response bytes (None:
    none), as :meth:`~ecu.diag.uds.UdsServer.handle` does."""

    def __init__(self, handle: Callable[[bytes, float], bytes | None]):
        self.handle = handle
        self._rx: dict[int, deque[isotp.CanMessage]] = {PHYSICAL_ID: deque(), FUNCTIONAL_ID: deque()}
        self._tx: list[tuple[str, bytes]] = []
        self._now_ns = 0  # the ECU's clock, as the last step gave it
        self.layers = {
            rxid: _ClockedLayer(
                self._reader(rxid),
                self._write,
                isotp.Address(isotp.AddressingMode.Normal_11bits, rxid=rxid, txid=RESPONSE_ID),
                error_handler=self._transport_error,
                params=ISOTP_PARAMS,
                clock=lambda: self._now_ns,
            )
            for rxid in (PHYSICAL_ID, FUNCTIONAL_ID)
        }
        self.transport_errors = 0
        self.responses = 0
        #: what was not served and why: functional multi-frame requests, suppressed negative responses,
        #: responses dropped for a tester that sends no flow control
        self.refused: dict[str, int] = {}
        self._told = 0.0  # when the last transport error was told (wall clock: only the telling)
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
        """An ISO-TP frame out of sequence, a timeout: counted, never raised; told at most once a second."""
        self.transport_errors += 1
        now = time.monotonic()
        if now - self._told >= 1.0:
            self._told = now
            log.warning(
                "diagnostic transport: %d ISO-TP errors so far (latest: %s)", self.transport_errors, error
            )

    def _refuse(self, why: str) -> None:
        self.refused[why] = self.refused.get(why, 0) + 1

    def receive(self, frame: Decoded) -> None:
        frame_id = PHYSICAL_ID if frame.name == "TST_DiagRequest" else FUNCTIONAL_ID
        if frame_id == FUNCTIONAL_ID and (not frame.data or frame.data[0] >> 4 != 0):
            self._refuse("functional frame other than a single frame")  # ISO 15765-2: SF only
            return
        self._rx[frame_id].append(
            isotp.CanMessage(arbitration_id=frame_id, data=frame.data, dlc=len(frame.data))
        )
        self._quiet = False

    def step(self, t: float) -> list[tuple[str, bytes]]:
        """Serve the requests complete at ``t`` (s); the frames to send."""
        physical = self.layers[PHYSICAL_ID]
        self._now_ns = round(t * 1e9)
        if self._quiet:
            return []
        if not any(self._rx.values()) and all(_idle(layer) for layer in self.layers.values()):
            self._quiet = True
            return []  # nothing came, nothing is on its way: no tick pays for ISO-TP
        for rxid, layer in self.layers.items():
            layer.process()
            while layer.available():
                request = layer.recv()
                response = self.handle(bytes(request), t) if request else None
                if response is not None:  # to a functional request too: physically, as ISO 14229 asks
                    self._respond(physical, response, functional=rxid == FUNCTIONAL_ID)
        physical.process()
        out, self._tx = self._tx, []
        return out

    def _respond(self, physical: isotp.TransportLayerLogic, response: bytes, functional: bool) -> None:
        if (
            functional
            and len(response) == 3
            and response[0] == 0x7F
            and response[2] in SUPPRESSED_FUNCTIONAL_NRCS
        ):
            self._refuse("negative response suppressed (functional request)")
            return
        if len(response) > MAX_RESPONSE:
            response = bytes([0x7F, response[0] - 0x40, RESPONSE_TOO_LONG])
        if physical.tx_queue.qsize() >= MAX_PENDING_RESPONSES:
            self._refuse("response dropped (no flow control from the tester)")
            return
        physical.send(response)
        self.responses += 1


def _idle(layer: isotp.TransportLayerLogic) -> bool:
    """The layer neither receives nor sends anything (its timers then have nothing to watch)."""
    return (
        layer.rx_state == layer.RxState.IDLE
        and layer.tx_state == layer.TxState.IDLE
        and layer.tx_queue.empty()
    )
