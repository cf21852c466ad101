"""The gearbox's own receive protection for its solenoid command, as a smart actuator has it (not TCU
calibration), shared by both configurations' gearbox nodes.

Each command frame goes through an AUTOSAR E2E profile 1 check (CRC, counter, debounced): a frame that fails
it changes nothing. Without a valid frame for ``timeout_cycles`` of the message's cycle time — or with the
E2E state invalid — the command is *lost*: the gearbox vents (every solenoid off) and records the loss; once
valid frames come again it takes the latest command again. Times in s of the gearbox's clock.
"""

from __future__ import annotations

from typing import TypedDict

from dctsim.dbc import Codec, Decoded
from dctsim.dbc.e2e import INVALID, E2EReceiver

#: the gearbox's receive timeout for its command: 5 × 1 ms → vent
COMMAND_TIMEOUT_CYCLES = 5
#: the SIL timing profile's (a desktop OS in real time): 50 ms
SIL_COMMAND_TIMEOUT_CYCLES = 50
#: "vented": every cylinder below this fraction of the supply pressure
VENTED_FRACTION = 0.1
#: command status → GBX_Status.CommandStatus (DBC choices Ok, Init, E2eError, Timeout)
STATUS_CHOICES = {"OK": 0, "INIT": 1, "E2E_ERROR": 2, "TIMEOUT": 3}
#: command statuses in which the gearbox has vented its solenoids
LOST = ("E2E_ERROR", "TIMEOUT")


class Vent(TypedDict, total=False):
    """One loss of the solenoid command: when (s), why (the DBC's name of the status), when every cylinder
    was vented, when it recovered."""

    t: float
    reason: str
    vented_s: float | None
    recovered_s: float


class CommandSupervision:
    """The receive side of one command message (``TCU_SyncCmd``, ``TCU_RailCmd``): its E2E state, when the
    last valid frame came, the status, and every loss (:attr:`vents`)."""

    def __init__(self, codec: Codec, message: str, timeout_cycles: int = COMMAND_TIMEOUT_CYCLES):
        self.e2e = E2EReceiver()
        self.timeout_s = timeout_cycles * codec.period_s(message)
        self.last_valid_s: float | None = None
        self.status = "INIT"
        self.vents: list[Vent] = []
        self._labels = codec.choices("GBX_Status", "CommandStatus")

    def receive(self, frame: Decoded, t: float) -> bool:
        """A command frame at ``t``: True if it passed the E2E check (the gearbox may take its command)."""
        if not self.e2e.receive(frame):  # CRC, counter (debounced): a bad frame changes nothing
            return False
        self.last_valid_s = t
        return True

    def status_at(self, t: float) -> str:
        """E2E_ERROR (debounced), INIT (none valid yet), TIMEOUT (none valid for the timeout) or OK."""
        if self.e2e.state == INVALID:
            return "E2E_ERROR"
        if self.last_valid_s is None:
            return "INIT"
        if t - self.last_valid_s > self.timeout_s + 1e-9:
            return "TIMEOUT"
        return "OK"

    def update(self, t: float) -> str | None:
        """The status at ``t``; ``"vent"`` when the command is lost now (the caller releases every solenoid),
        ``"recover"`` when it is back now (the caller takes the latest command again), else None."""
        status = self.status_at(t)
        change = None
        if status in LOST and self.status not in LOST:
            self.vents.append({"t": t, "reason": self.label(status), "vented_s": None})
            change = "vent"
        elif status == "OK" and self.status in LOST:
            self.vents[-1]["recovered_s"] = t
            change = "recover"
        self.status = status
        return change

    @property
    def taking(self) -> bool:
        """A new valid command is applied at once (the command is not lost)."""
        return self.status in ("OK", "INIT")

    @property
    def lost(self) -> bool:
        return self.status in LOST

    def label(self, status: str | None = None) -> str:
        """The DBC's name of a command status (``GBX_Status.CommandStatus``: Ok, Init, E2eError, Timeout)."""
        return self._labels[STATUS_CHOICES[status or self.status]]

    def vented(self, t: float, below: bool) -> None:
        """While the command is lost: ``below`` (every cylinder under :data:`VENTED_FRACTION` of supply)
        marks when the loss's venting was complete."""
        if self.vents and self.vents[-1]["vented_s"] is None and self.status != "OK" and below:
            self.vents[-1]["vented_s"] = t

    def status_signals(self) -> dict[str, int]:
        """``GBX_Status``'s signals now."""
        return {"CommandStatus": STATUS_CHOICES[self.status], "Vented": int(self.lost)}


class CommandSupervised:
    """What a gearbox node shows of its command's receive side (it keeps a :attr:`supervision`)."""

    supervision: CommandSupervision

    @property
    def e2e(self) -> E2EReceiver:
        return self.supervision.e2e

    @property
    def command_status(self) -> str:
        """OK, INIT, E2E_ERROR or TIMEOUT."""
        return self.supervision.status

    @property
    def vents(self) -> list[Vent]:
        """Each loss of the command."""
        return self.supervision.vents
