"""Little-endian CAN payloads packed and unpacked with integer arithmetic, bit for bit as cantools does it.

cantools' ``Message.encode``/``decode`` spends most of its time in generic machinery (format objects,
per-call checks); the codec calls them for every frame of every tick. For a message whose signals are all
little-endian whole numbers (signed or not, scaled or not) this module does the same work directly: the
scaling is cantools' own conversion object (``numeric_scaled_to_raw``, ``raw_to_scaled``), the bits are the
raw values in two's complement at their start bits. The codec's tests hold it to cantools' payloads and
values at random over every signal's range.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from cantools.database.can import Message
from cantools.database.conversion import IdentityConversion


@dataclass(frozen=True)
class SignalLayout:
    name: str
    start: int
    length: int
    signed: bool
    #: cantools' conversion, or None where raw = physical (scale 1, offset 0, whole numbers)
    conversion: Any


@dataclass(frozen=True)
class Layout:
    """How a message's payload is made of its signals."""

    length: int  # bytes
    signals: tuple[SignalLayout, ...]


def layout_of(message: Message) -> Layout | None:
    """The layout of ``message`` if this module can pack it (little-endian whole-number signals, not
    multiplexed), else None (cantools packs it)."""
    if message.is_multiplexed():
        return None
    signals = []
    for s in message.signals:
        if s.byte_order != "little_endian" or s.is_float:
            return None
        identity = isinstance(s.conversion, IdentityConversion)
        signals.append(
            SignalLayout(s.name, s.start, s.length, s.is_signed, None if identity else s.conversion)
        )
    return Layout(message.length, tuple(signals))


def pack(layout: Layout, values: dict[str, Any]) -> bytes:
    """The payload of ``values`` (physical values, ints or floats; checked by the caller)."""
    raw = 0
    for s in layout.signals:
        value = values[s.name]
        number = round(value) if s.conversion is None else s.conversion.numeric_scaled_to_raw(value)
        raw |= (int(number) & ((1 << s.length) - 1)) << s.start
    return raw.to_bytes(layout.length, "little")


def unpack(layout: Layout, data: bytes) -> dict[str, Any]:
    """The physical values of a payload (at least ``layout.length`` bytes), as cantools decodes them with
    scaling and without choices."""
    raw = int.from_bytes(data[: layout.length], "little")
    out: dict[str, Any] = {}
    for s in layout.signals:
        value = (raw >> s.start) & ((1 << s.length) - 1)
        if s.signed and value >> (s.length - 1):
            value -= 1 << s.length
        out[s.name] = value if s.conversion is None else s.conversion.raw_to_scaled(value, False)
    return out
