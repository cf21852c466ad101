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


# -- valid but extreme: every signal of the test's messages at its DBC limits -----------------------------
def _limits(message: str) -> dict[str, tuple[float, float]]:
    return {
        s.name: (float(s.minimum), float(s.maximum))
        for s in DB.get_message_by_name(message).signals
        if s.name not in ("CRC", "AliveCounter")
    }


def _plants(rig):
    node = rig.gearbox
    if hasattr(node, "plant"):
        return [node.plant]
    return [p for rail in node.box.rails.values() for p in rail.plants.values()]


def _out_of_bounds(plant) -> list[str]:
    """What of ``plant``'s state is outside its physical range (the slip bound the plant checks itself)."""
    import math

    from dctsim.plant import state as st

    S, p = plant.S, plant.params
    out = [f"state {k} not finite" for k, v in enumerate(S) if not math.isfinite(float(v))]
    if not -p.full_travel - 1e-3 <= S[st.POSITION] <= p.full_travel + 1e-3:
        out.append(f"sleeve at {S[st.POSITION] * 1e3:.2f} mm")
    for k in (st.P_ACTIVE, st.P_IDLE, st.PS_ACTIVE, st.PS_IDLE):
        if not -1e5 <= S[k] <= 1.05 * p.supply_pressure:
            out.append(f"pressure {k} at {S[k] / 1e5:.1f} bar")
    return out


EXTREME_RIGS = {
    "single": ({}, ("VEH_DriveState", "VEH_ShiftRequest")),
    "gearbox": ({"scenario": str(ROOT / "scenarios/files/drive/kick-down.toml")}, ("VEH_GearboxDrive",)),
}


def _patterns(messages):
    """(name, per tick → {message: signals}): all at the minimum ↔ all at the maximum, then each signal
    alone alternating, at each message's own cycle; all held at the maximum, all held at the minimum."""
    limits = {m: _limits(m) for m in messages}
    cycle = {m: round(CODEC.period_s(m) * 1e3) for m in messages}

    def alternate(which):
        def at(k):
            return {
                m: {s: lim[(k // cycle[m]) % 2] for s, lim in limits[m].items() if which in (None, s)}
                for m in messages
            }

        return at

    yield "all", alternate(None)
    for m in messages:
        for s in limits[m]:
            yield f"{m}.{s}", alternate(s)
    for end, side in (("maximum", 1), ("minimum", 0)):
        yield (
            f"all held at the {end}",
            lambda k, side=side: {m: {s: lim[side] for s, lim in limits[m].items()} for m in messages},
        )


@pytest.mark.parametrize("config", EXTREME_RIGS)
def test_every_played_signal_at_its_dbc_limits_kills_no_node_and_keeps_the_plant_physical(config):
    """Valid frames only — each signal within its DBC range — but at the range's ends and alternating at the
    message's cycle (an output shaft 0 ↔ 16383.75 rpm every 10 ms): each pattern runs 400 ms in process;
    no node raises and every plant's state stays within its physical range at every step."""
    import dctsim

    options, messages = EXTREME_RIGS[config]
    for name, pattern in _patterns(messages):
        with dctsim.Rig(clutch="wet", **options) as rig:
            for k in range(400):
                for message, signals in pattern(k).items():
                    if signals:
                        rig.send(message, **signals)
                rig.step(1)
                bad = [b for plant in _plants(rig) for b in _out_of_bounds(plant)]
                assert not bad, f"{config}, {name}, t = {k} ms: {bad}"
