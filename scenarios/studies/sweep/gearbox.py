"""A row of a whole-gearbox sweep: one pre-selection — driving in the row's start gear at its output
speed, the driver asks for the row's gear at 0 ms — run in batch, and that gear's engagement as the row's
results (the same columns as a single synchroniser's row)."""

from __future__ import annotations

from typing import Any

from dctsim.dbc import Codec
from dctsim.dbc.layout import RAIL_OF_GEAR, SHAFT_OF_GEAR
from dctsim.ground.errors import CalibrationError, ParamError, PlantDiverged
from dctsim.plant import load_params
from dctsim.scenarios.format.scenario import Scenario
from dctsim.scenarios.format.spec import Drive, DriveStep
from dctsim.scenarios.run import batch
from dctsim.scenarios.studies.sweep.spec import DRAG_SCALE, OUTPUT_COLUMNS, Spec, overrides_of


def gearbox_row(spec: Spec, index: int, inputs: dict[str, Any], codec: Codec) -> dict[str, Any]:
    """Row ``index`` of a gearbox sweep: its inputs and its gear's engagement (``error`` set if the drawn
    values are unusable, or the gear is on the shaft that drives)."""
    b = spec.base
    keys = ("clutch", "strategy", "alignment", "start_gear", "start_rpm", "gear", "pedal")
    case = {k: inputs.get(k, b[k]) for k in keys}
    row = {"index": index, **case, **{k: v for k, v in inputs.items() if k not in case}}
    sets, cal = overrides_of(spec, inputs)
    gear, start = str(case["gear"]), str(case["start_gear"])
    try:
        if SHAFT_OF_GEAR[gear] == SHAFT_OF_GEAR[start]:
            raise ParamError(f"gear {gear} is on the shaft that {start} drives: it cannot be pre-selected")
        if DRAG_SCALE in inputs:
            scale = inputs[DRAG_SCALE]
            if not scale > 0:
                raise ParamError(f"plant.drag.scale = {scale}: must be > 0")
            base = load_params(b["params"], sets, clutch=None if b["params"] else case["clutch"])
            given = {  # every drag term, scaled as the single synchroniser's row scales them
                "drag.gear_group_Nm": base.drag_gear_group,
                "drag.shaft_group_Nm": base.drag_shaft_group,
                "drag.clutch_viscous_Nms_per_rad": base.drag_clutch_viscous,
            }
            sets = {**sets, **{k: v * scale for k, v in given.items()}}
        scenario = Scenario(
            name=spec.name,
            clutch=str(case["clutch"]),
            alignment=float(case["alignment"]),
            params=b["params"],
            param_set=sets,
            strategy=str(case["strategy"]),
            calibration=b["calibration"],
            calibration_set=cal,
            max_s=b["max_s"],
            configuration="gearbox",
            drive=Drive(start, float(case["start_rpm"]), (DriveStep(0.0, 0.0, float(case["pedal"]), gear),)),
        )
        result = batch.run(scenario, codec=codec)
    except (ParamError, CalibrationError, PlantDiverged) as exc:
        return {**row, **dict.fromkeys(OUTPUT_COLUMNS), "engaged": False, "error": str(exc)}
    engagement = next((e for e in result.rails[RAIL_OF_GEAR[gear]] if e.gear == gear), None)
    if engagement is None:
        refused = [f for f in result.faults if f.get("where") == gear]
        why = f"refused: {refused[0]['fault']}" if refused else "never asked for"
        return {
            **row,
            **dict.fromkeys(OUTPUT_COLUMNS),
            "engaged": False,
            "fault_code": refused[0]["fault"] if refused else None,
            "error": f"{gear} {why}",
        }
    phases = engagement.phases
    return {
        **row,
        "engaged": engagement.engaged and phases["engaged"] is not None,
        "duration_ms": phases["engaged"],
        "cone_contact_ms": phases["cone_contact"],
        "synchronised_ms": phases["synchronised"],
        "unblocked_ms": phases["unblocked"],
        "hub_contact_ms": phases["hub_contact"],
        "interlocked_ms": phases["interlocked"],
        "overrides": engagement.overrides,
        "sync_state": engagement.state,
        "fault_code": engagement.fault,
        "slip_at_hub_contact_rad_s": engagement.slip_at_hub_contact_rad_s,
        "error": None,
    }
