"""What a :class:`~scenarios.rig.rig.Rig` is made of besides its engine: the scenario its options make, of
either configuration, and the test as a node (its frames go out through the faults on them)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from dctsim.dbc import Codec
from dctsim.ground.errors import CalibrationError, ParamError, RigError, ScenarioError
from dctsim.plant.params import load_params
from dctsim.scenarios.format.faults import parse_fault
from dctsim.scenarios.format.gearbox import check_drive
from dctsim.scenarios.format.scenario import Scenario
from dctsim.scenarios.format.spec import CONFIGURATIONS, Drive, DriveStep, Fault
from dctsim.scenarios.nodes.assembly import scenario_calibration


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


def check_overrides(scenario: Scenario, cal_given: bool) -> None:
    """A rig's ``set=`` and ``cal=`` checked now, as the files they override are, each error naming them."""
    sc = scenario
    try:
        load_params(sc.params, sc.param_set, clutch=None if sc.params else sc.clutch, source="Rig(set=…)")
        scenario_calibration(sc, "Rig(cal=…)" if cal_given else "the scenario's [ecu] set")
    except (ParamError, CalibrationError) as exc:
        raise RigError(str(exc)) from None


def injected_fault(
    kind: Any, message: Any, for_ms: Any, options: dict[str, Any], start_s: float, configuration: str
) -> Fault:
    """The fault a rig's ``inject`` asks for, through the scenario files' checks (one line naming the
    argument), from ``start_s`` (the next tick) for ``for_ms``."""
    call = f"rig.inject({kind!r}" + (f", {message!r})" if message is not None else ")")
    if kind == "kill":
        raise RigError(f"{call}: a rig does not kill its nodes (a scenario file's [[fault]] does)")
    taken = {"kind", "message", "from_ms", "to_ms"} & set(options)
    if taken:
        raise RigError(f"{call}: {', '.join(sorted(taken))} is the call's own (use for_ms=)")
    if not (isinstance(for_ms, int | float) and not isinstance(for_ms, bool) and for_ms > 0):
        raise RigError(f"{call}: for_ms = {for_ms!r}: a duration in ms, > 0 (default: for good)")
    start_ms = start_s * 1e3
    item: dict[str, Any] = {"kind": kind, **options, "from_ms": start_ms, "to_ms": start_ms + for_ms}
    if message is not None:
        item["message"] = message
    try:
        return parse_fault(item, call, "", configuration)
    except ScenarioError as exc:
        raise RigError(str(exc)) from None


def sent_signals(codec: Codec, message: str, signals: Mapping[str, Any]) -> dict[str, Any]:
    """``rig.send(message, **signals)``'s signals checked against the DBC, choices by name made raw values."""
    db = codec.message(message)
    known = {s.name for s in db.signals} - {"CRC", "AliveCounter"}
    out = {}
    for name, value in signals.items():
        if name not in known:
            raise RigError(f"send({message!r}): no signal {name!r} (it has {', '.join(sorted(known))})")
        if isinstance(value, str):
            try:
                value = codec.choice_value(message, name, value)
            except Exception:
                names = ", ".join(codec.choices(message, name).values()) or "none"
                raise RigError(f"send({message!r}): {name} = {value!r} is not one of {names}") from None
        out[name] = value
    return out
