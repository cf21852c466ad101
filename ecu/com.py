"""COM layer of the TCU: latest decoded signals, E2E and alive-counter checks, input timeouts.

Takes frames already decoded by the ``dbc`` codec (the only code that unpacks them) and keeps, per
message, the last *valid* signal values and when they arrived. A frame is discarded (and counted)
when its CRC fails or its alive counter repeats; a counter jump is accepted but counted. An input
is lost when nothing valid arrived for ``timeout_cycles`` of its DBC cycle time.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from dbc import Decoded
from dbc.codec import E2E_COUNTER_MODULO


@dataclass
class InputStatus:
    signals: dict = field(default_factory=dict)
    last_valid_s: float | None = None
    counter: int | None = None
    crc_errors: int = 0
    repeated: int = 0
    skipped: int = 0
    received: int = 0


class ComLayer:
    def __init__(self, cycle_times_s: dict[str, float | None], timeout_cycles: int):
        self.inputs = {name: InputStatus() for name in cycle_times_s}
        self._timeout = {name: (ct * timeout_cycles if ct else None) for name, ct in cycle_times_s.items()}

    def receive(self, frame: Decoded, t: float) -> bool:
        """Accept one decoded frame received at ``t`` (s). Returns True if its values were taken."""
        status = self.inputs.get(frame.name)
        if status is None:
            return False  # not an input of this node
        status.received += 1
        if frame.e2e_ok is False:
            status.crc_errors += 1
            return False
        if frame.counter is not None:
            if status.counter is not None:
                delta = (frame.counter - status.counter) % E2E_COUNTER_MODULO
                if delta == 0:
                    status.repeated += 1
                    return False
                if delta > 1:
                    status.skipped += 1
            status.counter = frame.counter
        status.signals = frame.signals
        status.last_valid_s = t
        return True

    def value(self, message: str, signal: str, default=None):
        return self.inputs[message].signals.get(signal, default)

    def fresh(self, message: str, t: float) -> bool:
        """True if a valid frame of ``message`` arrived within its timeout."""
        status = self.inputs[message]
        if status.last_valid_s is None:
            return False
        limit = self._timeout[message]
        return limit is None or (t - status.last_valid_s) <= limit + 1e-9
