"""The gearbox as a bus node (``GBX``): takes TCU_SyncCmd, publishes its sensor frames at their DBC cycle
times.

Pure and time-stepped (the node contract of :mod:`dbc.lockstep`): the same object runs in batch, lockstep
and real time. Anything that speaks the DBC can drive it.
"""

from __future__ import annotations

from dctsim.dbc import Codec, Decoded
from dctsim.dbc.lockstep import NodeSummary
from dctsim.plant.model import RPM, Episode, Plant
from dctsim.plant.params import PlantParams, clutch_name
from dctsim.plant.physics.drive import OutputShaft
from dctsim.plant.single.io import SENSOR_MESSAGES, command_from_signals, sensor_signals
from dctsim.plant.supervision import (
    COMMAND_TIMEOUT_CYCLES,
    VENTED_FRACTION,
    CommandSupervised,
    CommandSupervision,
    Vent,
)

#: command changes kept for the comparison of two runs (a rogue node toggling at 1 kHz fills it in 100 s)
MAX_COMMAND_CHANGES = 100_000


class SynchroniserPlantSummary(NodeSummary, total=False):
    """What the gearbox node reports when it stops (``GBX.json`` of a run). Times in s of its own clock."""

    node: str
    clutch: str
    shift: str
    alignment: float
    engaged: bool
    phase: str
    time_s: float
    events: Episode
    episodes: list[Episode]
    drive_changes: list[list[float]]  # [t, output rpm, other-shaft gear]
    command_status: str  # the DBC's GBX_Status.CommandStatus name: Ok, Init, E2eError, Timeout
    vents: list[Vent]
    command_e2e: dict[str, int]
    ignored_engaged_gears: list[int]
    tool_switch_ins_refused: int  # excitation switch-ins beyond one per engagement
    output_speed_steps_limited: int  # stated output speeds beyond the shaft's acceleration (reached at it)
    drive_changes_total: int  # when more came than drive_changes keeps


class SynchroniserPlantNode(CommandSupervised):
    name = "GBX"
    phase = 0  # inputs: sensors are sampled before the TCU's control task of the same tick
    receives = ("TCU_SyncCmd", "VEH_DriveState")

    def __init__(
        self,
        params: PlantParams,
        shift: str,
        alignment: float,
        codec: Codec,
        *,
        trace: bool = False,
        period_s: float = 1e-3,
        expected_duration_s: float = 0.4,
        later_alignments: tuple = (),
        command_timeout_cycles: int = COMMAND_TIMEOUT_CYCLES,
    ):
        self.codec = codec
        self.params = params
        self.shift = shift
        self.alignment = alignment
        self.later_alignments = tuple(later_alignments)
        self.plant = Plant(
            params,
            shift,
            alignment,
            trace=trace,
            trace_capacity_s=expected_duration_s,
            later_alignments=self.later_alignments,
        )
        #: other-shaft gear → ratio (the two the parameter set knows); 0 = neutral
        self.ratios = {3: params.upshift_ratio, 5: params.downshift_ratio}
        self.engaged_gear = 3 if shift == "up" else 5
        self._speed_tolerance_rpm = 0.5 * codec.resolution("VEH_DriveState", "OutputShaftSpeed")
        self.drive_changes: list[tuple[float, float, int]] = []
        self.drive_changes_total = 0
        self.output = OutputShaft(self.plant.hub_speed)
        self.ignored_gears: set[int] = set()
        self.supervision = CommandSupervision(codec, "TCU_SyncCmd", command_timeout_cycles)
        self._pending = (False, False, False)  # the latest valid command (taken again after a vent)
        self.status_every = max(1, round(codec.period_s("GBX_Status") / period_s))
        self.period = period_s
        self.every = {name: max(1, round(codec.period_s(name) / period_s)) for name in SENSOR_MESSAGES}
        self.counters = dict.fromkeys(SENSOR_MESSAGES, 0)
        #: (t, active, idle, excite) at each change of the valid command (and its first)
        self.commands: list[tuple[float, bool, bool, bool]] = []
        self.done = False  # the gearbox never finishes by itself

    def warm_up(self) -> None:
        """Run the compiled step once on a throwaway plant, so the first real-time tick is not late."""
        scratch = SynchroniserPlantNode(
            self.params, self.shift, self.alignment, self.codec, period_s=self.period
        )
        scratch.plant.command(True, False, True)
        for k in range(12):
            scratch.step(k * self.period)
        self.plant.load_kernels()  # the step, and the hold at rest a real-time run reaches later

    def on_frame(self, frame: Decoded, t: float) -> None:
        """TCU_SyncCmd → the actuator command, held until the next one; VEH_DriveState → hub and drum
        speeds when they change beyond the signal's resolution (t in s)."""
        if frame.name == "TCU_SyncCmd":
            if not self.supervision.receive(
                frame, t
            ):  # CRC, counter (debounced): a bad frame changes nothing
                return
            active, idle, excite = command_from_signals(frame.signals)
            if self.supervision.taking:
                self.plant.command(active, idle, excite)
            changed = self._pending != (active, idle, excite) or not self.commands
            if changed and len(self.commands) < MAX_COMMAND_CHANGES:
                self.commands.append((t, active, idle, excite))  # the changes only, and not without end
            self._pending = (active, idle, excite)
        elif frame.name == "VEH_DriveState":
            rpm = float(frame.signals["OutputShaftSpeed"])
            gear = int(frame.signals["EngagedGear"])
            if gear != 0 and gear not in self.ratios:
                self.ignored_gears.add(
                    gear
                )  # a ratio the parameter set does not know: keep the drum as it is
                gear = self.engaged_gear
            if abs(rpm - self.output.stated * RPM) > self._speed_tolerance_rpm or gear != self.engaged_gear:
                if gear != self.engaged_gear:
                    self.engaged_gear = gear
                    self.plant.set_drive(self.plant.hub_speed, self.ratios.get(gear))
                self.output.state(rpm / RPM, self.period)  # the hub follows in step(), at a bounded rate
                self.drive_changes_total += 1
                if len(self.drive_changes) < MAX_COMMAND_CHANGES:
                    self.drive_changes.append((t, rpm, gear))

    def _supervise(self, t: float) -> None:
        """Vent (both solenoids off) when TCU_SyncCmd is lost: E2E invalid, or nothing valid for 5 cycles.
        The command is taken again once valid frames arrive. The excitation tool keeps its coupling: it steps
        in once per engagement (:meth:`Plant.command`), so a vent must not cost the engagement its tool."""
        change = self.supervision.update(t)
        if change == "vent":
            self.plant.command(excitation=self.plant.excitation)  # the solenoids vent; the tool stays put
        elif change == "recover":
            self.plant.command(*self._pending)

    def step(self, t: float) -> list[tuple[str, bytes]]:
        """Integrate to ``t`` (s) and return the sensor frames due at ``t``."""
        self._supervise(t)
        hub = self.output.follow()
        if hub is not None:
            self.plant.set_drive(hub, self.ratios.get(self.engaged_gear))
        self.plant.advance_to(t)
        k = round(t / self.period)
        sensors = self.plant.sensors()
        if self.supervision.lost:
            limit = VENTED_FRACTION * self.params.supply_pressure / 1e5
            self.supervision.vented(t, sensors.cylinder1_bar < limit and sensors.cylinder2_bar < limit)
        out = []
        if k % self.status_every == 0:
            out.append(("GBX_Status", self.codec.encode("GBX_Status", self.supervision.status_signals())))
        for name in SENSOR_MESSAGES:
            if k % self.every[name] == 0:
                counter = self.counters[name] if self.codec.is_protected(name) else None
                out.append(
                    (name, self.codec.encode(name, sensor_signals(sensors, name), counter, saturate=True))
                )
                self.counters[name] += 1
        return out

    def summary(self) -> SynchroniserPlantSummary:
        """Phase event times (s, None if not reached) and the end state, JSON-ready."""
        out: SynchroniserPlantSummary = {
            "node": self.name,
            "clutch": clutch_name(self.params),
            "shift": self.shift,
            "alignment": self.alignment,
            "engaged": self.plant.engaged,
            "phase": self.plant.phase,
            "time_s": self.plant.time,
            "events": self.plant.events(),
            "episodes": self.plant.episodes(),
            "drive_changes": [list(c) for c in self.drive_changes],
            "command_status": self.supervision.label(),
            "vents": self.vents,
            "command_e2e": dict(self.e2e.counts),
            "ignored_engaged_gears": sorted(self.ignored_gears),
            "tool_switch_ins_refused": self.plant.tool_switch_ins_refused,
        }
        # what the vehicle stated that the plant could not take as stated, only when it happened
        if self.output.limited:
            out["output_speed_steps_limited"] = self.output.limited
        if self.drive_changes_total > len(self.drive_changes):
            out["drive_changes_total"] = self.drive_changes_total
        return out
