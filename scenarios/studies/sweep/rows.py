"""The rows of a sweep: each one batch engagement, a pure function of (spec, row index), and the CSV table
they make (written as rows finish, read back the same way on resume)."""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path
from typing import Any

import numpy as np

from dctsim.dbc import Codec
from dctsim.ecu import load_calibration
from dctsim.ground.errors import CalibrationError, ParamError, PlantDiverged
from dctsim.plant import load_params
from dctsim.scenarios.run import batch
from dctsim.scenarios.studies.sweep.gearbox import gearbox_row
from dctsim.scenarios.studies.sweep.spec import DRAG_SCALE, OUTPUT_COLUMNS, Spec, overrides_of


def _draw(rng, dist, args):
    if dist == "uniform":
        return float(rng.uniform(args[0], args[1]))
    if dist == "normal":
        return float(rng.normal(args[0], args[1]))
    if dist == "lognormal":
        return float(args[0] * math.exp(rng.normal(0.0, args[1])))
    return args[int(rng.integers(len(args)))]


def row_inputs(spec: Spec, index: int) -> dict:
    """The inputs of row ``index``: grid point ``index // samples``, draw ``index % samples``."""
    inputs = {}
    point = index // spec.samples
    for axis, values in reversed(spec.grid):  # the last axis varies fastest
        point, k = divmod(point, len(values))
        inputs[axis] = values[k]
    inputs = {axis: inputs[axis] for axis, _ in spec.grid}
    if spec.random:
        rng = np.random.default_rng([spec.seed, index])
        for axis, dist, args in spec.random:
            inputs[axis] = _draw(rng, dist, args)
    return inputs


_WORKER_CACHE: dict = {}


def run_row(spec: Spec, index: int) -> dict[str, Any]:
    """One engagement: the row's inputs and its results (``error`` set if the drawn values are unusable)."""
    codec = _WORKER_CACHE.get("codec") or _WORKER_CACHE.setdefault("codec", Codec())
    inputs = row_inputs(spec, index)
    if spec.base.get("configuration") == "gearbox":
        return gearbox_row(spec, index, inputs, codec)
    case = {k: inputs.get(k, spec.base[k]) for k in ("clutch", "shift", "strategy", "alignment")}
    row = {"index": index, **case, **{k: v for k, v in inputs.items() if k not in case}}
    b = spec.base
    sets, cal_over = overrides_of(spec, inputs)
    try:
        params = load_params(b["params"], sets, clutch=None if b["params"] else case["clutch"])
        if DRAG_SCALE in inputs:
            s = inputs[DRAG_SCALE]
            if not s > 0:
                raise ParamError(f"plant.drag.scale = {s}: must be > 0")
            params = params._replace(
                drag_gear_group=params.drag_gear_group * s,
                drag_shaft_group=params.drag_shaft_group * s,
                drag_clutch_viscous=params.drag_clutch_viscous * s,
                clutch_drag_coefficient=params.clutch_drag_coefficient * s,
            )
        cal = load_calibration(b["calibration"], cal_over)
    except (ParamError, CalibrationError) as exc:
        return {**row, **dict.fromkeys(OUTPUT_COLUMNS), "engaged": False, "error": str(exc)}
    try:
        result = batch.run_engagement(
            params,
            case["shift"],
            float(case["alignment"]),
            case["strategy"],
            cal,
            codec,
            max_time_s=b["max_s"],
            settle_s=b["settle_s"],
        )
    except PlantDiverged as exc:
        return {**row, **dict.fromkeys(OUTPUT_COLUMNS), "engaged": False, "error": str(exc)}
    phases = result.phases
    return {
        **row,
        "engaged": result.engaged,
        "duration_ms": result.duration_ms,
        "cone_contact_ms": phases["cone_contact"],
        "synchronised_ms": phases["synchronised"],
        "unblocked_ms": phases["unblocked"],
        "hub_contact_ms": phases["hub_contact"],
        "interlocked_ms": phases["interlocked"],
        "overrides": result.overrides,
        "sync_state": result.sync_state,
        "fault_code": result.fault_code,
        "slip_at_hub_contact_rad_s": result.slip_at_hub_contact_rad_s,
        "error": None,
    }


def run_chunk(spec: Spec, indices: list[int]) -> list[dict]:
    return [run_row(spec, i) for i in indices]


def columns(spec: Spec) -> list[str]:
    case = list(CASE_COLUMNS[spec.base.get("configuration", "single")])
    extra = [a for a in spec.axes() if a not in case]
    return ["index", *case, *extra, *OUTPUT_COLUMNS]


def _cell(value) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    return str(value)


#: the columns every row has of its case, per configuration (the axes besides come after them)
CASE_COLUMNS = {
    "single": ("clutch", "shift", "strategy", "alignment"),
    "gearbox": ("clutch", "strategy", "alignment", "start_gear", "start_rpm", "gear", "pedal"),
}


def _parse_cell(col: str, text: str):
    if text == "":
        return None
    if col == "engaged":
        return text == "true"
    if col in ("index", "overrides"):
        return int(text)
    if col in ("clutch", "shift", "strategy", "sync_state", "fault_code", "error", "gear", "start_gear"):
        return text
    try:
        return float(text)
    except ValueError:
        return text


def rows_csv(spec: Spec, rows: list[dict], header: bool = True) -> str:
    cols = columns(spec)
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    if header:
        writer.writerow(cols)
    for row in rows:
        writer.writerow([_cell(row.get(c)) for c in cols])
    return buf.getvalue()


def read_rows(path: Path) -> list[dict]:
    """Rows of a results or partial table (a torn last line from an interruption is dropped)."""
    text = path.read_text(encoding="utf-8")
    lines = text.splitlines(keepends=True)
    if lines and not lines[-1].endswith("\n"):
        lines = lines[:-1]
    reader = csv.reader(lines)
    header = next(reader, None)
    if not header:
        return []
    out = []
    for rec in reader:
        if len(rec) != len(header):
            continue
        out.append({c: _parse_cell(c, v) for c, v in zip(header, rec, strict=True)})
    return out


def normalise(row: dict[str, Any]) -> dict[str, Any]:
    """A row as it reads back from CSV, so fresh and resumed rows (and every executor) give the same table."""
    return {k: _parse_cell(k, _cell(v)) for k, v in row.items()}
