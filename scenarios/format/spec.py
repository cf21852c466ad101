"""The parts of a scenario: sequence steps, injected faults and the expectations a fault scenario checks.

Plain records: :mod:`scenarios.format.scenario` reads them from a file (and says what each field means
there), the requester serves the steps, fault injection acts out the faults, the checks read the
expectations. Times in seconds.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

from dctsim.dbc import Codec

#: the kinds of injected fault
FAULT_KINDS = ("drop", "delay", "corrupt", "freeze_counter", "skip_counter", "stuck", "out_of_range", "kill")
#: a plant or calibration override value, as TOML (or ``--set``) gives it
Value = int | float | str | bool


@dataclass(frozen=True)
class Step:
    """One step of a sequence. ``at_s``: not before this time; ``after_s``: this long after the previous
    step completed. An ``engage`` step completes when the TCU reports Engaged, a ``disengage`` step when it
    reports Idle (either, or Failed/SafeState); ``none`` at once.

    With the step the vehicle side may change: ``output_rpm`` (reached linearly over ``ramp_s``) and
    ``engaged_gear`` (the other shaft: 3, 5, or 0 for neutral). ``alignment`` (θ_H/δ) is the plant's chamfer
    alignment for this engagement (None: what the slip has turned the gear to; the plant reads it)."""

    request: str
    gear: int = 4
    at_s: float = 0.0
    after_s: float = 0.0
    output_rpm: float | None = None
    engaged_gear: int | None = None
    ramp_s: float = 0.0
    alignment: float | None = None


@dataclass(frozen=True)
class Fault:
    """A fault on the frames of ``message`` as its sender puts them on the bus (``kill``: the ``node``
    itself),
    active in [``from_s``, ``to_s``) of the sender's clock; the other fields are the kind's parameters."""

    kind: str
    message: str | None = None
    node: str | None = None
    from_s: float = 0.0
    to_s: float = math.inf
    delay_s: float = 0.0
    byte: int = 2
    signal: str | None = None
    value: float | None = None
    skip: int = 3

    def active(self, t: float) -> bool:
        return self.from_s - 1e-9 <= t < self.to_s - 1e-9

    def target(self, codec: Codec) -> str:
        """The node the fault lives in: the killed one, or the sender of the message."""
        if self.kind == "kill":
            assert self.node is not None
            return self.node
        assert self.message is not None
        return codec.sender(self.message)


@dataclass(frozen=True)
class Expect:
    """What a fault scenario expects: the fault the TCU logs (a DBC choice of ``TCU_SyncStatus.FaultCode``)
    and within how long of the fault (ms; or a window, lockstep being deterministic), its final state (a
    ``SyncState`` choice), the plant venting within how long (ms, or a window), and whether the first
    engagement completed."""

    fault_code: str | None = None
    detected_within_ms: float | None = None
    final_state: str | None = None
    vented_within_ms: float | None = None
    engaged: bool | None = None
    #: the windows' lower ends (``detected_within_ms = [LOW, HIGH]``): an earlier reaction is a failure too
    detected_after_ms: float | None = None
    vented_after_ms: float | None = None
    #: DTC code (P1712 …) → the ISO 14229 status bits it must have set when the run ends
    dtc: Mapping[str, tuple[str, ...]] | None = None
