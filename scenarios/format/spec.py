"""The parts of a scenario: sequence steps, injected faults and the expectations a fault scenario checks.

Plain records: :mod:`scenarios.format.scenario` reads them from a file (and says what each field means
there), the requester serves the steps, fault injection acts out the faults, the checks read the
expectations. Times in seconds.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

from dctsim.dbc import Codec
from dctsim.dbc.busload import CONFIGURATIONS

#: the kinds of injected fault (``seize``: a rail's fork of the whole gearbox seizes where it is)
FAULT_KINDS = (
    "drop",
    "delay",
    "corrupt",
    "freeze_counter",
    "skip_counter",
    "stuck",
    "out_of_range",
    "kill",
    "seize",
)

__all__ = ["CONFIGURATIONS", "FAULT_KINDS", "Drive", "DriveStep", "Expect", "Fault", "Step", "Value"]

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
class DriveStep:
    """The whole gearbox's drive from ``at_s`` on: the output speed's rate of change (rpm/s), the pedal
    (0 … 1), a driver's request (a gear to pre-select; None: the shift schedule decides)."""

    at_s: float
    rate_rpm_s: float
    pedal: float
    request: str | None = None


@dataclass(frozen=True)
class Drive:
    """What the vehicle of the whole gearbox does: the gear driving at the start (its clutch closed), the
    output shaft's speed then (rpm), the steps, the gear already engaged on the idle shaft (if any), and each
    rail's synchroniser strategy (rail → name; a rail not named runs the scenario's strategy)."""

    start_gear: str
    start_rpm: float
    steps: tuple[DriveStep, ...]
    preselected: tuple[str, ...] = ()
    strategies: Mapping[str, str] = field(default_factory=dict)

    @property
    def engaged(self) -> tuple[str, ...]:
        """Every gear engaged at the start."""
        return (self.start_gear, *self.preselected)


@dataclass(frozen=True)
class Fault:
    """A fault on the frames of ``message`` as its sender puts them on the bus (``kill``: the ``node``
    itself; ``seize``: the whole gearbox's ``rail``), active in [``from_s``, ``to_s``) of the sender's clock;
    the other fields are the kind's parameters."""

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
    rail: str | None = None

    def active(self, t: float) -> bool:
        return self.from_s - 1e-9 <= t < self.to_s - 1e-9

    def target(self, codec: Codec) -> str:
        """The node the fault lives in: the killed one, or the sender of the message."""
        if self.kind == "kill":
            assert self.node is not None
            return self.node
        if self.kind == "seize":
            return "GBX"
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
    #: DTC codes that must not have failed (no testFailed, pending or confirmed bit at the end)
    dtc_absent: tuple[str, ...] | None = None
    #: the single synchroniser: the TCU's fault when the run ends (``fault_code`` is one logged at any time)
    final_fault: str | None = None
    #: … the faults the TCU logs, each once in the order it first occurred, exactly ([] = none at all)
    fault_sequence: tuple[str, ...] | None = None
    #: the whole gearbox: the clutch swaps (the gears shifted into, in order)
    shifts: tuple[str, ...] | None = None
    #: … gear → the time (ms) by which it is engaged (its sleeve interlocked), at the latest
    engaged_by_ms: Mapping[str, float] | None = None
    #: … shaft (odd, even) → the gear engaged on it at the end ("none": neutral)
    final_gears: Mapping[str, str] | None = None
    #: … the faults logged (DBC names of TCU_GearboxStatus.Fault), exactly: [] = none at all
    faults: tuple[str, ...] | None = None
    #: … rail → its controller's state at the end (a DBC choice of TCU_GearboxStatus.Rail…State)
    rail_state: Mapping[str, str] | None = None
    #: … rail → [low, high] ms: every engagement of the rail takes this long (the TCU's engagement time)
    engagement_ms: Mapping[str, tuple[float, float]] | None = None
