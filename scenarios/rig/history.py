"""What a :class:`~scenarios.rig.rig.Rig` keeps of its bus: each message's last frames (decoded when
read, choices by their DBC names) and every frame for a log file."""

from __future__ import annotations

import itertools
import time
from collections import deque
from pathlib import Path
from typing import Any

from dctsim.dbc import Codec
from dctsim.ground.errors import FrameRejected, RigError
from dctsim.scenarios.rig.records import Frame

#: the frames of each message the rig keeps for :meth:`BusHistory.frames` (a minute of a 1 ms message)
HISTORY = 60_000


class BusHistory:
    """The frames seen on a rig's bus and the questions a test asks of them."""

    def __init__(self, codec: Codec):
        self.codec = codec
        self._ids = {m.name: m.frame_id for m in codec.db.messages}
        #: per message: (time, payload) of the last HISTORY frames (decoded when read), and how many ever came
        self._history: dict[str, deque[tuple[float, bytes]]] = {}
        self._count: dict[str, int] = {}
        self._choice_names: dict[str, dict[str, dict[int, str]]] = {}
        self._raw: deque[tuple[float, int, bytes]] = deque(maxlen=20 * HISTORY)  # for write_log
        self._made_wall_s = time.time()  # when the rig was made: the date an ASC or TRC log says

    def count(self, message: str) -> int:
        """How many frames of ``message`` the rig has seen."""
        return self._count.get(message, 0)

    def payloads_since(self, message: str, seen: int) -> list[bytes]:
        """The payloads of the frames of ``message`` after the first ``seen`` ever (those still kept)."""
        history = self._history.get(message, deque())
        new = min(self._count.get(message, 0) - seen, len(history))
        return [data for _, data in itertools.islice(reversed(history), new)][::-1]

    def record(self, frames: list[tuple[float, str, bytes]]) -> None:
        """Keep a tick's frames: (time s, message, payload)."""
        for t, name, data in frames:
            self._history.setdefault(name, deque(maxlen=HISTORY)).append((t, data))
            self._count[name] = self._count.get(name, 0) + 1
            self._raw.append((t, self._ids[name], data))

    def _decoded(self, message: str, data: bytes) -> dict | None:
        """A frame's signals (raw values), or None if the DBC refuses it (a foreign node's bad frame)."""
        try:
            decoded = self.codec.accept(self._ids[message], data)
        except FrameRejected:
            return None
        return decoded.signals if decoded is not None else None

    def _names(self, message: str) -> dict[str, dict[int, str]]:
        """The signals of ``message`` that have DBC choice names (looked up once per message)."""
        names = self._choice_names.get(message)
        if names is None:
            db = self.codec.message(message)
            names = {s.name: self.codec.choices(message, s.name) for s in db.signals if s.choices}
            self._choice_names[message] = names
        return names

    def _value(self, message: str, signal: str, raw: Any) -> Any:
        names = self._names(message).get(signal)
        return names.get(int(raw), raw) if names else raw

    def _frame(self, message: str, t: float, raw: dict) -> Frame:
        return Frame(t, message, {k: self._value(message, k, v) for k, v in raw.items()})

    def _decoded_history(self, message: str, frames: Any) -> list[tuple[float, dict]]:
        """``frames`` (time, payload) of ``message`` decoded; those the DBC refuses left out."""
        out = []
        for t, data in frames:
            raw = self._decoded(message, data)
            if raw is not None:
                out.append((t, raw))
        return out

    def _since(self, message: str, seen: int) -> list[tuple[float, dict]]:
        """The frames of ``message`` after the first ``seen`` ever (those still kept), decoded."""
        history = self._history.get(message, deque())
        new = min(self._count.get(message, 0) - seen, len(history))
        return self._decoded_history(message, list(itertools.islice(reversed(history), new))[::-1])

    def _split(self, signal: str) -> tuple[str, str]:
        message, _, name = signal.partition(".")
        try:
            db = self.codec.message(message)
        except Exception:
            raise RigError(f"{signal!r}: no message {message!r} in the DBC") from None
        if name not in {s.name for s in db.signals}:
            raise RigError(f"{signal!r}: {message} has no signal {name!r}")
        return message, name

    def _changes(self, message: str, name: str, last: int = 8) -> str:
        changes: list[tuple[float, Any]] = []
        for t, raw in self._decoded_history(message, self._history.get(message, ())):
            value = self._value(message, name, raw[name])
            if not changes or changes[-1][1] != value:
                changes.append((t, value))
        if not changes:
            return f"none: no {message} frame was seen"
        return ", ".join(f"{v!r} from {t * 1e3:.1f} ms" for t, v in changes[-last:])

    def last_frames(self, n: int = 6) -> list[Frame]:
        """The last ``n`` frames of each message seen, in time order (what a failing test's report shows)."""
        frames = [
            self._frame(message, t, raw)
            for message, history in self._history.items()
            for t, raw in self._decoded_history(message, list(itertools.islice(reversed(history), n)))
        ]
        return sorted(frames, key=lambda f: f.t)[-4 * n :]

    def signal(self, signal: str) -> Any:
        """The last value of ``Message.Signal`` on the bus (a choice by its DBC name); None if not seen."""
        message, name = self._split(signal)
        for _, data in reversed(self._history.get(message, ())):
            raw = self._decoded(message, data)
            if raw is not None:
                return self._value(message, name, raw[name])
        return None

    def frames(self, message: str) -> list[Frame]:
        """The frames of ``message`` seen so far (the last :data:`HISTORY`), decoded, simulated times."""
        self._split(f"{message}.{self.codec.message(message).signals[0].name}")
        history = self._decoded_history(message, self._history.get(message, ()))
        return [self._frame(message, t, raw) for t, raw in history]

    def write_log(self, path: str | Path) -> Path:
        """The frames of the rig's bus so far (the last 1.2 M) as a log any python-can tool reads (format by
        suffix), simulated time stamps (an ASC or TRC header dated when the rig was made)."""
        import can

        from dctsim.scenarios.run.buslog import dated_epoch, finish_writer, open_writer

        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        writer = open_writer(path)
        epoch = dated_epoch(path, self._made_wall_s)
        for t, frame_id, data in self._raw:
            writer.on_message_received(
                can.Message(timestamp=t + epoch, arbitration_id=frame_id, data=data, is_extended_id=False)
            )
        finish_writer(writer)
        return path

    def raw_frames(self) -> list[tuple[float, int, bytes]]:
        """The latest frames on the bus as (simulated time s, arbitration ID, data), oldest first — what
        :meth:`write_log` writes."""
        return list(self._raw)
