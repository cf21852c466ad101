"""What another DBC must keep of the embedded one: the nodes read and write every signal of the bus
contract by its physical value, so a DBC given instead may move a message (its ID, its cycle time, a
signal's bits; a message's E2E protection, the CRC and counter with it) but not change what a signal's
values mean — its resolution, offset and range, its value table — nor make its bit field too small to hold
the range. A DBC that does is refused in one line before anything runs (a 4-bit sleeve position that keeps
its ±20 mm range would read every position as a few raw steps, and a run would report a wrong engagement
with exit 0)."""

from __future__ import annotations

import math

from cantools.database.can import Database, Message, Signal

#: the signals of E2E profile 1: a message the other DBC does not protect has none
E2E_SIGNALS = frozenset({"CRC", "AliveCounter"})
#: the messages of the whole gearbox: a DBC for the single synchroniser alone may lack them
GEARBOX_MESSAGES = (
    "TCU_RailCmd",
    "GBX_RailPositions",
    "GBX_ShaftSpeeds",
    "VEH_GearboxDrive",
    "TCU_GearboxStatus",
)


def _same(a: float | None, b: float | None) -> bool:
    if a is None or b is None:
        return a is b
    return math.isclose(float(a), float(b), rel_tol=1e-9, abs_tol=1e-12)


def _field_range(sig: Signal) -> tuple[int, int]:
    """The raw values a signal's bit field holds."""
    if sig.is_signed:
        return -(1 << (sig.length - 1)), (1 << (sig.length - 1)) - 1
    return 0, (1 << sig.length) - 1


def signal_problem(ours: Signal, theirs: Signal) -> str | None:
    """Why ``theirs`` cannot stand for the contract's ``ours`` (None: it can)."""
    if not (_same(ours.scale, theirs.scale) and _same(ours.offset, theirs.offset)):
        return (
            f"resolution {theirs.scale:g}, offset {theirs.offset:g} where the contract has "
            f"{ours.scale:g}, {ours.offset:g}"
        )
    if not (_same(ours.minimum, theirs.minimum) and _same(ours.maximum, theirs.maximum)):
        return (
            f"range [{theirs.minimum}, {theirs.maximum}] where the contract has "
            f"[{ours.minimum}, {ours.maximum}]"
        )
    if ours.minimum is not None and ours.maximum is not None:
        low, high = _field_range(theirs)
        raw = sorted(((ours.minimum - ours.offset) / ours.scale, (ours.maximum - ours.offset) / ours.scale))
        if round(raw[0]) < low or round(raw[1]) > high:
            return (
                f"{theirs.length} {'signed ' if theirs.is_signed else ''}bits cannot hold its range "
                f"[{ours.minimum:g}, {ours.maximum:g}] at {ours.scale:g} a step"
            )
    if ours.choices and {int(k): str(v) for k, v in ours.choices.items()} != {
        int(k): str(v) for k, v in (theirs.choices or {}).items()
    }:
        return "a value table other than the contract's"
    return None


def contract_problem(contract: Database, given: Database, protected: set[str]) -> str | None:
    """The first way ``given`` breaks the contract of ``contract`` (the embedded DBC), for the messages
    both define; ``protected``: the messages ``given`` protects with E2E (the others need no CRC or
    counter)."""
    by_name = {m.name: m for m in given.messages}
    for ours in contract.messages:
        theirs: Message | None = by_name.get(ours.name)
        if theirs is None:
            continue  # a message the contract needs and lacks is said by the codec
        their_signals = {s.name: s for s in theirs.signals}
        for sig in ours.signals:
            if sig.name in E2E_SIGNALS and theirs.name not in protected:
                continue  # a message without E2E in that DBC: its frames are taken unprotected
            other = their_signals.get(sig.name)
            if other is None:
                return f"message {ours.name} lacks signal {sig.name}"
            problem = signal_problem(sig, other)
            if problem is not None:
                return f"signal {ours.name}.{sig.name}: {problem}"
    return None
