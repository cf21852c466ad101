"""The rig in lockstep with our TCU: the gearbox steps in the rig's process, the bus runs between it and the
ECU's process.

A lockstep tick is a chain — the gearbox's frames, then the TCU's commands — and with the gearbox as a
process of its own each tick crossed four socket hops (tick → GBX, GBX → hub, hub → TCU, TCU → hub) and
three processes shared the two cores. Here the rig, which is the bus (the lockstep hub), is also the gearbox:
it steps the gearbox node, puts the tick, the test's frames, the gearbox's frames and the gearbox's ack on
the bus as one batch, and the TCU (``dctsim ecu --chain-after GBX``) runs on that ack as it would on the
gearbox process's; its commands come back and reach the gearbox through the codec's receive checks, as a
node's bus would deliver them. Two hops a tick. The TCU sees exactly the frames, in the order, that the
gearbox process sends it (the same node code, the same lockstep order), so the run is the batch run's to
the last digit. Inside :func:`~scenarios.rig.kept.kept_processes` the TCU process and the hub go on to the
next rig, which resets the TCU (:mod:`scenarios.rig.kept`).
"""

from __future__ import annotations

from typing import Any

import can

from dctsim.dbc import Codec
from dctsim.dbc.lockstep import CONTROL_RESET, NODE_ORDER, TICK_COUNTER_MODULO
from dctsim.ground.errors import RigSetupError, RunError
from dctsim.scenarios.format.scenario import Scenario
from dctsim.scenarios.format.spec import Fault
from dctsim.scenarios.nodes.assembly import build_nodes, scenario_calibration
from dctsim.scenarios.nodes.faults import FaultyNode
from dctsim.scenarios.nodes.snapshots import snapshot_values
from dctsim.scenarios.process.control import reset_line
from dctsim.scenarios.process.frames import accept_frame, frame
from dctsim.scenarios.rig import kept
from dctsim.scenarios.rig.engines import OverTheBus, TickFrames
from dctsim.scenarios.run.session import BusSession
from dctsim.scenarios.run.supervisor import startup_timeout


class GearboxHere(OverTheBus):
    """The gearbox node in this process, our TCU a process on the hub (see the module)."""

    def _processes(self, ecu: Any) -> tuple[str, ...]:
        return ("TCU",)

    def __init__(self, scenario: Scenario, codec: Codec, *, ecu: Any, clock: str | None, **options: Any):
        nodes = build_nodes(scenario.with_(max_s=1.0), codec, trace=False)
        self.gearbox = nodes.gearbox
        self.gbx = nodes.gbx if isinstance(nodes.gbx, FaultyNode) else FaultyNode(nodes.gbx, [], codec)
        self._receives = {codec.frame_id(n) for n in self.gbx.receives}
        self.rejected: dict[str, dict[str, int]] = {}  # what the TCU sent that the DBC refuses, by reason
        self._rank = {n: i for i, n in enumerate(NODE_ORDER)}
        #: the kind of rig whose processes this one may take over and hand on (kept_processes)
        self._kind = (scenario.configuration, scenario_calibration(scenario).fast_period_ms * 1e-3)
        self._keep = options.get("nvm") is None  # a TCU with an NVM file starts and ends its own
        self._kept = kept.take(self._kind) if self._keep else None
        self._sound = True  # the TCU answered every tick: it may go on to the next rig
        try:
            super().__init__(scenario, codec, ecu=ecu, clock=clock, **options)
        except RigSetupError:
            if self._kept is None:
                raise
            self._kept = None  # the kept TCU did not come back (it was dying): this rig starts its own
            super().__init__(scenario, codec, ecu=ecu, clock=clock, **options)

    def _session(self, ecu: Any) -> BusSession:
        return self._kept if self._kept is not None else super()._session(ecu)

    def _start(self, scenario: Scenario, ecu: Any, clock: str | None, node_timeout_s: float, nvm: Any):
        path = self._scenario_file(scenario, "lockstep")
        self._sound = False  # until it has come up
        if self._kept is None:
            args = self._tcu_args(path, "lockstep", nvm)
            self.supervisor.start_node("TCU", [*args, "--chain-after", "GBX"], control=True)
        else:  # the previous rig's TCU: built afresh from this rig's scenario, at tick 0 again
            stdin = self.supervisor.procs["TCU"].stdin
            assert stdin is not None
            stdin.write(reset_line(str(path)))
            stdin.flush()
            self.master.send("SIM_Control", {"Command": CONTROL_RESET}, None)
        try:
            self.session.ready(startup_timeout(node_timeout_s + 30))
        except RunError as exc:
            raise RigSetupError(f"the rig's ECU did not come up: {exc}") from None
        self._sound = True
        return "lockstep", -1

    def close(self) -> list[str]:
        """Hand the TCU and the hub on to the next rig (kept_processes), or stop them."""
        tcu = self.supervisor.procs.get("TCU")
        if self._keep and self._sound and tcu is not None and tcu.poll() is None and kept.keeping():
            self.log.observers.clear()
            self.log.close()
            kept.give(self._kind, self.session)
            return []
        return super().close()

    def tick(self, k: int, t: float, played: list[tuple[str, bytes]]) -> TickFrames:
        codec = self.codec
        own = [(t, name, data) for name, data in self.gbx.step(t)]
        tick = {"SimTime": round(t * 1e6), "TickCounter": k % TICK_COUNTER_MODULO, "Phase": 0}
        batch = [frame(codec, "SIM_Tick", codec.encode("SIM_Tick", tick), t)]
        batch += [frame(codec, name, data, t) for name, data in played]
        batch += [frame(codec, name, data, t) for _, name, data in own]
        if self.gbx.killed_s is None:  # the gearbox's ack, on which the TCU runs its tick
            ack = {"TickCounter": k % TICK_COUNTER_MODULO, "Ready": 0, "Done": int(self.gbx.done)}
            batch.append(frame(codec, "GBX_TickAck", codec.encode("GBX_TickAck", ack)))
        else:  # a killed gearbox acks no more: the TCU's tick is its own phase, as after a node's death
            batch.append(frame(codec, "SIM_Tick", codec.encode("SIM_Tick", {**tick, "Phase": 1}), t))
        try:
            self.bus.send_batch(batch)  # type: ignore[attr-defined]
        except can.CanError as exc:
            raise RigSetupError(f"the rig stopped at t = {t * 1e3:.1f} ms: cannot send: {exc}") from None
        for name, data in played:  # the gearbox hears the test's frames after its step, as over the bus
            self._to_gearbox(frame(codec, name, data, t), t)
        self._sound = False  # until the TCU has acked this tick
        try:
            self.master.pump(
                lambda: self.master.has_acked("TCU", k % TICK_COUNTER_MODULO),
                f"TCU to finish tick {k}",
                t,
                self.master.node_timeout,
            )
        except RunError as exc:
            raise RigSetupError(f"the rig stopped at t = {t * 1e3:.1f} ms: {exc}") from None
        self._sound = True
        self.log.end_phase()
        self.master.final_time_s = t
        frames = [(t, name, data) for name, data in played] + own + self._pending
        self._pending.clear()
        frames.sort(key=lambda f: self._rank.get(codec.sender(f[1]), len(NODE_ORDER)))
        return frames

    def _seen(self, msg: can.Message, sim_time: float | None) -> None:
        """A frame from the bus (the TCU's): kept for the test, delivered to the gearbox if it wants it."""
        super()._seen(msg, sim_time)
        if msg.arbitration_id in self._receives:
            self._to_gearbox(msg, sim_time or 0.0)

    def _to_gearbox(self, msg: can.Message, t: float) -> None:
        decoded = accept_frame(self.codec, msg, self.rejected)
        if decoded is not None and decoded.name in self.gbx.receives:
            self.gbx.on_frame(decoded, t)

    def inject(self, fault: Fault, sender: str) -> None:
        if sender == "GBX":
            self.gbx.faults.append(fault)
        else:
            super().inject(fault, sender)

    def plant_state(self) -> dict[str, Any]:
        return snapshot_values(self.gearbox)
