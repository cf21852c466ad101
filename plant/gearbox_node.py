"""The whole gearbox as a bus node (``GBX`` of the whole-gearbox configuration): takes ``TCU_RailCmd`` and
``VEH_GearboxDrive``, publishes ``GBX_RailPositions`` (1 ms, E2E), ``GBX_ShaftSpeeds`` and ``GBX_Status``
(10 ms).

Pure and time-stepped (the node contract of :mod:`dbc.lockstep`). Its receive protection is the single
gearbox's: a command that fails its E2E check changes nothing, and without a valid ``TCU_RailCmd`` for
:data:`~plant.node.COMMAND_TIMEOUT_CYCLES` cycles every solenoid is released (vented) until valid frames
come again.
"""

from __future__ import annotations

from typing import Any

from dctsim.dbc import Codec, Decoded
from dctsim.dbc.e2e import E2EReceiver
from dctsim.dbc.rails import COMMAND_SIGNALS, POSITION_SIGNAL
from dctsim.plant.gearbox import GEARS, RAILS, SHAFTS, Gearbox
from dctsim.plant.model import RPM
from dctsim.plant.node import COMMAND_TIMEOUT_CYCLES, LOST, STATUS_CHOICES, command_status

#: gear codes of the DBC's gear signals (0 none, 8 reverse)
GEAR_CODES = {**{g: int(g) for g in GEARS if g != "R"}, "R": 8}
CLUTCHES = {0: None, 1: "odd", 2: "even"}
#: GBX_RailPositions: a sensor's "invalid", the signal's minimum
INVALID_MM = -10.24


class WholeGearboxNode:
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
    ):
        self.codec = codec
        self.box = Gearbox(clutch, engaged=engaged, drive=drive)  # drive: rad/s as Gearbox takes it
        self.period = period_s
        self.e2e = E2EReceiver()
        self._command_timeout = command_timeout_cycles * codec.period_s("TCU_RailCmd")
        self._last_command_s: float | None = None
        self._commands: dict[str, tuple[bool, bool]] = dict.fromkeys(RAILS, (False, False))
        self.command_status = "INIT"
        self.vents: list[dict[str, Any]] = []
        self.counter = 0
        self.every = {
            name: max(1, round(codec.period_s(name) / period_s))
            for name in ("GBX_RailPositions", "GBX_ShaftSpeeds", "GBX_Status")
        }
        self.drive_changes: list[tuple[float, float, float, str | None]] = []
        #: fault injection: rail → when its sensor fails (it reads its invalid value from then on), s
        self.failed_sensors: dict[str, float] = {}
        self.done = False

    def fail_sensor(self, rail: str, at_s: float = 0.0) -> None:
        """Fault injection: ``rail``'s position sensor fails at ``at_s`` (it sends the signal's minimum, its
        "invalid")."""
        self.failed_sensors[rail] = at_s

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
            if not self.e2e.receive(frame):
                return
            self._last_command_s = t
            s = frame.signals
            changed = False
            for rail, (minus, plus) in COMMAND_SIGNALS.items():
                held = (bool(s[minus]), bool(s[plus]))
                if held != self._commands[rail]:
                    self._commands[rail] = held
                    changed = True
            if changed and self.command_status in ("OK", "INIT"):
                self._apply()  # (unchanged, the gearbox holds them: applied while OK, re-applied on recovery)
        elif frame.name == "VEH_GearboxDrive":
            s = frame.signals
            clutch = CLUTCHES.get(int(s["ClosedClutch"]))
            output, engine = float(s["OutputShaftSpeed"]), float(s["EngineSpeed"])
            if (output, engine, clutch) != (self.drive_changes[-1][1:] if self.drive_changes else None):
                self.box.set_drive(output / RPM, engine / RPM, clutch)
                self.drive_changes.append((t, output, engine, clutch))

    def _apply(self) -> None:
        for rail, (minus, plus) in self._commands.items():
            self.box.command(rail, minus, plus)

    def _supervise(self, t: float) -> None:
        """Release every solenoid when TCU_RailCmd is lost (E2E invalid, or none valid for the timeout)."""
        status = command_status(self.e2e, self._last_command_s, t, self._command_timeout)
        if status in LOST and self.command_status not in LOST:
            for rail in RAILS:
                self.box.command(rail)
            self.vents.append({"t": t, "reason": status})
        elif status == "OK" and self.command_status in LOST:
            self._apply()
            self.vents[-1]["recovered_s"] = t
        self.command_status = status

    def step(self, t: float) -> list[tuple[str, bytes]]:
        self._supervise(t)
        self.box.advance_to(t)
        k = round(t / self.period)
        out = []
        if k % self.every["GBX_Status"] == 0:
            status = {
                "CommandStatus": STATUS_CHOICES[self.command_status],
                "Vented": int(self.command_status in LOST),
            }
            out.append(("GBX_Status", self.codec.encode("GBX_Status", status)))
        if k % self.every["GBX_RailPositions"] == 0:
            positions = {signal: self.box.position_mm(r) for r, signal in POSITION_SIGNAL.items()}
            for r, at_s in self.failed_sensors.items():
                if t >= at_s - 1e-9:
                    positions[POSITION_SIGNAL[r]] = INVALID_MM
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

    def summary(self) -> dict[str, Any]:
        box = self.box
        return {
            "node": self.name,
            "configuration": "gearbox",
            "clutch": box.clutch,
            "time_s": box.time,
            "engaged": {shaft: box.engaged_gears()[shaft] for shaft in SHAFTS},
            "rails": {
                rail: {
                    "position_mm": box.position_mm(rail),
                    "steps": r.steps,
                    "refused": r.refused,
                    "episodes": {gear: p.episodes() for gear, p in r.plants.items()},
                }
                for rail, r in box.rails.items()
            },
            "command_status": self.command_status,
            "vents": self.vents,
            "command_e2e": dict(self.e2e.counts),
        }
