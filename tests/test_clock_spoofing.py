"""Another sender on the clock protocol's own IDs during a lockstep run (public inputs: any client of the
bus): forged TickAcks are counted and never acted on — the run is the clean run, its log the clean log plus
the forged frames — and a forged SIM_Tick, which puts a node out of step, ends the run within the node
timeout with the forgery named."""

from __future__ import annotations

import threading
from pathlib import Path

import can
import pytest

from dctsim.dbc import Codec
from dctsim.scenarios.format.scenario import load_scenario
from dctsim.scenarios.run.runner import Runner
from dctsim.scenarios.transport.bus import open_bus

pytestmark = pytest.mark.slow

SCENARIO = Path(__file__).parent.parent / "scenarios/files/table3/wet_up_sleeve_override_a25.toml"
CODEC = Codec()


class Rogue:
    """A client of the run's bus that sends ``frames`` once the run has reached ``at_ms`` simulated."""

    def __init__(self, frames: list[can.Message], at_ms: int = 50):
        self.frames, self.at_ms = frames, at_ms
        self.url: str | None = None
        self.thread: threading.Thread | None = None

    def progress(self, text: str) -> None:
        if text.startswith("bus ws://"):
            self.url = text.split()[1].rstrip(";")
        elif text.startswith("t =") and float(text.split()[2]) >= self.at_ms and self.thread is None:
            self.thread = threading.Thread(target=self._send)
            self.thread.start()

    def _send(self) -> None:
        assert self.url is not None
        bus = open_bus(self.url)
        try:
            for msg in self.frames:
                bus.send(msg)
        finally:
            bus.shutdown()


def _frame(name: str, signals: dict) -> can.Message:
    return can.Message(
        arbitration_id=CODEC.frame_id(name), data=CODEC.encode(name, signals), is_extended_id=False
    )


def test_forged_tick_acks_are_counted_and_never_acted_on(tmp_path):
    sc = load_scenario(SCENARIO)
    clean = Runner(sc, clock="lockstep", out=tmp_path / "clean").run()
    forged = [_frame("GBX_TickAck", {"TickCounter": 0xFFFFFF, "Ready": 0, "Done": 0}) for _ in range(30)]
    rogue = Rogue(forged, at_ms=0)
    result = Runner(sc, clock="lockstep", out=tmp_path / "rogue", progress=rogue.progress).run()
    assert rogue.thread is not None
    rogue.thread.join(10)
    assert result.ok, result.verdict
    assert result.rejected["GBX_TickAck"] == {"forged": 30}
    assert any(
        "30 forged clock frames (30 GBX_TickAck)" in n and "not the run's deterministic" in n
        for n in result.notes
    )
    assert result.engagements[0].duration_ms == clean.engagements[0].duration_ms
    # the log is the clean log with the forged frames (on the bus, so logged) in it
    mark = f"{CODEC.frame_id('GBX_TickAck'):03X}#{forged[0].data.hex().upper()}"
    lines = (tmp_path / "rogue" / "bus.log").read_text().splitlines()
    assert sum(mark in ln for ln in lines) == 30
    kept = [ln for ln in lines if mark not in ln]
    assert kept == (tmp_path / "clean" / "bus.log").read_text().splitlines()


def test_forged_ticks_out_of_sequence_are_refused_by_the_nodes_and_named_by_the_run(tmp_path):
    sc = load_scenario(SCENARIO)
    seen: list[str] = []
    ahead = _frame("SIM_Tick", {"SimTime": 0, "TickCounter": 10_000, "Phase": 0})
    rogue = Rogue([ahead] * 3, at_ms=20)

    def progress(text: str) -> None:
        seen.append(text)
        rogue.progress(text)

    result = Runner(sc, clock="lockstep", out=tmp_path / "o", progress=progress).run()
    assert rogue.thread is not None
    rogue.thread.join(10)
    assert result.ok, result.verdict
    assert result.rejected["SIM_Tick"] == {"forged": 3}
    assert any("a forged SIM_Tick on the bus" in t for t in seen)
    assert any("3 forged clock frames (3 SIM_Tick)" in n for n in result.notes)
    for node in ("GBX", "VEH"):  # phase 0's nodes saw them, not their next tick: refused, counted
        assert result.nodes[node]["frames_rejected"]["SIM_Tick"] == {"sequence": 3}


class _Silent(can.BusABC):
    """A bus that delivers ``frames`` and then nothing."""

    def __init__(self, frames):
        self.frames = list(frames)
        super().__init__(channel="silent")

    def _recv_internal(self, timeout):
        return (self.frames.pop(0) if self.frames else None), False

    def send(self, msg, timeout=None):
        pass


class _Nodes:
    live = ("GBX", "VEH", "TCU")

    def __init__(self):
        self.killed = {}

    def check_alive(self):
        pass


def test_a_stall_after_a_forged_tick_names_the_forgery():
    """A forged SIM_Tick with the very next counter is one a node cannot tell from the master's: it runs it
    and refuses the real one, and the run waits for an ack that never comes — the timeout then names the
    forgery instead of leaving a silent stall."""
    from dctsim.ground.errors import RunError
    from dctsim.scenarios.run.buslog import BusLog
    from dctsim.scenarios.run.timemaster import TimeMaster

    tick = _frame("SIM_Tick", {"SimTime": 1000, "TickCounter": 1, "Phase": 0})
    master = TimeMaster(_Silent([tick]), CODEC, BusLog(None, CODEC), _Nodes(), clock="lockstep")
    with pytest.raises(
        RunError,
        match=r"waiting for GBX .* \(1 forged clock frames \(1 SIM_Tick\): the "
        r"nodes may be out of step\)",
    ):
        master.pump(lambda: False, "GBX to finish tick 1 phase 0", 0.001, timeout_s=0.2)
