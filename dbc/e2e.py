"""Receive-side E2E protection: the AUTOSAR E2E profile 1 check status of each frame and a debounced
state per input, as a production COM stack keeps it. Shared by the TCU and the gearbox.

Per frame (``classify``): ``OK``, ``OK_SOME_LOST`` (counter jumped by 2…max_delta: accepted, counted),
``REPEATED`` (same counter), ``WRONG_SEQUENCE`` (jump > max_delta; the counter re-synchronises on it),
``WRONG_CRC``. Only OK/OK_SOME_LOST frames carry values. Per input (``E2EReceiver.state``): ``INIT`` until
the first good frame, ``VALID``, ``INVALID`` after ``error_debounce`` bad frames in a row, back to VALID
after ``ok_debounce`` good frames in a row. Timeouts are the receiver's business (it knows the clock).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from dctsim.dbc.codec import E2E_COUNTER_MODULO, Decoded

OK, OK_SOME_LOST, REPEATED, WRONG_SEQUENCE, WRONG_CRC = (
    "OK",
    "OK_SOME_LOST",
    "REPEATED",
    "WRONG_SEQUENCE",
    "WRONG_CRC",
)
INIT, VALID, INVALID = "INIT", "VALID", "INVALID"


@dataclass
class E2EReceiver:
    max_delta: int = 2
    error_debounce: int = 3
    ok_debounce: int = 3
    state: str = INIT
    counter: int | None = None
    counts: dict = field(
        default_factory=lambda: dict.fromkeys((OK, OK_SOME_LOST, REPEATED, WRONG_SEQUENCE, WRONG_CRC), 0)
    )
    _bad_run: int = 0
    _ok_run: int = 0

    def classify(self, frame: Decoded) -> str:
        if frame.e2e_ok is False:
            return WRONG_CRC
        if frame.counter is None or self.counter is None:
            return OK
        delta = (frame.counter - self.counter) % E2E_COUNTER_MODULO
        if delta == 0:
            return REPEATED
        if delta == 1:
            return OK
        return OK_SOME_LOST if delta <= self.max_delta else WRONG_SEQUENCE

    def receive(self, frame: Decoded) -> bool:
        """Check one frame and update the debounced state; True if its values may be used."""
        status = self.classify(frame)
        self.counts[status] += 1
        if status in (OK, OK_SOME_LOST):
            self.counter = frame.counter
            self._ok_run += 1
            self._bad_run = 0
            if self.state == INIT or (self.state == INVALID and self._ok_run >= self.ok_debounce):
                self.state = VALID
        else:
            if status == WRONG_SEQUENCE:
                self.counter = frame.counter  # re-synchronise: the next frame is judged against this one
            self._bad_run += 1
            self._ok_run = 0
            if self._bad_run >= self.error_debounce and self.state != INIT:
                self.state = INVALID
        return status in (OK, OK_SOME_LOST) and self.state == VALID

    @property
    def valid(self) -> bool:
        return self.state == VALID
