"""The whole gearbox as a bus node (``GBX`` of the whole-gearbox configuration): takes ``TCU_RailCmd`` and
``VEH_GearboxDrive``, publishes ``GBX_RailPositions`` (1 ms, E2E), ``GBX_ShaftSpeeds`` and ``GBX_Status``
(10 ms).

Pure and time-stepped (the node contract of :mod:`dbc.lockstep`). Its receive protection is the single
gearbox's (:mod:`dctsim.plant.supervision`): a command that fails its E2E check changes nothing, and without
a valid ``TCU_RailCmd`` for the command timeout every solenoid is released (vented) until valid frames come
again.
"""

from __future__ import annotations

from typing import TypedDict

from dctsim.dbc import Codec, Decoded
from dctsim.dbc.layout import COMMAND_SIGNALS, INVALID_POSITION_MM, POSITION_SIGNAL, RAILS, SHAFT_OF_CLUTCH
from dctsim.dbc.lockstep import NodeSummary
from dctsim.plant.gearbox.model import Gearbox
from dctsim.plant.model import RPM, Episode
from dctsim.plant.params import Value
from dctsim.plant.physics.drive import OutputShaft
from dctsim.plant.supervision import (
    COMMAND_TIMEOUT_CYCLES,
    VENTED_FRACTION,
    CommandSupervised,
    CommandSupervision,
    Vent,
)


class RailSummary(TypedDict):
    """One rail at the end: its travel (mm), the plant steps it integrated, the ticks the shift gate refused
    a command, and each of its gears' engagement episodes (phase event times, s)."""

    position_mm: float
    steps: int
    refused: int
    episodes: dict[str, list[Episode]]


class GearboxPlantSummary(NodeSummary, total=False):
    """What the whole gearbox's node reports when it stops (``GBX.json`` of a run). Times in s of its own
    clock; the engaged gears per shaft (``None``: none)."""

    node: str
    configuration: str  # "gearbox"
    clutch: str
    time_s: float
    engaged: dict[str, str | None]
    rails: dict[str, RailSummary]
    command_status: str  # the DBC's GBX_Status.CommandStatus name: Ok, Init, E2eError, Timeout
    vents: list[Vent]
    command_e2e: dict[str, int]
    output_speed_steps_limited: int  # stated output speeds beyond the shaft's acceleration (reached at it)


class GearboxPlantNode(CommandSupervised):
    name = "GBX"
    phase = 0
    receives = ("TCU_RailCmd", "VEH_GearboxDrive")

    def __init__(
        self,
        codec: Codec,
        clutch: str = "wet",
        engaged: tuple[str, ...] = (),
        drive: tuple[float, float, str | None] | None = None,
        *,
        period_s: float = 1e-3,
        command_timeout_cycles: int = COMMAND_TIMEOUT_CYCLES,
        alignment: float = 0.25,
        params: str | None = None,
        overrides: dict[str, Value] | None = None,
    ):
        """``engaged``: the gears engaged at the start; ``drive``: the start's (output speed, engine speed,
        rad/s, the shaft behind the closed clutch); ``params``/``overrides``: the 4th-gear parameter file
        (default ``clutch``'s) and changes to it, for every gear."""
        self.codec = codec
        self.box = Gearbox(
            clutch, alignment=alignment, path=params, engaged=engaged, drive=drive, overrides=overrides
        )
        self.period = period_s
        self.supervision = CommandSupervision(codec, "TCU_RailCmd", command_timeout_cycles)
        self._commands: dict[str, tuple[bool, bool]] = dict.fromkeys(RAILS, (False, False))
        self.counter = 0
        self.every = {
            name: max(1, round(codec.period_s(name) / period_s))
            for name in ("GBX_RailPositions", "GBX_ShaftSpeeds", "GBX_Status")
        }
        #: what the vehicle last stated: output speed, engine speed (rpm), the shaft behind the closed clutch
        self._stated: tuple[float, float, str | None] | None = None
        self.output = OutputShaft(self.box.output_speed)
        #: fault injection: rail → when its sensor fails (it reads its invalid value from then on), s
        self.failed_sensors: dict[str, float] = {}
        self.done = False

    def fail_sensor(self, rail: str, at_s: float = 0.0) -> None:
        """Fault injection: ``rail``'s position sensor fails at ``at_s`` (it sends the signal's minimum, its
        "invalid")."""
        self.failed_sensors[rail] = at_s

    def seize(self, rail: str, seized: bool = True) -> None:
        """Fault injection: ``rail``'s fork seizes where it is (or frees again)."""
        self.box.seize(rail, seized)

    def warm_up(self) -> None:
        """Before a real-time start: load the compiled plant step and make every gear's plant (a plant made
        mid-run, or the first call of the step, would make a tick late by tens of milliseconds)."""
        self.box.make_plants()
        scratch = Gearbox(self.box.clutch)
        scratch.make_plants()
        for rail in RAILS:
            scratch.command(rail, toward_plus=True)
        for k in range(1, 13):
            scratch.advance_to(k * 1e-3)

    def on_frame(self, frame: Decoded, t: float) -> None:
        if frame.name == "TCU_RailCmd":
            if not self.supervision.receive(frame, t):
                return
            s = frame.signals
            changed = False
            for rail, (minus, plus) in COMMAND_SIGNALS.items():
                held = (bool(s[minus]), bool(s[plus]))
                if held != self._commands[rail]:
                    self._commands[rail] = held
                    changed = True
            if changed and self.supervision.taking:
                self._apply()  # (unchanged, the gearbox holds them: applied while OK, re-applied on recovery)
        elif frame.name == "VEH_GearboxDrive":
            s = frame.signals
            clutch = SHAFT_OF_CLUTCH.get(int(s["ClosedClutch"]))
            output, engine = float(s["OutputShaftSpeed"]), float(s["EngineSpeed"])
            if (output, engine, clutch) != self._stated:
                self._stated = (output, engine, clutch)
                self.output.state(output / RPM, self.period)  # the output shaft follows in step()
                self.box.set_drive(self.box.output_speed, engine / RPM, clutch)

    def _apply(self) -> None:
        for rail, (minus, plus) in self._commands.items():
            self.box.command(rail, minus, plus)

    def _supervise(self, t: float) -> None:
        """Release every solenoid when TCU_RailCmd is lost (E2E invalid, or none valid for the timeout)."""
        change = self.supervision.update(t)
        if change == "vent":
            for rail in RAILS:
                self.box.command(rail)
        elif change == "recover":
            self._apply()

    def step(self, t: float) -> list[tuple[str, bytes]]:
        self._supervise(t)
        output = self.output.follow()
        if output is not None and self._stated is not None:
            self.box.set_drive(output, self.box.engine_speed, self.box.driving)
        self.box.advance_to(t)
        if self.supervision.lost:
            self.supervision.vented(t, self.box.cylinders_below(VENTED_FRACTION))
        k = round(t / self.period)
        out = []
        if k % self.every["GBX_Status"] == 0:
            out.append(("GBX_Status", self.codec.encode("GBX_Status", self.supervision.status_signals())))
        if k % self.every["GBX_RailPositions"] == 0:
            positions = {signal: self.box.position_mm(r) for r, signal in POSITION_SIGNAL.items()}
            for r, at_s in self.failed_sensors.items():
                if t >= at_s - 1e-9:
                    positions[POSITION_SIGNAL[r]] = INVALID_POSITION_MM
            data = self.codec.encode("GBX_RailPositions", positions, self.counter, saturate=True)
            out.append(("GBX_RailPositions", data))
            self.counter += 1
        if k % self.every["GBX_ShaftSpeeds"] == 0:
            speeds = {
                "OddShaftSpeed": abs(self.box.shaft_speed("odd")) * RPM,
                "EvenShaftSpeed": abs(self.box.shaft_speed("even")) * RPM,
                "OutputShaftSpeed": self.box.output_speed * RPM,
            }
            out.append(("GBX_ShaftSpeeds", self.codec.encode("GBX_ShaftSpeeds", speeds, saturate=True)))
        return out

    def summary(self) -> GearboxPlantSummary:
        box = self.box
        rails: dict[str, RailSummary] = {
            rail: {
                "position_mm": box.position_mm(rail),
                "steps": r.steps,
                "refused": r.refused,
                "episodes": {gear: p.episodes() for gear, p in r.plants.items()},
            }
            for rail, r in box.rails.items()
        }
        return {
            "node": self.name,
            "configuration": "gearbox",
            "clutch": box.clutch,
            "time_s": box.time,
            "engaged": dict(box.engaged_gears()),
            "rails": rails,
            "command_status": self.supervision.label(),
            "vents": self.vents,
            "command_e2e": dict(self.e2e.counts),
            **({"output_speed_steps_limited": self.output.limited} if self.output.limited else {}),
        }
