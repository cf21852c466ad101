"""The run's bus log: every frame the runner sees, in any python-can format, ordered and pushed to disk.

Lockstep: the frames of one phase of a tick are held and written in a fixed sender order (GBX, VEH, TCU;
stable within a sender), stamped with the tick's simulated time, so the log is byte-identical run to run.
Real time: frames are written as they arrive, stamped with the wall clock. Either way the log reaches the
file at least every ``FLUSH_S`` of wall time, so a SIGKILL of the runner loses at most that much.
"""

from __future__ import annotations

import importlib.util
import time
from collections.abc import Callable
from pathlib import Path

import can

from dctsim.dbc import Codec
from dctsim.dbc.lockstep import CLOCK_MESSAGES, NODE_ORDER
from dctsim.ground.errors import LogFormatError
from dctsim.scenarios.results.engagement import RequestFrames
from dctsim.scenarios.transport.events import FD_LENGTHS

FLUSH_S = 0.25  # the bus log reaches the file at least this often (SIGKILL-safe to within it)
#: BLF: python-can compresses and writes a container once this much is buffered (its default is 128 kB,
#: which at the rig's traffic is ≈ 1 s); 16 kB is ≈ 0.1 s, and a container boundary that does not depend
#: on the wall clock
BLF_CONTAINER_BYTES = 16 * 1024


def check_log_format(path: Path | str, option: str = "--log") -> None:
    """Raise LogFormatError now, before a run starts, if ``path``'s format needs a package not installed
    (MF4: asammdf, the ``dctsim[mf4]`` extra)."""
    if Path(path).suffix.lower() == ".mf4" and importlib.util.find_spec("asammdf") is None:
        raise LogFormatError(f"{option} {path}: MF4 logs need asammdf: pip install 'dctsim[mf4]'")


def log_format(path: Path) -> str:
    """A log's format by its suffix, under a ``.gz`` (python-can compresses the text formats)."""
    suffixes = [x.lower() for x in path.suffixes] or [""]
    return suffixes[-2] if suffixes[-1] == ".gz" and len(suffixes) > 1 else suffixes[-1]


def dated_epoch(path: Path, started_wall_s: float) -> float:
    """What to add to simulated frame times in a log at ``path``: ASC and TRC write a date in their header
    from the first frame's time and every frame relative to it, so their frames go out shifted by the run's
    wall-clock start (the header tells when the run was made, the frame times stay the simulated ones);
    other formats keep simulated times as they are (0)."""
    suffixes = [x.lower() for x in Path(path).suffixes]
    return started_wall_s if {".asc", ".trc"} & set(suffixes[-2:]) else 0.0


def unloggable(msg: can.Message, suffix: str) -> str | None:
    """Why ``msg`` cannot go into a log of format ``suffix`` (None: it can). A frame of more than 8 bytes
    that is not FD, or more than 64, is no CAN frame (python-can's BLF and ASC writers cut it to 8 bytes,
    MF4's raises); a TRC log holds no FD, remote or error frames (python-can's writer drops them)."""
    n = len(msg.data)
    if n > 64 or (not msg.is_fd and n > 8) or (msg.is_fd and n not in FD_LENGTHS):
        return "no CAN frame"
    if suffix == ".trc" and (msg.is_fd or msg.is_remote_frame or msg.is_error_frame):
        return "FD, remote or error frame (TRC holds none)"
    return None


def open_writer(path: Path) -> can.io.generic.MessageWriter:
    """A python-can writer for ``path``, its format chosen by the suffix (``.blf`` with small containers)."""
    if path.suffix.lower() == ".blf":
        return can.Logger(str(path), max_container_size=BLF_CONTAINER_BYTES)
    return can.Logger(str(path))


def finish_writer(writer: can.io.generic.MessageWriter) -> int | None:
    """Stop a python-can writer with everything it was given written; the frames it wrote when it counts
    them (None otherwise). python-can's SqliteWriter (4.6) ends its thread after its next batch of 500 and
    drops what is still queued: its queue is drained first."""
    if isinstance(writer, can.SqliteWriter):
        deadline = time.monotonic() + 60.0
        while not writer.buffer.empty() and time.monotonic() < deadline:
            time.sleep(0.01)
        writer.stop()
        return int(writer.num_frames)
    writer.stop()
    return None


class BusLog:
    """Writes the frames of a run to ``path`` and counts them (per message, node frames apart); with no
    ``path`` it only counts and orders them (a rig that keeps its frames itself)."""

    def __init__(self, path: Path | None, codec: Codec):
        self.path = path
        self.codec = codec
        self.writer = open_writer(path) if path is not None else None
        #: the first write that failed (a full disk): no more is written, and the run ends with it
        self.error: str | None = None
        self.frames_logged = 0  # every frame written, clock frames included
        #: frames the log's format cannot hold, not written (why → how many)
        self.not_logged: dict[str, int] = {}
        self._suffix = log_format(path) if path is not None else ""
        self.node_frames = 0  # the nodes' own frames (not the clock protocol's)
        self.per_request = RequestFrames(codec)  # the same, counted per served request
        self.logged: dict[str, int] = {}  # node frames logged, per message
        self.injected: dict[str, int] = {}  # frames the runner itself put on the bus, per message
        #: frames are logged once the nodes are up (the Ready handshake before is not part of the run)
        self.started = False
        #: called with every frame logged and its time (simulated, or s since the start in real time)
        self.observers: list[Callable[[can.Message, float | None], None]] = []
        self._clock_ids = {codec.frame_id(n) for n in CLOCK_MESSAGES}
        self._buffer: list[tuple[int, int, can.Message]] = []
        self._sender_rank: dict[int, int] = {}
        self._flushed_at = time.monotonic()
        #: added to simulated frame times: the run's wall-clock start in ASC and TRC (see dated_epoch)
        self.epoch_s = dated_epoch(path, time.time()) if path is not None else 0.0

    def _rank(self, arbitration_id: int) -> int:
        rank = self._sender_rank.get(arbitration_id)
        if rank is None:
            name = self.codec.name_of(arbitration_id)
            sender = self.codec.sender(name) if name else None
            rank = NODE_ORDER.index(sender) if sender in NODE_ORDER else len(NODE_ORDER)
            self._sender_rank[arbitration_id] = rank
        return rank

    def record(self, msg: can.Message, sim_time: float | None, injected: bool = False) -> None:
        """A frame the runner received (or sent); ``sim_time`` in lockstep, None in real time. ``injected``:
        the runner put it on the bus itself (a played node's frame), so no live node sent it."""
        if not self.started:
            return
        for observe in self.observers:
            observe(msg, sim_time)
        if sim_time is not None:
            msg.timestamp = sim_time
            self._buffer.append((self._rank(msg.arbitration_id), len(self._buffer), msg))
        else:
            self._write(msg)
        if msg.arbitration_id not in self._clock_ids:
            self.node_frames += 1
            frame_id = -1 if msg.is_extended_id else msg.arbitration_id
            self.per_request.add(frame_id, bytes(msg.data), msg.timestamp)
            name = None if msg.is_extended_id else self.codec.name_of(msg.arbitration_id)
            if name is not None:
                into = self.injected if injected else self.logged
                into[name] = into.get(name, 0) + 1

    def write_now(self, msg: can.Message) -> None:
        """A frame of the runner's own (the lockstep tick), written at once, ahead of the phase it opens."""
        msg.timestamp += self.epoch_s
        self._write(msg)

    def end_phase(self) -> None:
        """Write the frames of one lockstep phase in a fixed sender order (stable within a sender)."""
        self._buffer.sort(key=lambda item: (item[0], item[1]))
        for _, _, msg in self._buffer:
            msg.timestamp += self.epoch_s
            self._write(msg)
        self._buffer.clear()

    def _write(self, msg: can.Message) -> None:
        if self.error is not None or self.writer is None:
            self.frames_logged += self.writer is None
            return
        why = unloggable(msg, self._suffix)
        if why is not None:
            self.not_logged[why] = self.not_logged.get(why, 0) + 1
            return
        try:
            self.writer.on_message_received(msg)
        except OSError as exc:  # a full disk, a file size limit: said once, the run stops (see error)
            self._fail(exc)
            return
        self.frames_logged += 1

    def _fail(self, exc: OSError) -> None:
        if self.error is None:
            self.error = f"{self.path}: cannot write the bus log: {exc.strerror or exc}"

    def flush_if_due(self) -> None:
        """Push what the writer holds to the file every FLUSH_S of wall time (text formats buffer ≈ 8 kB)."""
        now = time.monotonic()
        if now - self._flushed_at < FLUSH_S:
            return
        self._flushed_at = now
        stream = getattr(self.writer, "file", None)
        if stream is not None and self.error is None:
            try:
                stream.flush()
            except OSError as exc:
                self._fail(exc)

    def notes(self) -> list[str]:
        """What the log lacks, in a line (a frame its format cannot hold is counted and skipped)."""
        if not self.not_logged:
            return []
        what = ", ".join(f"{n} {why}" for why, n in sorted(self.not_logged.items()))
        return [f"{sum(self.not_logged.values())} frames not in the {self._suffix} log: {what}"]

    def close(self) -> None:
        if self._buffer:
            self.end_phase()
        if self.writer is None:
            return
        try:
            written = finish_writer(self.writer)
        except OSError as exc:
            self._fail(exc)
            return
        if written is not None and written < self.frames_logged:
            self._fail(OSError(f"{written} of {self.frames_logged} frames written"))
