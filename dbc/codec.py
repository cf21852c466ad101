"""Frame codec: signals to bytes and back, AUTOSAR E2E profile 1 protection, bus-load figures.

This module is the only place in dctsim that packs or unpacks CAN frames. Everything above it
speaks in message and signal names as the DBC defines them.

E2E: messages that carry an ``E2E_DataID`` attribute are protected with AUTOSAR E2E profile 1 as the
``autosar-e2e`` package implements it: CRC in byte 0, alive counter in the low nibble of byte 1
(0…14, wrapping), Data ID mode BOTH.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

from cantools.database.can import Database, Message
from e2e import p01

from dctsim.dbc.busload import DEFAULT_BITRATE, bus_load
from dctsim.dbc.contract import GEARBOX_MESSAGES, contract_problem
from dctsim.dbc.packing import Layout, layout_of, pack, unpack
from dctsim.dbc.parsed import load_database
from dctsim.ground.errors import DbcError, FrameRejected
from dctsim.ground.inputs import check_input_file

DEFAULT_DBC = Path(__file__).with_name("dctsim.dbc")
#: the messages dctsim's nodes exchange: a DBC given instead of the embedded one must define them all
CONTRACT = (
    "SIM_Tick",
    "SIM_Control",
    "TCU_TickAck",
    "GBX_TickAck",
    "VEH_TickAck",
    "TCU_SyncCmd",
    "GBX_SleevePosition",
    "GBX_Pressures",
    "GBX_Speeds",
    "GBX_Status",
    "VEH_ShiftRequest",
    "VEH_DriveState",
    "TCU_SyncStatus",
)

#: AUTOSAR E2E profile 1 counters run 0…14; 15 is reserved (invalid).
E2E_COUNTER_MODULO = 15
#: bit/s of a DBC that names no ``Baudrate``: the classic powertrain CAN


@dataclass(frozen=True)
class Decoded:
    """One received frame, decoded. Shared between receivers (and cached): treat it as read-only."""

    name: str
    signals: dict[str, Any]
    #: True when the message is E2E-protected and its CRC checks, None when it is not protected.
    e2e_ok: bool | None
    counter: int | None
    #: the payload as it came (a diagnostic frame's ISO-TP bytes: its signals are not decoded)
    data: bytes = b""


class Codec:
    """Encode and decode the frames of one DBC, with E2E protection where the DBC asks for it.

    >>> codec = Codec()
    >>> command = {"ActiveSolenoid": 1, "IdleSolenoid": 0, "ExcitationEngage": 0}
    >>> data = codec.encode("TCU_SyncCmd", command, counter=3)
    >>> codec.decode(codec.frame_id("TCU_SyncCmd"), data).signals["ActiveSolenoid"]
    1
    """

    def __init__(self, path: str | Path | None = None):
        """``path``: a DBC file; default ``$DCTSIM_DBC`` if set (``dctsim --dbc``), else the embedded one."""
        if path is None and os.environ.get("DCTSIM_DBC"):
            path = os.environ["DCTSIM_DBC"]
        self.path = Path(path) if path is not None else DEFAULT_DBC
        check_input_file(self.path, DbcError, "DBC")
        quiet = logging.getLogger("cantools")
        level = quiet.level
        quiet.setLevel(logging.ERROR)  # its warnings are errors here, said in one line
        try:
            db = load_database(self.path)
        except FileNotFoundError:
            raise DbcError(f"{self.path}: DBC file not found") from None
        except Exception as exc:  # cantools raises several parser error types
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise DbcError(f"{self.path}: not a usable DBC: {first}") from None
        finally:
            quiet.setLevel(level)
        if not isinstance(db, Database):
            raise DbcError(f"{self.path}: not a CAN database (a diagnostics description?)")
        self.db: Database = db
        self._by_name = {m.name: m for m in self.db.messages}
        seen: dict[tuple[int, bool], str] = {}
        for m in self.db.messages:  # cantools only logs this, and keeps the last: frames would be misread
            key = (m.frame_id, m.is_extended_frame)
            if key in seen:
                raise DbcError(
                    f"{self.path}: messages {seen[key]} and {m.name} share frame ID 0x{m.frame_id:X}"
                )
            seen[key] = m.name
        missing = [name for name in CONTRACT if name not in self._by_name]
        if missing:
            raise DbcError(
                f"{self.path}: lacks message {missing[0]}"
                + (f" (and {len(missing) - 1} more)" if len(missing) > 1 else "")
            )
        self._signal_names = {m.name: frozenset(s.name for s in m.signals) for m in self.db.messages}
        # decoded payloads, by (frame ID, bytes): most frames repeat (commands, counters cycling 0…14)
        self._decoded: dict[tuple[int, bytes], Decoded] = {}
        self._encoded: dict[tuple[Any, ...], bytes] = {}
        self._accepted: dict[tuple[int, bytes], Decoded] = {}  # frames that passed accept()
        self._by_id = {m.frame_id: m for m in self.db.messages}
        self._data_id: dict[str, int] = {}
        self._limits: dict[str, dict[str, tuple[float | None, float | None]]] = {}
        for m in self.db.messages:
            attrs = m.dbc.attributes if m.dbc else {}
            if "E2E_DataID" in attrs and int(attrs["E2E_DataID"].value) > 0:
                names = {s.name for s in m.signals}
                if not {"CRC", "AliveCounter"} <= names:
                    raise DbcError(
                        f"{self.path}: message {m.name} has E2E_DataID but no CRC/AliveCounter signal"
                    )
                self._data_id[m.name] = int(attrs["E2E_DataID"].value)
            self._limits[m.name] = {s.name: (s.minimum, s.maximum) for s in m.signals}
        if self.path.resolve() != DEFAULT_DBC.resolve():
            contract = load_database(DEFAULT_DBC)
            assert isinstance(contract, Database)
            problem = contract_problem(contract, self.db, set(self._data_id))
            if problem is not None:
                raise DbcError(f"{self.path}: {problem}")
        #: diagnostic messages (DiagRequest/DiagResponse = Yes): ISO-TP bytes, of any length up to the DBC's
        self.diagnostic = frozenset(
            m.name
            for m in self.db.messages
            if m.dbc
            and any(
                int(m.dbc.attributes[a].value) == 1
                for a in ("DiagRequest", "DiagResponse")
                if a in m.dbc.attributes
            )
        )
        #: messages packed here rather than by cantools (little-endian whole-number signals: all of the
        #: embedded DBC's but the diagnostic ones), bit for bit as cantools does it (tested)
        self._layouts: dict[str, Layout] = {
            m.name: layout
            for m in self.db.messages
            if m.name not in self.diagnostic and (layout := layout_of(m)) is not None
        }
        #: message → (signal, its values): a value table that spans the signal's whole DBC range is an
        #: enumeration, and a raw value outside it is no value at all (SyncRequest 3 of a 0…2 request)
        self._enumerations: dict[str, tuple[tuple[str, frozenset[int]], ...]] = {
            m.name: tuple(
                (s.name, frozenset(int(k) for k in s.choices))
                for s in m.signals
                if s.choices
                and s.minimum is not None
                and s.maximum is not None
                and {int(k) for k in s.choices} >= set(range(int(s.minimum), int(s.maximum) + 1))
            )
            for m in self.db.messages
        }

    # -- look-ups ---------------------------------------------------------------------------------
    def require_gearbox(self) -> None:
        """Raise DbcError unless this DBC defines the whole gearbox's messages (a DBC of the single
        synchroniser alone may lack them)."""
        missing = [name for name in GEARBOX_MESSAGES if name not in self._by_name]
        if missing:
            raise DbcError(
                f"{self.path}: lacks the whole gearbox's message {missing[0]}"
                + (f" (and {len(missing) - 1} more)" if len(missing) > 1 else "")
            )

    def message(self, name: str) -> Message:
        try:
            return self._by_name[name]
        except KeyError:
            raise DbcError(f"{self.path}: no message named {name!r}") from None

    def frame_id(self, name: str) -> int:
        return self.message(name).frame_id

    def name_of(self, frame_id: int) -> str | None:
        m = self._by_id.get(frame_id)
        return m.name if m else None

    def cycle_time_s(self, name: str) -> float | None:
        ct = self.message(name).cycle_time
        return ct / 1000.0 if ct else None

    def period_s(self, name: str) -> float:
        """The cycle time of a cyclic message, s; DbcError if the DBC gives it none (``GenMsgCycleTime``)."""
        ct = self.cycle_time_s(name)
        if ct is None:
            raise DbcError(
                f"{self.path}: message {name} has no cycle time (GenMsgCycleTime); dctsim sends it cyclically"
            )
        return ct

    def sender(self, name: str) -> str:
        return self.message(name).senders[0]

    def is_protected(self, name: str) -> bool:
        return name in self._data_id

    def data_id(self, name: str) -> int | None:
        return self._data_id.get(name)

    def bitrate(self) -> int:
        attrs = self.db.dbc.attributes if self.db.dbc else {}
        return int(attrs["Baudrate"].value) if "Baudrate" in attrs else DEFAULT_BITRATE

    def bus_load(self, config: str = "single") -> dict[str, Any]:
        """The bus load of configuration ``config``: single (the synchroniser) or gearbox (the whole)."""
        return bus_load(self.db, self.bitrate(), config)

    # -- encode / decode ------------------------------------------------------------------------
    def encode(
        self,
        name: str,
        signals: Mapping[str, Any],
        counter: int | None = None,
        saturate: bool = False,
        unchecked: bool = False,
    ) -> bytes:
        """Pack ``signals`` (physical values) into the payload of message ``name``.

        For E2E-protected messages pass ``counter`` (0…14); the CRC is computed here and any
        ``CRC``/``AliveCounter`` values in ``signals`` are ignored. ``saturate`` clips physical
        values to the DBC range first (a sensor at the end of its range), instead of raising.
        ``unchecked`` skips the range check (fault injection: a value outside the DBC range, still within
        what the signal's bits hold).
        """
        # command, status and resting sensors' frames repeat (a held command, a counter cycling 0…14): look
        # them up
        if counter is not None:
            counter %= E2E_COUNTER_MODULO  # a sender's running count: the frame is the same every 15
        cache_key = None if unchecked else (name, counter, saturate, *signals.items())
        if cache_key is not None:
            hit = self._encoded.get(cache_key)
            if hit is not None:
                return hit
        msg = self.message(name)
        values = dict(signals)
        protected = name in self._data_id
        if protected:
            if counter is None:
                raise DbcError(f"{name}: E2E-protected message needs an alive counter")
            values["CRC"] = 0
            values["AliveCounter"] = counter
        # the checks cantools' strict mode makes (every signal given, none unknown, in range), done here
        # directly on the numbers: strict encoding was a third of a batch engagement's time
        if values.keys() != self._signal_names[name]:
            raise DbcError(
                f"{name}: cannot encode {values}: signals must be exactly {sorted(self._signal_names[name])}"
            )
        limits = self._limits[name] if not unchecked else {}
        for key, val in values.items():
            if not isinstance(val, (int, float)):
                raise DbcError(f"{name}: cannot encode {key}={val!r}: not a number")
            lo, hi = limits.get(key, (None, None))
            if lo is not None and val < lo:
                if not saturate:
                    raise DbcError(f"{name}: cannot encode {key}={val!r}: below the DBC minimum {lo}")
                values[key] = lo
            elif hi is not None and val > hi:
                if not saturate:
                    raise DbcError(f"{name}: cannot encode {key}={val!r}: above the DBC maximum {hi}")
                values[key] = hi
        layout = self._layouts.get(name)
        if layout is not None:
            buf = bytearray(pack(layout, values))
        else:
            buf = bytearray(msg.encode(values, strict=False))
        if protected:
            p01.e2e_p01_protect(buf, self._data_id[name], increment_counter=False)
        data = bytes(buf)
        if cache_key is not None:
            if len(self._encoded) > 4096:
                self._encoded.clear()
            self._encoded[cache_key] = data
        return data

    def decode(self, frame_id: int, data: bytes) -> Decoded | None:
        """Unpack a payload. Returns None for a frame ID the DBC does not know.

        The E2E CRC is checked (``e2e_ok``); the counter is returned for the receiver's own
        continuity check. Raises :class:`DbcError` for a payload too short for its message.
        """
        data = bytes(data)
        hit = self._decoded.get((frame_id, data))
        if hit is not None:
            return hit
        msg = self._by_id.get(frame_id)
        if msg is None:
            return None
        if len(data) < msg.length:
            raise DbcError(f"frame 0x{frame_id:03X} ({msg.name}): {len(data)} bytes, DBC says {msg.length}")
        layout = self._layouts.get(msg.name)
        if layout is not None:
            signals = unpack(layout, data)
        else:
            signals = cast(dict[str, Any], msg.decode(bytes(data), decode_choices=False, scaling=True))
        e2e_ok = None
        counter = None
        if msg.name in self._data_id:
            e2e_ok = p01.e2e_p01_check(bytearray(data), self._data_id[msg.name])
            counter = int(signals["AliveCounter"])
        decoded = Decoded(msg.name, signals, e2e_ok, counter, data)
        if len(self._decoded) > 4096:  # bounded: sensor frames rarely repeat
            self._decoded.clear()
        self._decoded[(frame_id, data)] = decoded
        return decoded

    def accept(
        self,
        frame_id: int,
        data: bytes | bytearray,
        *,
        extended: bool = False,
        remote: bool = False,
        error: bool = False,
        fd: bool = False,
    ) -> Decoded | None:
        """The one defensive decode of every receive path: a frame from the bus, as a node may act on it.

        Returns None for an ID the DBC does not know (not addressed to anyone: ignored). Raises
        :class:`FrameRejected` for an error, remote, FD or extended frame on a classic 11-bit ID, a payload
        shorter than the DBC's length (a longer one is read to the DBC's length, as AUTOSAR COM does), or a
        value outside an enumerated signal's value table. Never raises anything else.
        """
        if error:
            raise FrameRejected("error", f"error frame on 0x{frame_id:03X}")
        if remote:
            raise FrameRejected("remote", f"remote frame 0x{frame_id:03X}")
        if fd:
            raise FrameRejected("fd", f"CAN FD frame 0x{frame_id:03X} on a classic CAN bus")
        if extended:
            raise FrameRejected("extended", f"extended frame 0x{frame_id:08X}")
        data = bytes(data)
        hit = self._accepted.get((frame_id, data))
        if hit is not None:
            return hit
        msg = self._by_id.get(frame_id)
        if msg is None:
            return None
        if msg.name in self.diagnostic:
            if not 0 < len(data) <= msg.length:
                raise FrameRejected("short", f"frame 0x{frame_id:03X} ({msg.name}): {len(data)} bytes")
            return Decoded(msg.name, {}, None, None, data)
        if len(data) < msg.length:
            raise FrameRejected(
                "short", f"frame 0x{frame_id:03X} ({msg.name}): {len(data)} bytes, DBC says {msg.length}"
            )
        decoded = self.decode(frame_id, data[: msg.length] if len(data) > msg.length else data)
        assert decoded is not None
        for signal, values in self._enumerations[msg.name]:
            if int(decoded.signals[signal]) not in values:
                raise FrameRejected(
                    "value", f"{msg.name}.{signal} = {decoded.signals[signal]}: not in its value table"
                )
        if len(self._accepted) > 4096:
            self._accepted.clear()
        self._accepted[(frame_id, data)] = decoded
        return decoded

    def decode_message(self, name: str, data: bytes) -> Decoded:
        """Unpack a payload of message ``name`` (a frame the caller knows is in the DBC); DbcError if it is
        too short for it."""
        decoded = self.decode(self.frame_id(name), data)
        assert decoded is not None  # the ID is the DBC's own
        return decoded

    def choices(self, message: str, signal: str) -> dict[int, str]:
        sig = self.message(message).get_signal_by_name(signal)
        return {int(k): str(v) for k, v in (sig.choices or {}).items()}

    def choice_value(self, message: str, signal: str, label: str) -> int:
        for value, text in self.choices(message, signal).items():
            if text == label:
                return value
        raise DbcError(f"{message}.{signal}: no choice {label!r}")

    def resolution(self, message: str, signal: str) -> float:
        return float(self.message(message).get_signal_by_name(signal).scale)
