"""COM layer of the TCU: latest valid signals per input, E2E state, timeouts — one status per input.

Takes frames already decoded by the ``dbc`` codec (the only code that unpacks them). E2E-protected
inputs go through :class:`dbc.e2e.E2EReceiver` (CRC, repeated / skipped / wrong-sequence counters,
debounced); every input times out when nothing valid arrived for ``timeout_cycles`` of its DBC cycle
time. The status of an input is one of :data:`STATUS`, reported on the bus in ``TCU_SyncStatus``.
"""

from __future__ import annotations

from collections.abc import Collection, Mapping
from dataclasses import dataclass, field
from typing import Any

from dctsim.dbc import Decoded
from dctsim.dbc.e2e import INVALID, VALID, E2EReceiver
from dctsim.ecu.clock import elapsed_us, us

#: input status → value of TCU_SyncStatus.SleeveInputStatus / PressureInputStatus (DBC choices)
STATUS = {"OK": 0, "INIT": 1, "E2E_ERROR": 2, "TIMEOUT": 3, "IMPLAUSIBLE": 4, "STUCK": 4}


@dataclass
class InputStatus:
    signals: dict = field(default_factory=dict)
    last_valid_s: float | None = None
    received: int = 0
    e2e: E2EReceiver | None = None


class ComLayer:
    def __init__(
        self,
        cycle_times_s: dict[str, float | None],
        timeout_cycles: int,
        protected: Collection[str],
        *,
        e2e_max_delta: int,
        e2e_error_debounce: int,
        e2e_ok_debounce: int,
    ):
        self.inputs = {
            name: InputStatus(
                e2e=E2EReceiver(e2e_max_delta, e2e_error_debounce, e2e_ok_debounce)
                if name in protected
                else None
            )
            for name in cycle_times_s
        }
        #: µs without a valid frame after which an input is lost (None: an event message, no timeout)
        self._timeout_us = {
            name: (us(ct * timeout_cycles) if ct else None) for name, ct in cycle_times_s.items()
        }

    @classmethod
    def for_inputs(cls, codec, names, cal) -> ComLayer:
        """The COM layer of a TCU receiving ``names``: their DBC cycle times, E2E on the protected ones, the
        timeouts and E2E debounces of calibration ``cal``."""
        return cls(
            {name: codec.cycle_time_s(name) for name in names},
            cal.input_timeout_cycles,
            protected={n for n in names if codec.is_protected(n)},
            e2e_max_delta=cal.e2e_max_delta,
            e2e_error_debounce=cal.e2e_error_debounce,
            e2e_ok_debounce=cal.e2e_ok_debounce,
        )

    def receive(self, frame: Decoded, t: float) -> bool:
        """Accept one decoded frame received at ``t`` (s). Returns True if its values were taken."""
        status = self.inputs.get(frame.name)
        if status is None:
            return False  # not an input of this node
        status.received += 1
        if status.e2e is not None and not status.e2e.receive(frame):
            return False
        status.signals = frame.signals
        status.last_valid_s = t
        return True

    def value(self, message: str, signal: str, default=None):
        return self.inputs[message].signals.get(signal, default)

    def signals(self, message: str) -> Mapping[str, Any]:
        """The last valid frame's signals of ``message`` (the same object until another frame is taken)."""
        return self.inputs[message].signals

    def status(self, message: str, t: float) -> str:
        """OK, INIT (nothing valid yet), E2E_ERROR (debounced) or TIMEOUT, at time ``t`` (s)."""
        inp = self.inputs[message]
        if inp.e2e is not None and inp.e2e.state == INVALID:
            return "E2E_ERROR"
        if inp.last_valid_s is None:
            return "INIT"
        limit = self._timeout_us[message]
        if limit is not None and elapsed_us(t, inp.last_valid_s) > limit:
            return "TIMEOUT"
        if inp.e2e is not None and inp.e2e.state != VALID:
            return "INIT"
        return "OK"

    def counters(self) -> dict:
        """Per protected input, how many frames of each E2E check status arrived."""
        return {name: dict(inp.e2e.counts) for name, inp in self.inputs.items() if inp.e2e is not None}
