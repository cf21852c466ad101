"""A scenario written back as a TOML file that :func:`scenarios.format.scenario.load_scenario` reads to an
equal scenario (what a run hands its node processes, and keeps beside its log), of either configuration."""

from __future__ import annotations

from dataclasses import fields
from pathlib import Path

from dctsim.scenarios.format.scenario import Scenario
from dctsim.scenarios.format.spec import Drive, Expect


def _toml_value(value: object) -> str:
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
    lines = [
        f"name = {_toml_value(sc.name)}",
        f"description = {_toml_value(sc.description)}",
        "",
        "[plant]",
        f"clutch = {_toml_value(sc.clutch)}",
        *([] if sc.gearbox else [f"shift = {_toml_value(sc.shift)}"]),
        f"alignment = {_toml_value(sc.alignment)}",
    ]
    if sc.params:
        lines.append(f"params = {_toml_value(str(Path(sc.params).resolve()))}")
    if sc.param_set:
        lines.append(f"set = {_toml_value(sc.param_set)}")
    lines += ["", "[ecu]", f"strategy = {_toml_value(sc.strategy)}"]
    if sc.calibration:
        lines.append(f"calibration = {_toml_value(str(Path(sc.calibration).resolve()))}")
    if sc.calibration_set:
        lines.append(f"set = {_toml_value(sc.calibration_set)}")
    lines += [
        "",
        "[run]",
        f"clock = {_toml_value(sc.clock)}",
        f"timing = {_toml_value(sc.timing)}",
        f"bus = {_toml_value(sc.bus)}",
        f"max_ms = {_toml_value(sc.max_s * 1e3)}",
        *([] if sc.gearbox else [f"settle_ms = {_toml_value(sc.settle_s * 1e3)}"]),
    ]
    if sc.drive is not None:
        lines += _drive(sc.drive)
    for step in sc.steps:
        lines += [
            "",
            "[[sequence]]",
            f"request = {_toml_value(step.request)}",
            f"gear = {step.gear}",
            f"at_ms = {_toml_value(step.at_s * 1e3)}",
            f"after_ms = {_toml_value(step.after_s * 1e3)}",
        ]
        for key, value in (
            ("alignment", step.alignment),
            ("output_rpm", step.output_rpm),
            ("engaged_gear", step.engaged_gear),
        ):
            if value is not None:
                lines.append(f"{key} = {_toml_value(value)}")
        if step.ramp_s:
            lines.append(f"ramp_ms = {_toml_value(step.ramp_s * 1e3)}")
    for f in sc.faults:
        lines += ["", "[[fault]]", f"kind = {_toml_value(f.kind)}"]
        given_fields: tuple[tuple[str, object], ...] = (
            ("message", f.message),
            ("node", f.node),
            ("signal", f.signal),
            ("value", f.value),
        )
        for key, given in (*given_fields, ("rail", f.rail)):
            if given is not None:
                lines.append(f"{key} = {_toml_value(given)}")
        lines.append(f"from_ms = {_toml_value(f.from_s * 1e3)}")
        if f.to_s != float("inf"):
            lines.append(f"to_ms = {_toml_value(f.to_s * 1e3)}")
        lines += [f"delay_ms = {_toml_value(f.delay_s * 1e3)}", f"byte = {f.byte}", f"skip = {f.skip}"]
    if sc.expect is not None:
        lines += ["", "[expect]", *_expect(sc.expect)]
    return "\n".join(lines) + "\n"


def _drive(drive: Drive) -> list[str]:
    lines = [
        "",
        "[gearbox]",
        f"start_gear = {_toml_value(drive.start_gear)}",
        f"start_rpm = {_toml_value(drive.start_rpm)}",
        f"preselected = [{', '.join(_toml_value(g) for g in drive.preselected)}]",
    ]
    if drive.strategies:
        lines.append(f"strategies = {_toml_value(dict(drive.strategies))}")
    for step in drive.steps:
        lines += [
            "",
            "[[gearbox.step]]",
            f"at_ms = {_toml_value(step.at_s * 1e3)}",
            f"rate_rpm_s = {_toml_value(step.rate_rpm_s)}",
            f"pedal = {_toml_value(step.pedal)}",
        ]
        if step.request is not None:
            lines.append(f"request = {_toml_value(step.request)}")
    return lines


def _expect(expect: Expect) -> list[str]:
    """The [expect] table's lines: every field set, a window as [low, high]."""
    lines = []
    for f in fields(Expect):
        key, value = f.name, getattr(expect, f.name)
        if value is None or key.endswith("_after_ms"):
            continue
        low = getattr(expect, key.replace("_within_", "_after_"), None) if "_within_" in key else None
        if key == "dtc":
            entries = ", ".join(
                f"{code} = [{', '.join(_toml_value(b) for b in bits)}]" for code, bits in value.items()
            )
            lines.append(f"dtc = {{ {entries} }}")
        elif key == "engagement_ms":
            entries = ", ".join(
                f"{_toml_value(rail)} = [{_toml_value(a)}, {_toml_value(b)}]"
                for rail, (a, b) in value.items()
            )
            lines.append(f"engagement_ms = {{ {entries} }}")
        elif isinstance(value, tuple):
            lines.append(f"{key} = [{', '.join(_toml_value(v) for v in value)}]")
        elif low is not None:
            lines.append(f"{key} = [{_toml_value(low)}, {_toml_value(value)}]")
        else:
            lines.append(f"{key} = {_toml_value(value)}")
    return lines
