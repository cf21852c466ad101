"""What a :class:`~scenarios.rig.rig.Rig` is made of besides its engine: the scenario its options make, of
either configuration, and the test as a node (its frames go out through the faults on them)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from dctsim.ground.errors import RigError, ScenarioError
from dctsim.scenarios.format.gearbox import check_drive
from dctsim.scenarios.format.scenario import Scenario
from dctsim.scenarios.format.spec import CONFIGURATIONS, Drive, DriveStep


class PlayedNode:
    """The test as a node for :class:`FaultyNode`: its frames of a tick, given by the rig."""

    name = "TEST"
    phase = 0
    receives: tuple[str, ...] = ()
    done = False

    def __init__(self) -> None:
        self.frames: list[tuple[str, bytes]] = []

    def step(self, t: float) -> list[tuple[str, bytes]]:
        return self.frames

    def on_frame(self, frame: Any, t: float) -> None:
        """The test reads the bus through the rig."""

    def warm_up(self) -> None:
        """Nothing to warm up."""

    def summary(self) -> dict[str, Any]:
        return {}


def configured(
    sc: Scenario,
    configuration: str | None,
    start_gear: str | None,
    start_rpm: float | None,
    preselected: tuple[str, ...] | list[str] | None,
    strategies: Mapping[str, str] | None,
) -> Scenario:
    """``sc`` in the configuration asked for: the whole gearbox's drive from the options given (a rig's
    drive is only where it starts: the test plays the vehicle), checked as a scenario file's would be."""
    gearbox_options = (start_gear, start_rpm, preselected, strategies)
    if configuration not in (None, *CONFIGURATIONS):
        raise RigError(f"Rig(configuration={configuration!r}): one of {', '.join(CONFIGURATIONS)}")
    wanted = configuration or (
        "gearbox" if sc.gearbox or any(o is not None for o in gearbox_options) else "single"
    )
    if wanted == "single":
        if any(o is not None for o in gearbox_options):
            raise RigError("Rig(start_gear=…, start_rpm=…, preselected=…, strategies=…): the whole gearbox's")
        return sc.with_(configuration="single", drive=None)
    base = sc.drive or Drive("3", 1200.0, (DriveStep(0.0, 0.0, 0.3),))
    drive = Drive(
        start_gear if start_gear is not None else base.start_gear,
        float(start_rpm) if start_rpm is not None else base.start_rpm,
        base.steps[:1],
        tuple(preselected) if preselected is not None else base.preselected,
        dict(strategies) if strategies is not None else dict(base.strategies),
    )
    try:
        check_drive(drive)
    except ScenarioError as exc:
        raise RigError(f"Rig: {exc}") from None
    return sc.with_(configuration="gearbox", drive=drive)
