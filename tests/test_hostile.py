"""A hostile node on the bus: a seeded flood of frames of every class — any ID, DLC 0–8 (FD up to 64 bytes),
remote, error, extended and FD frames, any payload — put on the local bus during a lockstep run. Every node
keeps running, the engagement completes or fails safe with a reported fault, each node's count of refused
frames is what the flood sent it (counted here from the DBC and the frame classes), and the log lacks
nothing.

Frames that are well-formed messages of the bus contract without E2E protection are not drawn: CAN has no
sender authentication, so a well-formed request, drive state or clock frame is obeyed by design. Corrupt
frames of the E2E-protected messages are drawn: their CRCs fail and the receivers' E2E state counts them."""

import random
import threading
from pathlib import Path

import can
import cantools
import pytest

from dctsim.dbc import Codec
from dctsim.scenarios.format import load_scenario
from dctsim.scenarios.run.batch import run_sequence
from dctsim.scenarios.run.runner import Runner
from dctsim.scenarios.transport.bus import open_bus

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[1]
CODEC = Codec()
DB = cantools.database.load_file(str(CODEC.path))
#: what each node listens to (GBX_Status is for a vehicle-side display and diagnostics: no node acts on it)
RECEIVES = {
    "GBX": ("TCU_SyncCmd", "VEH_DriveState"),
    # in lockstep on the local bus the TCU runs each tick on the acks of GBX and VEH: it takes those too
    "TCU": (
        "GBX_SleevePosition",
        "GBX_Pressures",
        "GBX_Speeds",
        "VEH_ShiftRequest",
        "GBX_TickAck",
        "VEH_TickAck",
        "TST_DiagRequest",  # its diagnostic requests (ISO-TP frames of 1 to 8 bytes)
        "TST_DiagFunctional",
    ),
    "VEH": ("TCU_SyncStatus",),
}
DIAGNOSTIC = ("TST_DiagRequest", "TST_DiagFunctional", "TCU_DiagResponse")
CLOCK = ("SIM_Tick", "SIM_Control")
FD_LENGTHS = (0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64)


def _reason(msg: can.Message) -> str | None:
    """Why a receiver must refuse ``msg`` (None: it may take it), from the DBC and the frame's class."""
    if msg.is_error_frame:
        return "error"
    if msg.is_remote_frame:
        return "remote"
    if msg.is_fd:
        return "fd"
    if msg.is_extended_id:
        return "extended"
    m = DB.get_message_by_frame_id(msg.arbitration_id)
    if m.name in DIAGNOSTIC:  # an ISO-TP frame: any length but none; its bytes are the transport's
        return "short" if len(msg.data) == 0 else None
    if len(msg.data) < m.length:
        return "short"
    values = m.decode(bytes(msg.data[: m.length]), decode_choices=False)
    for sig in m.signals:  # a value table spanning the signal's whole range is its enumeration
        spans = sig.choices and set(sig.choices) >= set(range(int(sig.minimum), int(sig.maximum) + 1))
        if spans and int(values[sig.name]) not in sig.choices:
            return "value"
    return None


def _flood(n: int, seed: int, corrupt_protected: bool) -> list[can.Message]:
    rng = random.Random(seed)
    ids = [m.frame_id for m in DB.messages]
    out = []
    while len(out) < n:
        extended = rng.random() < 0.1
        frame_id = rng.choice(ids) if rng.random() < 0.5 else rng.randrange(1 << (29 if extended else 11))
        fd = rng.random() < 0.05
        length = rng.choice(FD_LENGTHS) if fd else rng.randrange(9)
        msg = can.Message(
            arbitration_id=frame_id,
            is_extended_id=extended,
            is_remote_frame=not fd and rng.random() < 0.05,
            is_error_frame=rng.random() < 0.03,
            is_fd=fd,
            dlc=length,
            data=bytes(rng.randrange(256) for _ in range(length)),
        )
        if msg.is_remote_frame:
            msg.data = bytearray()
        name = CODEC.name_of(frame_id) if not extended else None
        if name and not CODEC.is_protected(name) and _reason(msg) is None:
            continue  # a well-formed unprotected contract frame: obeyed by design, not drawn
        if name and CODEC.is_protected(name) and _reason(msg) is None and not corrupt_protected:
            continue
        out.append(msg)
    return out


class Flood:
    """A FrameSource that plays nobody and puts ``frames`` on the bus, spread over the first ``span_s``."""

    nodes: tuple[str, ...] = ()

    def __init__(self, frames, span_s, end_s):
        self.frames, self.end_s = frames, end_s
        ticks = round(span_s / 1e-3)
        self.by_tick = {}
        for i, msg in enumerate(frames):
            self.by_tick.setdefault((i % ticks, i // ticks % 2), []).append(msg)

    def as_run(self, scenario, clock):
        return scenario.with_(clock=clock, max_s=max(scenario.max_s, self.end_s + 0.05))

    def lockstep_frames(self, tick, phase, t):
        return [
            can.Message(
                arbitration_id=m.arbitration_id,
                is_extended_id=m.is_extended_id,
                is_remote_frame=m.is_remote_frame,
                is_error_frame=m.is_error_frame,
                is_fd=m.is_fd,
                dlc=m.dlc,
                data=m.data,
                timestamp=t,
            )
            for m in self.by_tick.get((tick, phase), ())
        ]

    def requests(self, tcu=None):
        return []

    def start(self, url):  # lockstep only
        raise AssertionError

    def finished(self):
        return True

    def close(self):
        return None


#: malformed acks from a client of its own (the runner's time master never hears the frames it sends itself)
ROGUE_ACKS = [
    can.Message(arbitration_id=CODEC.frame_id(name), is_extended_id=False, **kind)
    for name in ("GBX_TickAck", "TCU_TickAck", "VEH_TickAck")
    for kind in (
        {"data": b""},
        {"data": b"\x01"},
        {"is_remote_frame": True, "dlc": 4},
        {"is_error_frame": True},
    )
] * 25


@pytest.mark.parametrize("corrupt_protected", [False, True], ids=["malformed", "with-corrupt-e2e-frames"])
def test_a_flood_of_hostile_frames_kills_no_node_and_each_refusal_is_counted(tmp_path, corrupt_protected):
    """Malformed frames alone change nothing: the engagement completes. Corrupt frames of the E2E-protected
    messages among them (CRC failing, three in a row now and then) end it in SafeState with the E2E fault."""
    frames = _flood(100_000, seed=1, corrupt_protected=corrupt_protected)
    flood = Flood(frames, span_s=0.4, end_s=0.6)
    scenario = load_scenario(ROOT / "scenarios" / "files" / "table3" / "wet_up_open_loop_a25.toml")
    senders = []

    def on_progress(text):
        if text.startswith("bus ws://") and not senders:
            url = text.split()[1].rstrip(";")

            def send():
                bus = open_bus(url)
                try:
                    for msg in ROGUE_ACKS:
                        bus.send(msg)
                finally:
                    bus.shutdown()

            senders.append(threading.Thread(target=send))
            senders[0].start()

    runner = Runner(scenario, clock="lockstep", out=tmp_path / "out", source=flood, progress=on_progress)
    result = runner.run()
    senders[0].join(10)
    assert result.errors == []
    expected = {node: {} for node in RECEIVES}
    for msg in frames:
        name = None if msg.is_extended_id else CODEC.name_of(msg.arbitration_id)
        reason = _reason(msg) if name else None
        for node, receives in RECEIVES.items():
            if reason is not None and (name in receives or name in CLOCK):
                per = expected[node].setdefault(name, {})
                per[reason] = per.get(reason, 0) + 1
    for node in RECEIVES:
        figures = result.nodes[node]
        assert figures["frames_missing"] == 0, node
        assert figures["frames_rejected"] == expected[node], node
    acks = ("GBX_TickAck", "TCU_TickAck", "VEH_TickAck")
    assert result.rejected == {name: {"short": 50, "remote": 25, "error": 25} for name in acks}
    assert result.frames_logged >= len(frames)
    (engagement,) = result.engagements
    if corrupt_protected:
        assert (engagement.sync_state, engagement.fault_code) == ("SafeState", "SleeveSignalE2E")
    else:  # exactly the engagement of a run without the flood
        (quiet,), _ = run_sequence(scenario)
        assert engagement.engaged and engagement.fault_code == "None"
        assert engagement.duration_ms == quiet.duration_ms
