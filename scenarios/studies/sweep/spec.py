"""``dctsim sweep``: grids and Monte Carlo draws of batch engagements, on a process pool or a Dask cluster.

A sweep file (TOML)::

    [sweep]
    name = "wet_up_alignment"
    seed = 1                      # random draws: row i uses numpy's default_rng([seed, i])
    samples = 1                   # random draws per grid point
    [base]                        # the case every row starts from
    clutch = "wet"                # or params = "my.toml"; set = { "hydraulics.supply_bar" = 16 }
    shift = "up"
    strategy = "open-loop"
    alignment = 0.25
    calibration = "cal.toml"      # optional; cal = { "override.max_retries" = 2 }
    max_ms = 400
    [grid]                        # the Cartesian product, in the order written
    alignment = { from = 0.0, to = 1.0, steps = 200, endpoint = false }
    strategy = ["open-loop", "sleeve-override", "excitation-trigger"]
    "plant.hydraulics.supply_bar" = [15.0, 17.8]
    [random]                      # drawn per row
    alignment = { uniform = [0.0, 1.0] }
    "plant.cone.friction_dynamic" = { normal = [0.12, 0.01] }
    "plant.drag.scale" = { uniform = [0.8, 1.2] }      # multiplies the three drag terms
    "ecu.override.stop_speed_mm_s" = { uniform = [15.0, 35.0] }

Axis names: ``alignment``, ``clutch``, ``shift``, ``strategy``, ``plant.<parameter key>`` (as in the
parameter files), ``plant.drag.scale``, ``ecu.<calibration key>``.

A sweep of the **whole gearbox** (``[base] configuration = "gearbox"``) pre-selects one gear per row: driving
in ``start_gear`` (default "3") at ``start_rpm`` of output speed (rpm, default 1200) with ``pedal`` (0 … 1,
default 0.3), the driver asks for ``gear`` at 0 ms, and the row is that gear's engagement (its phases from
the request); a gear on the driven shaft is an invalid row. Its axes: ``alignment``, ``clutch``,
``strategy``, ``start_gear``, ``start_rpm``, ``gear``, ``pedal``, ``plant.<key>`` (every gear's
synchroniser), ``plant.drag.scale``, ``ecu.<key>``::

    [base]
    configuration = "gearbox"
    start_gear = "3"
    [grid]
    gear = ["2", "4", "6"]
    start_rpm = { from = 600, to = 2400, steps = 4 }
    "plant.hydraulics.supply_bar" = [15.0, 17.8] Distributions: ``uniform = [low, high]``,
``normal = [mean, sd]``, ``lognormal = [median, sigma]`` (σ of the log), ``choice = [a, b, …]``.

Every row is one batch engagement, a pure function of (spec, row index): the table is the same whatever the
executor and the number of workers. Rows are appended to ``OUT/rows.partial.csv`` as chunks finish, so an
interrupted sweep keeps them and the same command resumes it.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dctsim.dbc.layout import FORWARD, GEARS
from dctsim.ecu import load_calibration
from dctsim.ecu.calibration import KEYS as CALIBRATION_KEYS
from dctsim.ecu.strategies import STRATEGIES
from dctsim.ground.errors import CalibrationError, ParamError, SweepError
from dctsim.ground.inputs import read_toml
from dctsim.plant import load_params
from dctsim.plant.params import FIELDS as PLANT_FIELDS
from dctsim.scenarios.format.checks import name_of_file, plain_name

CATEGORICAL = {
    "clutch": ("wet", "dry"),
    "shift": ("up", "down"),
    "strategy": STRATEGIES,
    # the whole gearbox: the gear driving at the start, and the gear the driver asks to pre-select
    "start_gear": FORWARD,
    "gear": GEARS,
}
#: the axes of each configuration besides the plant and calibration keys
CONFIGURATION_AXES = {
    "single": ("alignment", "clutch", "shift", "strategy"),
    "gearbox": ("alignment", "clutch", "strategy", "start_gear", "start_rpm", "gear", "pedal"),
}
#: the whole gearbox's numeric axes and their ranges
GEARBOX_RANGES = {"start_rpm": (0.0, 8000.0), "pedal": (0.0, 1.0)}
DISTRIBUTIONS = ("uniform", "normal", "lognormal", "choice")
DRAG_SCALE = "plant.drag.scale"
#: what each row reports of its engagement (the case and the axes come before them)
OUTPUT_COLUMNS = (
    "engaged",
    "duration_ms",
    "cone_contact_ms",
    "synchronised_ms",
    "unblocked_ms",
    "hub_contact_ms",
    "interlocked_ms",
    "overrides",
    "sync_state",
    "fault_code",
    "slip_at_hub_contact_rad_s",
    "error",
)


@dataclass(frozen=True)
class Spec:
    name: str
    seed: int
    samples: int
    #: clutch, shift, strategy, alignment, params, set, calibration, cal, max_s, settle_s; the whole gearbox:
    #: configuration, start_gear, start_rpm, gear, pedal
    base: dict
    grid: tuple  # ((axis, (values…)), …)
    random: tuple  # ((axis, distribution, args), …)
    path: str = ""

    @property
    def grid_points(self) -> int:
        return math.prod(len(values) for _, values in self.grid) if self.grid else 1

    @property
    def rows(self) -> int:
        return self.grid_points * self.samples

    def axes(self) -> list[str]:
        seen = [a for a, _ in self.grid] + [a for a, _, _ in self.random]
        return list(dict.fromkeys(seen))

    def fingerprint(self) -> str:
        body = json.dumps(
            {
                "name": self.name,
                "seed": self.seed,
                "samples": self.samples,
                "base": self.base,
                "grid": self.grid,
                "random": self.random,
            },
            sort_keys=True,
            default=str,
        )
        return hashlib.sha256(body.encode()).hexdigest()[:16]


def overrides_of(spec: Spec, inputs: dict) -> tuple[dict, dict]:
    """A row's plant parameter and calibration overrides: the base's, with its ``plant.<key>`` and
    ``ecu.<key>`` axes on top (``plant.drag.scale`` is not a key: the row applies it)."""
    b = spec.base
    sets = {
        **b["set"],
        **{axis[6:]: v for axis, v in inputs.items() if axis.startswith("plant.") and axis != DRAG_SCALE},
    }
    cal = {**b["cal"], **{axis[4:]: v for axis, v in inputs.items() if axis.startswith("ecu.")}}
    return sets, cal


def _fail(path, where, message):
    raise SweepError(f"{path}: {where}: {message}")


def _check_axis(path, where, axis, configuration="single"):
    if axis in ("alignment",) or axis in CATEGORICAL or axis in GEARBOX_RANGES:
        if axis not in CONFIGURATION_AXES[configuration]:
            _fail(path, where, f"{axis} is not an axis of a {configuration} sweep ([base] configuration)")
        return
    if axis == DRAG_SCALE:
        return
    if axis.startswith("plant."):
        if axis[6:] not in PLANT_FIELDS:
            _fail(path, where, f"unknown plant parameter {axis[6:]!r}")
        return
    if axis.startswith("ecu."):
        if axis[4:] not in CALIBRATION_KEYS:
            _fail(path, where, f"unknown calibration key {axis[4:]!r}")
        return
    _fail(
        path,
        where,
        f"unknown axis ({', '.join(CONFIGURATION_AXES[configuration])}, plant.<key>, plant.drag.scale, "
        "ecu.<key>)",
    )


def categories(axis: str) -> tuple:
    """The values a categorical axis takes (clutch, shift, strategy, a plant choice parameter); () if
    numeric."""
    if axis in CATEGORICAL:
        return CATEGORICAL[axis]
    if axis.startswith("plant."):
        field = PLANT_FIELDS.get(axis[6:])
        if field is not None and field.kind == "choice":
            return field.choices
    return ()


def _number(path, where, value):
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        _fail(path, where, f"expected a number, got {value!r}")
    return float(value)


#: a sweep's rows at most: 100 000 engagements are ≈ an hour on a 2-core machine; more is a typo, and every
#: row's index and result are held in memory until the table is written
MAX_ROWS = 100_000


def _grid_values(path, where, axis, raw) -> tuple:
    if isinstance(raw, dict):
        unknown = set(raw) - {"from", "to", "steps", "endpoint"}
        if unknown or not {"from", "to", "steps"} <= set(raw):
            _fail(path, where, "expected { from = …, to = …, steps = … [, endpoint = false] } or a list")
        steps = raw["steps"]
        if isinstance(steps, bool) or not isinstance(steps, int) or not 1 <= steps <= MAX_ROWS:
            _fail(path, f"{where}.steps", f"must be a whole number from 1 to {MAX_ROWS}")
        lo, hi = _number(path, f"{where}.from", raw["from"]), _number(path, f"{where}.to", raw["to"])
        endpoint = raw.get("endpoint", True)
        if not isinstance(endpoint, bool):
            _fail(path, f"{where}.endpoint", "must be true or false")
        values = tuple(float(v) for v in np.linspace(lo, hi, steps, endpoint=endpoint))
    elif isinstance(raw, list) and raw:
        if len(raw) > MAX_ROWS:
            _fail(path, where, f"{len(raw)} values, more than a sweep has rows ({MAX_ROWS})")
        values = tuple(raw)
    else:
        _fail(path, where, "expected a non-empty list or { from, to, steps }")
    for v in values:
        _check_value(path, where, axis, v)
    return values


def _check_value(path, where, axis, value):
    options = categories(axis)
    if options:
        if value not in options:
            _fail(path, where, f"{value!r} is not one of {', '.join(options)}")
        return
    v = _number(path, where, value)
    if axis in GEARBOX_RANGES and not GEARBOX_RANGES[axis][0] <= v <= GEARBOX_RANGES[axis][1]:
        _fail(
            path, where, f"{axis} {v:g} is outside [{GEARBOX_RANGES[axis][0]:g}, {GEARBOX_RANGES[axis][1]:g}]"
        )
    if axis == "alignment" and not 0.0 <= v < 1.0:
        _fail(path, where, f"alignment {v:g} is outside [0, 1) (θ_H/δ; use endpoint = false for a 0…1 grid)")
    if axis == DRAG_SCALE and v <= 0:
        _fail(path, where, "drag scale must be > 0")


def _random_axis(path, where, axis, raw):
    if not isinstance(raw, dict) or len(raw) != 1 or next(iter(raw)) not in DISTRIBUTIONS:
        _fail(path, where, f"expected one of {{ {' | '.join(d + ' = [...]' for d in DISTRIBUTIONS)} }}")
    dist, args = next(iter(raw.items()))
    if not isinstance(args, list) or not args:
        _fail(path, f"{where}.{dist}", "expected a list")
    if dist == "choice":
        for v in args:
            _check_value(path, f"{where}.choice", axis, v)
        return axis, dist, tuple(args)
    if categories(axis):
        _fail(path, where, f"{axis} is categorical: use choice = [...]")
    if len(args) != 2:
        _fail(path, f"{where}.{dist}", "expected two numbers")
    a, b = (_number(path, f"{where}.{dist}", v) for v in args)
    if dist == "uniform" and not a < b:
        _fail(path, f"{where}.uniform", "low must be below high")
    if dist in ("normal", "lognormal") and b < 0:
        _fail(path, f"{where}.{dist}", "the spread must be ≥ 0")
    if dist == "lognormal" and a <= 0:
        _fail(path, f"{where}.lognormal", "the median must be > 0")
    return axis, dist, (a, b)


def load_spec(path: str | Path) -> Spec:
    path = Path(path)
    doc = read_toml(path, SweepError, "sweep")
    for key in doc:
        if key not in ("sweep", "base", "grid", "random"):
            _fail(path, key, "unknown section (sweep, base, grid, random)")
    head, base_raw = doc.get("sweep", {}), doc.get("base", {})
    grid_raw, random_raw = doc.get("grid", {}), doc.get("random", {})
    for name, body in (("sweep", head), ("base", base_raw), ("grid", grid_raw), ("random", random_raw)):
        if not isinstance(body, dict):
            _fail(path, name, "expected a [table]")
    for key in head:
        if key not in ("name", "seed", "samples"):
            _fail(path, f"sweep.{key}", "unknown field (name, seed, samples)")
    seed = head.get("seed", 0)
    samples = head.get("samples", 1)
    for key, value in (("seed", seed), ("samples", samples)):
        if isinstance(value, bool) or not isinstance(value, int) or value < (0 if key == "seed" else 1):
            _fail(path, f"sweep.{key}", f"must be a whole number ≥ {0 if key == 'seed' else 1}")
    if random_raw and "samples" not in head:
        _fail(path, "sweep.samples", "a [random] sweep needs the number of samples")
    configuration = base_raw.get("configuration", "single")
    if configuration not in CONFIGURATION_AXES:
        _fail(path, "base.configuration", f"{configuration!r} is not one of single, gearbox")
    base_keys = {
        "configuration",
        "clutch",
        "strategy",
        "alignment",
        "params",
        "set",
        "calibration",
        "cal",
        "max_ms",
    }
    base_keys |= (
        {"start_gear", "start_rpm", "gear", "pedal"} if configuration == "gearbox" else {"shift", "settle_ms"}
    )
    for key in base_raw:
        if key not in base_keys:
            _fail(path, f"base.{key}", f"unknown field (known: {', '.join(sorted(base_keys))})")

    def rel(value, where):
        if not isinstance(value, str):
            _fail(path, where, "expected a file path")
        p = Path(value)
        return str(p if p.is_absolute() else path.parent / p)

    base = {
        "clutch": base_raw.get("clutch", "wet"),
        "shift": base_raw.get("shift", "up"),
        "strategy": base_raw.get("strategy", "open-loop"),
        "alignment": base_raw.get("alignment", 0.25),
        "params": rel(base_raw["params"], "base.params") if "params" in base_raw else None,
        "set": base_raw.get("set", {}),
        "calibration": rel(base_raw["calibration"], "base.calibration")
        if "calibration" in base_raw
        else None,
        "cal": base_raw.get("cal", {}),
        "max_s": _number(path, "base.max_ms", base_raw.get("max_ms", 400)) * 1e-3,
        # no settle by default: the duration is the plant's event, the run need not outlast the TCU's report
        "settle_s": _number(path, "base.settle_ms", base_raw.get("settle_ms", 0)) * 1e-3,
    }
    if configuration == "gearbox":
        base.update(
            configuration="gearbox",
            start_gear=base_raw.get("start_gear", "3"),
            start_rpm=base_raw.get("start_rpm", 1200.0),
            gear=base_raw.get("gear"),
            pedal=base_raw.get("pedal", 0.3),
        )
        if base["gear"] is None and "gear" not in grid_raw and "gear" not in random_raw:
            _fail(path, "base.gear", "a gearbox sweep pre-selects a gear: give it here or as an axis")
    for key in CONFIGURATION_AXES[configuration]:
        if base.get(key) is not None:
            _check_value(path, f"base.{key}", key, base[key])
    for key in ("set", "cal"):
        if not isinstance(base[key], dict):
            _fail(path, f"base.{key}", "expected a table of key = value")
    if base["max_s"] <= 0:
        _fail(path, "base.max_ms", "must be > 0")
    grid = []
    for axis, raw in grid_raw.items():
        _check_axis(path, f"grid.{axis}", axis, configuration)
        grid.append((axis, _grid_values(path, f"grid.{axis}", axis, raw)))
    random = []
    for axis, raw in random_raw.items():
        _check_axis(path, f"random.{axis}", axis, configuration)
        if axis in grid_raw:
            _fail(path, f"random.{axis}", "is also a grid axis")
        random.append(_random_axis(path, f"random.{axis}", axis, raw))
    name = str(head.get("name", name_of_file(path)))
    if plain_name(name):
        _fail(path, "sweep.name", str(plain_name(name)))
    spec = Spec(name, seed, samples, base, tuple(grid), tuple(random), str(path))
    if spec.rows > MAX_ROWS:
        _fail(
            path,
            "grid",
            f"{spec.rows} rows ({spec.grid_points} grid points × {samples} samples), more than "
            f"{MAX_ROWS}; split the sweep",
        )
    check_base(spec)
    return spec


def check_base(spec: Spec) -> None:
    """Load the base case once, so a bad parameter file or calibration is a clear error before any work."""
    b = spec.base
    try:
        load_params(b["params"], b["set"], clutch=None if b["params"] else b["clutch"])
        load_calibration(b["calibration"], b["cal"])
    except (ParamError, CalibrationError) as exc:
        raise SweepError(f"{spec.path}: base: {exc}") from None
