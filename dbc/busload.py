"""Bus load from the DBC: worst-case bits of a classic CAN frame and each cyclic message's share."""

from __future__ import annotations

from typing import Any

from cantools.database.can import Database

DEFAULT_BITRATE = 500_000
#: the rig's two configurations, by the DBC's ``Configuration`` attribute of each message (Single, Gearbox
#: or Both; Single where none is given): the single synchroniser, the whole gearbox
CONFIGURATIONS = ("single", "gearbox")
_CONFIGURATION_NAMES = ("single", "gearbox", "both")


def configuration(msg: Any) -> str:
    """The configuration whose bus carries ``msg``: single, gearbox or both."""
    attrs = msg.dbc.attributes if msg.dbc else {}
    return _CONFIGURATION_NAMES[int(attrs["Configuration"].value)] if "Configuration" in attrs else "single"


def frame_bits(dlc: int, extended: bool = False) -> int:
    """Worst-case bits on the wire of one classic CAN data frame of ``dlc`` bytes, bit stuffing and the 3-bit
    interframe space included.

    Standard frames: 47 + 8·n + ⌊(34 + 8·n − 1)/4⌋ (Davis et al., "CAN schedulability analysis refuted,
    revisited and revised", 2007), which is 55 + 10·n for every n (33 + 8·n ≡ 1 mod 4); extended:
    67 + 8·n + ⌊(54 + 8·n − 1)/4⌋ = 80 + 10·n.
    """
    return (80 if extended else 55) + 10 * dlc


def bus_load(db: Database, bitrate: int | None = None, config: str = "single") -> dict[str, Any]:
    """Bus load of every message of configuration ``config`` (single, gearbox) with a declared cycle time
    (``GenMsgCycleTime``), worst-case stuffing.

    Returns ``{"bitrate": …, "messages": {name: fraction}, "total": fraction}``; fractions of the bit rate.
    Messages without a cycle time (event frames, e.g. the lockstep tick) are listed under ``event``.
    """
    if bitrate is None:
        bitrate = (
            int(db.dbc.attributes["Baudrate"].value)
            if db.dbc and "Baudrate" in db.dbc.attributes
            else DEFAULT_BITRATE
        )
    per_message = {}
    event = []
    for msg in db.messages:
        if configuration(msg) not in (config, "both"):
            continue
        if not msg.cycle_time:
            event.append(msg.name)
            continue
        bits_per_s = frame_bits(msg.length, msg.is_extended_frame) * 1000.0 / msg.cycle_time
        per_message[msg.name] = bits_per_s / bitrate
    return {"bitrate": bitrate, "messages": per_message, "total": sum(per_message.values()), "event": event}
