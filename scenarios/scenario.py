"""Scenario files (TOML): what to run — the plant case, the TCU strategy, the timed requests, bus and clock.

::

    name = "wet_up_open_loop_a0.25"
    description = "Table 3: wet clutch, up-shift, open loop, θ_H < δ/2"
    [plant]
    clutch = "wet"            # embedded parameter set, or params = "my_params.toml" (relative to this file)
    shift = "up"              # up (3rd engaged) or down (5th engaged)
    alignment = 0.25          # θ_H/δ in [0, 1)
    set = { "hydraulics.supply_bar" = 16.0 }   # parameter overrides
    [ecu]
    strategy = "open-loop"    # open-loop, sleeve-override, excitation-trigger
    calibration = "cal.toml"  # optional; set = { "override.max_retries" = 2 }
    [run]
    clock = "lockstep"        # lockstep or realtime
    bus = "local"             # local (start our bus) or any --bus value
    max_ms = 400              # the run ends here at the latest
    settle_ms = 10            # after the last step completes
    [[sequence]]              # requests, in order
    request = "engage"        # engage, disengage or none
    gear = 4
    at_ms = 0                 # not before this time …
    after_ms = 0              # … and this long after the previous step completed
    alignment = 0.6           # engage only: θ_H/δ for this engagement (default: 1st = [plant], later = physical)
    output_rpm = 2500         # the vehicle side changes with the step: output shaft speed …
    ramp_ms = 200             # … reached over this long (default at once)
    engaged_gear = 5          # … and the gear engaged on the other input shaft (3, 5; 0 = neutral)

Every field is checked on load; a mistake raises :class:`ScenarioError` naming the file and the field.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path

from ecu.strategies import STRATEGIES
from scenarios.faults import KINDS as FAULT_KINDS
from scenarios.files_io import read_toml
from scenarios.faults import Expect, Fault
from scenarios.requester import Step

SCENARIO_DIR = Path(str(resources.files("scenarios") / "files"))
CLOCKS = ("lockstep", "realtime")
STEP_REQUESTS = ("engage", "disengage", "none")
STEP_FIELDS = {"request", "gear", "at_ms", "after_ms", "alignment", "output_rpm", "ramp_ms", "engaged_gear"}


class ScenarioError(ValueError):
    """A scenario file that cannot be used; the message names the file and field."""


@dataclass(frozen=True)
class Scenario:
    name: str
    description: str = ""
    clutch: str = "wet"
    shift: str = "up"
    alignment: float = 0.25
    params: Path | None = None
    param_set: tuple[str, ...] = ()
    strategy: str = "open-loop"
    calibration: Path | None = None
    calibration_set: dict = field(default_factory=dict)
    clock: str = "lockstep"
    bus: str = "local"
    max_s: float = 0.4
    settle_s: float = 0.01
    steps: tuple[Step, ...] = (Step("engage"),)
    faults: tuple[Fault, ...] = ()
    expect: Expect | None = None
    path: Path | None = None

    def with_(self, **changes) -> "Scenario":
        return replace(self, **changes)

    def alignments(self) -> tuple:
        """θ_H/δ for each engage step in order (the first defaults to ``alignment``, later ones to None)."""
        engages = [s for s in self.steps if s.request == "engage"] or [Step("engage")]
        first = engages[0].alignment if engages[0].alignment is not None else self.alignment
        return (first, *(s.alignment for s in engages[1:]))


def _fail(path, where, message):
    raise ScenarioError(f"{path}: {where}: {message}")


def _take(table: dict, key: str, kind, path, where, default=None, check=None):
    if key not in table:
        return default
    value = table[key]
    kinds = kind if isinstance(kind, tuple) else (kind,)
    if float in kinds and isinstance(value, int) and not isinstance(value, bool):
        value = float(value)
    if not isinstance(value, kinds) or (isinstance(value, bool) and bool not in kinds):
        names = " or ".join(k.__name__ for k in kinds)
        _fail(path, f"{where}.{key}", f"expected {names}, got {type(value).__name__} {value!r}")
    if check is not None:
        problem = check(value)
        if problem:
            _fail(path, f"{where}.{key}", problem)
    return value


def _known(table: dict, keys: set, path, where):
    for key in table:
        if key not in keys:
            _fail(path, f"{where}.{key}" if where else key, f"unknown field (known: {', '.join(sorted(keys))})")


def _nonneg(value):
    return None if value >= 0 else "must be ≥ 0"


def _one_of(options):
    return lambda v: None if v in options else f"{v!r} is not one of {', '.join(options)}"


def _section(doc, key, path):
    body = doc.get(key, {})
    if not isinstance(body, dict):
        _fail(path, key, "expected a [table]")
    return body


def _steps(doc, path) -> tuple[Step, ...]:
    raw = doc.get("sequence")
    if raw is None:
        return (Step("engage"),)
    if not isinstance(raw, list) or not raw or not all(isinstance(s, dict) for s in raw):
        _fail(path, "sequence", "expected one or more [[sequence]] tables")
    steps = []
    for i, item in enumerate(raw):
        where = f"sequence[{i}]"
        _known(item, STEP_FIELDS, path, where)
        if "request" not in item:
            _fail(path, f"{where}.request", f"missing ({', '.join(STEP_REQUESTS)})")
        request = _take(item, "request", str, path, where, check=_one_of(STEP_REQUESTS))
        gear = _take(item, "gear", int, path, where, 4, lambda v: None if 1 <= v <= 7 else "must be 1…7")
        at_ms = _take(item, "at_ms", float, path, where, 0.0, _nonneg)
        after_ms = _take(item, "after_ms", float, path, where, 0.0, _nonneg)
        alignment = _take(item, "alignment", float, path, where, None,
                          lambda v: None if 0 <= v < 1 else f"{v} is outside [0, 1) (θ_H/δ)")
        if alignment is not None and request != "engage":
            _fail(path, f"{where}.alignment", "only an engage step has an alignment")
        output_rpm = _take(item, "output_rpm", float, path, where, None,
                           lambda v: None if 0 <= v <= 16000 else "must be in [0, 16000] rpm")
        ramp_ms = _take(item, "ramp_ms", float, path, where, 0.0, _nonneg)
        if ramp_ms and output_rpm is None:
            _fail(path, f"{where}.ramp_ms", "needs output_rpm (the speed to ramp to)")
        engaged_gear = _take(item, "engaged_gear", int, path, where, None,
                             lambda v: None if v in (0, 3, 5) else "must be 3, 5 (the ratios the plant knows) or 0")
        steps.append(Step(request, gear, at_ms * 1e-3, after_ms * 1e-3, output_rpm, engaged_gear, ramp_ms * 1e-3,
                          alignment))
    return tuple(steps)


_CODEC = None


def _codec():
    global _CODEC
    if _CODEC is None:
        from dbc import Codec

        _CODEC = Codec()
    return _CODEC


FAULT_FIELDS = {"kind", "message", "node", "from_ms", "to_ms", "delay_ms", "byte", "signal", "value", "skip"}
EXPECT_FIELDS = {"fault_code", "detected_within_ms", "final_state", "vented_within_ms", "engaged"}


def _faults(doc, path) -> tuple[Fault, ...]:
    raw = doc.get("fault", [])
    if not isinstance(raw, list) or not all(isinstance(f, dict) for f in raw):
        _fail(path, "fault", "expected [[fault]] tables")
    codec = _codec()
    out = []
    for i, item in enumerate(raw):
        where = f"fault[{i}]"
        _known(item, FAULT_FIELDS, path, where)
        if "kind" not in item:
            _fail(path, f"{where}.kind", f"missing ({', '.join(FAULT_KINDS)})")
        kind = _take(item, "kind", str, path, where, check=_one_of(FAULT_KINDS))
        from_s = _take(item, "from_ms", float, path, where, 0.0, _nonneg) * 1e-3
        to_s = _take(item, "to_ms", float, path, where, float("inf"), _nonneg) * 1e-3
        if to_s <= from_s:
            _fail(path, f"{where}.to_ms", "must be after from_ms")
        node = message = signal = value = None
        if kind == "kill":
            node = _take(item, "node", str, path, where, None, _one_of(("GBX", "TCU", "VEH")))
            if node is None:
                _fail(path, f"{where}.node", "a kill needs the node (GBX, TCU or VEH)")
        else:
            message = _take(item, "message", str, path, where)
            if message is None:
                _fail(path, f"{where}.message", "missing (the message the fault acts on)")
            try:
                msg = codec.message(message)
            except Exception:
                _fail(path, f"{where}.message", f"no message {message!r} in the DBC")
            if message.startswith("SIM_") or message.endswith("_TickAck"):
                _fail(path, f"{where}.message", "the simulation clock frames cannot be faulted")
            if kind in ("freeze_counter", "skip_counter") and not codec.is_protected(message):
                _fail(path, f"{where}.kind", f"{message} has no alive counter")
            if kind in ("stuck", "out_of_range"):
                signal = _take(item, "signal", str, path, where)
                names = [sg.name for sg in msg.signals if sg.name not in ("CRC", "AliveCounter")]
                if signal not in names:
                    _fail(path, f"{where}.signal", f"{signal!r} is not a signal of {message} ({', '.join(names)})")
            if kind == "out_of_range":
                value = _take(item, "value", float, path, where)
                if value is None:
                    _fail(path, f"{where}.value", "missing (the value to force)")
                sg = msg.get_signal_by_name(signal)
                bits = 2 ** (sg.length - 1) if sg.is_signed else 2 ** sg.length
                lo = sg.offset + sg.scale * (-bits if sg.is_signed else 0)
                hi = sg.offset + sg.scale * (bits - 1)
                if not lo <= value <= hi:
                    _fail(path, f"{where}.value", f"{value} does not fit the signal's {sg.length} bits "
                                                  f"([{lo:g}, {hi:g}])")
        byte = _take(item, "byte", int, path, where, 2)
        if kind == "corrupt" and not 0 <= byte < codec.message(message).length:
            _fail(path, f"{where}.byte", f"must be 0…{codec.message(message).length - 1}")
        out.append(Fault(kind, message, node, from_s, to_s,
                         _take(item, "delay_ms", float, path, where, 0.0, _nonneg) * 1e-3, byte, signal, value,
                         _take(item, "skip", int, path, where, 3, lambda v: None if 1 <= v <= 13 else "must be 1…13")))
    return tuple(out)


def _expect(doc, path) -> Expect | None:
    raw = doc.get("expect")
    if raw is None:
        return None
    if not isinstance(raw, dict):
        _fail(path, "expect", "expected an [expect] table")
    _known(raw, EXPECT_FIELDS, path, "expect")
    codec = _codec()
    fault_code = _take(raw, "fault_code", str, path, "expect", None,
                       _one_of(tuple(codec.choices("TCU_SyncStatus", "FaultCode").values())))
    final_state = _take(raw, "final_state", str, path, "expect", None,
                        _one_of(tuple(codec.choices("TCU_SyncStatus", "SyncState").values())))
    return Expect(fault_code, _take(raw, "detected_within_ms", float, path, "expect", None, _nonneg), final_state,
                  _take(raw, "vented_within_ms", float, path, "expect", None, _nonneg),
                  _take(raw, "engaged", bool, path, "expect", None))


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario file. Relative ``params``/``calibration`` paths are relative to it."""
    path = Path(path)
    doc = read_toml(path, ScenarioError, "scenario")
    _known(doc, {"name", "description", "plant", "ecu", "run", "sequence", "fault", "expect"}, path, "")
    plant, ecu, run = (_section(doc, k, path) for k in ("plant", "ecu", "run"))
    _known(plant, {"clutch", "shift", "alignment", "params", "set"}, path, "plant")
    _known(ecu, {"strategy", "calibration", "set"}, path, "ecu")
    _known(run, {"clock", "bus", "max_ms", "settle_ms"}, path, "run")

    def rel(value):
        p = Path(value)
        return p if p.is_absolute() else path.parent / p

    params = _take(plant, "params", str, path, "plant")
    param_set = _take(plant, "set", dict, path, "plant", {})
    for key, value in param_set.items():
        if isinstance(value, bool) or not isinstance(value, (int, float, str)):
            _fail(path, f"plant.set.{key}", f"expected a number or a name, got {value!r}")
    cal_set = _take(ecu, "set", dict, path, "ecu", {})
    return Scenario(
        name=_take(doc, "name", str, path, "", path.stem) if "name" in doc else path.stem,
        description=_take(doc, "description", str, path, "", ""),
        clutch=_take(plant, "clutch", str, path, "plant", "wet", _one_of(("wet", "dry"))),
        shift=_take(plant, "shift", str, path, "plant", "up", _one_of(("up", "down"))),
        alignment=_take(plant, "alignment", float, path, "plant", 0.25,
                        lambda v: None if 0 <= v < 1 else f"{v} is outside [0, 1) (θ_H/δ)"),
        params=rel(params) if params else None,
        param_set=tuple(f"{k}={v}" for k, v in param_set.items()),
        strategy=_take(ecu, "strategy", str, path, "ecu", "open-loop", _one_of(STRATEGIES)),
        calibration=rel(_take(ecu, "calibration", str, path, "ecu")) if "calibration" in ecu else None,
        calibration_set=dict(cal_set),
        clock=_take(run, "clock", str, path, "run", "lockstep", _one_of(CLOCKS)),
        bus=_take(run, "bus", str, path, "run", "local", lambda v: None if v.strip() else "empty"),
        max_s=_take(run, "max_ms", float, path, "run", 400.0, lambda v: None if v > 0 else "must be > 0") * 1e-3,
        settle_s=_take(run, "settle_ms", float, path, "run", 10.0, lambda v: None if v >= 0 else "must be ≥ 0") * 1e-3,
        steps=_steps(doc, path),
        faults=_faults(doc, path),
        expect=_expect(doc, path),
        path=path,
    )


def shipped_scenarios(subdir: str | None = None) -> list[Path]:
    """The scenario files that ship with dctsim (``table3/`` holds the paper's 36 cases; ``sweeps/`` holds
    sweep files, not scenarios)."""
    root = SCENARIO_DIR / subdir if subdir else SCENARIO_DIR
    return sorted(p for p in root.rglob("*.toml") if subdir == "sweeps" or "sweeps" not in p.relative_to(SCENARIO_DIR).parts)


def _toml_value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, dict):
        return "{ " + ", ".join(f"{_toml_value(str(k))} = {_toml_value(v)}" for k, v in value.items()) + " }"
    text = str(value).replace("\\", "\\\\").replace('"', '\\"')
    return f'"{text}"'


def dump_scenario(sc: Scenario) -> str:
    """The scenario as a TOML file that :func:`load_scenario` reads back to an equal scenario."""
    def overrides(items):
        return dict(item.split("=", 1) for item in items)

    lines = [f"name = {_toml_value(sc.name)}", f"description = {_toml_value(sc.description)}", "", "[plant]",
             f"clutch = {_toml_value(sc.clutch)}", f"shift = {_toml_value(sc.shift)}",
             f"alignment = {_toml_value(sc.alignment)}"]
    if sc.params:
        lines.append(f"params = {_toml_value(str(Path(sc.params).resolve()))}")
    if sc.param_set:
        lines.append(f"set = {_toml_value(overrides(sc.param_set))}")
    lines += ["", "[ecu]", f"strategy = {_toml_value(sc.strategy)}"]
    if sc.calibration:
        lines.append(f"calibration = {_toml_value(str(Path(sc.calibration).resolve()))}")
    if sc.calibration_set:
        lines.append(f"set = {_toml_value(sc.calibration_set)}")
    lines += ["", "[run]", f"clock = {_toml_value(sc.clock)}", f"bus = {_toml_value(sc.bus)}",
              f"max_ms = {_toml_value(sc.max_s * 1e3)}", f"settle_ms = {_toml_value(sc.settle_s * 1e3)}"]
    for step in sc.steps:
        lines += ["", "[[sequence]]", f"request = {_toml_value(step.request)}", f"gear = {step.gear}",
                  f"at_ms = {_toml_value(step.at_s * 1e3)}", f"after_ms = {_toml_value(step.after_s * 1e3)}"]
        for key, value in (("alignment", step.alignment), ("output_rpm", step.output_rpm),
                           ("engaged_gear", step.engaged_gear)):
            if value is not None:
                lines.append(f"{key} = {_toml_value(value)}")
        if step.ramp_s:
            lines.append(f"ramp_ms = {_toml_value(step.ramp_s * 1e3)}")
    for f in sc.faults:
        lines += ["", "[[fault]]", f"kind = {_toml_value(f.kind)}"]
        for key, value in (("message", f.message), ("node", f.node), ("signal", f.signal), ("value", f.value)):
            if value is not None:
                lines.append(f"{key} = {_toml_value(value)}")
        lines.append(f"from_ms = {_toml_value(f.from_s * 1e3)}")
        if f.to_s != float("inf"):
            lines.append(f"to_ms = {_toml_value(f.to_s * 1e3)}")
        lines += [f"delay_ms = {_toml_value(f.delay_s * 1e3)}", f"byte = {f.byte}", f"skip = {f.skip}"]
    if sc.expect is not None:
        lines += ["", "[expect]"]
        for key in sorted(EXPECT_FIELDS):
            value = getattr(sc.expect, key)
            if value is not None:
                lines.append(f"{key} = {_toml_value(value)}")
    return "\n".join(lines) + "\n"
