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
parameter files), ``plant.drag.scale``, ``ecu.<calibration key>``. Distributions: ``uniform = [low, high]``,
``normal = [mean, sd]``, ``lognormal = [median, sigma]`` (σ of the log), ``choice = [a, b, …]``.

Every row is one batch engagement, a pure function of (spec, row index): the table is the same whatever the
executor and the number of workers. Rows are appended to ``OUT/rows.partial.csv`` as chunks finish, so an
interrupted sweep keeps them and the same command resumes it.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import math
import os
import sys
import time
from concurrent.futures import FIRST_COMPLETED, Executor, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ecu.strategies import STRATEGIES
from scenarios.files_io import read_toml, write_atomic

CATEGORICAL = {"clutch": ("wet", "dry"), "shift": ("up", "down"), "strategy": STRATEGIES}
DISTRIBUTIONS = ("uniform", "normal", "lognormal", "choice")
DRAG_SCALE = "plant.drag.scale"
OUTPUT_COLUMNS = ("engaged", "duration_ms", "cone_contact_ms", "synchronised_ms", "unblocked_ms", "hub_contact_ms",
                  "interlocked_ms", "overrides", "sync_state", "fault_code", "slip_at_hub_contact_rad_s", "error")
PARTIAL = "rows.partial.csv"


class SweepError(ValueError):
    """A sweep file or option that cannot be used; one line naming the file and field."""


@dataclass(frozen=True)
class Spec:
    name: str
    seed: int
    samples: int
    base: dict  # clutch, shift, strategy, alignment, params, set, calibration, cal, max_s, settle_s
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
        body = json.dumps({"name": self.name, "seed": self.seed, "samples": self.samples, "base": self.base,
                           "grid": self.grid, "random": self.random}, sort_keys=True, default=str)
        return hashlib.sha256(body.encode()).hexdigest()[:16]


# -- the sweep file ---------------------------------------------------------------------------------------
def _fail(path, where, message):
    raise SweepError(f"{path}: {where}: {message}")


def _check_axis(path, where, axis):
    if axis in ("alignment",) or axis in CATEGORICAL:
        return
    if axis == DRAG_SCALE:
        return
    if axis.startswith("plant."):
        from plant.params import _BY_KEY

        if axis[6:] not in _BY_KEY:
            _fail(path, where, f"unknown plant parameter {axis[6:]!r}")
        return
    if axis.startswith("ecu."):
        from ecu.calibration import _SCHEMA

        if axis[4:] not in _SCHEMA:
            _fail(path, where, f"unknown calibration key {axis[4:]!r}")
        return
    _fail(path, where, "unknown axis (alignment, clutch, shift, strategy, plant.<key>, plant.drag.scale, ecu.<key>)")


def _categories(axis) -> tuple:
    """The values a categorical axis takes (clutch, shift, strategy, a plant choice parameter); () if numeric."""
    if axis in CATEGORICAL:
        return CATEGORICAL[axis]
    if axis.startswith("plant."):
        from plant.params import _BY_KEY

        field = _BY_KEY.get(axis[6:])
        if field is not None and field.kind == "choice":
            return field.choices
    return ()


def _number(path, where, value):
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        _fail(path, where, f"expected a number, got {value!r}")
    return float(value)


def _grid_values(path, where, axis, raw) -> tuple:
    if isinstance(raw, dict):
        unknown = set(raw) - {"from", "to", "steps", "endpoint"}
        if unknown or not {"from", "to", "steps"} <= set(raw):
            _fail(path, where, "expected { from = …, to = …, steps = … [, endpoint = false] } or a list")
        steps = raw["steps"]
        if isinstance(steps, bool) or not isinstance(steps, int) or steps < 1:
            _fail(path, f"{where}.steps", "must be a whole number ≥ 1")
        lo, hi = _number(path, f"{where}.from", raw["from"]), _number(path, f"{where}.to", raw["to"])
        endpoint = raw.get("endpoint", True)
        if not isinstance(endpoint, bool):
            _fail(path, f"{where}.endpoint", "must be true or false")
        values = tuple(float(v) for v in np.linspace(lo, hi, steps, endpoint=endpoint))
    elif isinstance(raw, list) and raw:
        values = tuple(raw)
    else:
        _fail(path, where, "expected a non-empty list or { from, to, steps }")
    for v in values:
        _check_value(path, where, axis, v)
    return values


def _check_value(path, where, axis, value):
    categories = _categories(axis)
    if categories:
        if value not in categories:
            _fail(path, where, f"{value!r} is not one of {', '.join(categories)}")
        return
    v = _number(path, where, value)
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
    if _categories(axis):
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
    base_keys = {"clutch", "shift", "strategy", "alignment", "params", "set", "calibration", "cal", "max_ms",
                 "settle_ms"}
    for key in base_raw:
        if key not in base_keys:
            _fail(path, f"base.{key}", f"unknown field (known: {', '.join(sorted(base_keys))})")

    def rel(value, where):
        if not isinstance(value, str):
            _fail(path, where, "expected a file path")
        p = Path(value)
        return str(p if p.is_absolute() else path.parent / p)

    base = {"clutch": base_raw.get("clutch", "wet"), "shift": base_raw.get("shift", "up"),
            "strategy": base_raw.get("strategy", "open-loop"), "alignment": base_raw.get("alignment", 0.25),
            "params": rel(base_raw["params"], "base.params") if "params" in base_raw else None,
            "set": base_raw.get("set", {}), "calibration": rel(base_raw["calibration"], "base.calibration")
            if "calibration" in base_raw else None, "cal": base_raw.get("cal", {}),
            "max_s": _number(path, "base.max_ms", base_raw.get("max_ms", 400)) * 1e-3,
            # no settle by default: the duration is the plant's event, the run need not outlast the TCU's report
            "settle_s": _number(path, "base.settle_ms", base_raw.get("settle_ms", 0)) * 1e-3}
    for key in ("clutch", "shift", "strategy", "alignment"):
        _check_value(path, f"base.{key}", key, base[key])
    for key in ("set", "cal"):
        if not isinstance(base[key], dict):
            _fail(path, f"base.{key}", "expected a table of key = value")
    if base["max_s"] <= 0:
        _fail(path, "base.max_ms", "must be > 0")
    grid = []
    for axis, raw in grid_raw.items():
        _check_axis(path, f"grid.{axis}", axis)
        grid.append((axis, _grid_values(path, f"grid.{axis}", axis, raw)))
    random = []
    for axis, raw in random_raw.items():
        _check_axis(path, f"random.{axis}", axis)
        if axis in grid_raw:
            _fail(path, f"random.{axis}", "is also a grid axis")
        random.append(_random_axis(path, f"random.{axis}", axis, raw))
    spec = Spec(str(head.get("name", path.stem)), seed, samples, base, tuple(grid), tuple(random), str(path))
    check_base(spec)
    return spec


def check_base(spec: Spec) -> None:
    """Load the base case once, so a bad parameter file or calibration is a clear error before any work."""
    from ecu import CalibrationError, load_calibration
    from plant import ParamError, load_params

    b = spec.base
    try:
        load_params(b["params"], [f"{k}={v}" for k, v in b["set"].items()], clutch=None if b["params"] else b["clutch"])
        load_calibration(b["calibration"], b["cal"])
    except (ParamError, CalibrationError) as exc:
        raise SweepError(f"{spec.path}: base: {exc}") from None


# -- rows ---------------------------------------------------------------------------------------------------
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


def run_row(spec: Spec, index: int) -> dict:
    """One engagement: the row's inputs and its results (``error`` set if the drawn values are unusable)."""
    from dbc import Codec
    from ecu import CalibrationError, load_calibration
    from plant import ParamError, PlantDiverged, load_params
    from scenarios.batch import run_engagement

    codec = _WORKER_CACHE.get("codec") or _WORKER_CACHE.setdefault("codec", Codec())
    inputs = row_inputs(spec, index)
    case = {k: inputs.get(k, spec.base[k]) for k in ("clutch", "shift", "strategy", "alignment")}
    row = {"index": index, **case, **{k: v for k, v in inputs.items() if k not in case}}
    b = spec.base
    sets = [f"{k}={v}" for k, v in b["set"].items()]
    sets += [f"{axis[6:]}={value!r}" for axis, value in inputs.items()
             if axis.startswith("plant.") and axis != DRAG_SCALE]
    cal_over = {**b["cal"], **{axis[4:]: value for axis, value in inputs.items() if axis.startswith("ecu.")}}
    try:
        params = load_params(b["params"], sets, clutch=None if b["params"] else case["clutch"])
        if DRAG_SCALE in inputs:
            s = inputs[DRAG_SCALE]
            if not s > 0:
                raise ParamError(f"plant.drag.scale = {s}: must be > 0")
            params = params._replace(drag_gear_group=params.drag_gear_group * s,
                                     drag_shaft_group=params.drag_shaft_group * s,
                                     drag_clutch_viscous=params.drag_clutch_viscous * s)
        cal = load_calibration(b["calibration"], cal_over)
    except (ParamError, CalibrationError) as exc:
        return {**row, **dict.fromkeys(OUTPUT_COLUMNS), "engaged": False, "error": str(exc)}
    try:
        result = run_engagement(params, case["shift"], float(case["alignment"]), case["strategy"], cal, codec,
                                max_time_s=b["max_s"], settle_s=b["settle_s"])
    except PlantDiverged as exc:
        return {**row, **dict.fromkeys(OUTPUT_COLUMNS), "engaged": False, "error": str(exc)}
    phases = result.phases
    return {**row, "engaged": result.engaged, "duration_ms": result.duration_ms,
            "cone_contact_ms": phases["cone_contact"], "synchronised_ms": phases["synchronised"],
            "unblocked_ms": phases["unblocked"], "hub_contact_ms": phases["hub_contact"],
            "interlocked_ms": phases["interlocked"], "overrides": result.overrides, "sync_state": result.sync_state,
            "fault_code": result.fault_code, "slip_at_hub_contact_rad_s": result.slip_at_hub_contact_rad_s,
            "error": None}


def run_chunk(spec: Spec, indices: list[int]) -> list[dict]:
    return [run_row(spec, i) for i in indices]


# -- the table ----------------------------------------------------------------------------------------------
def columns(spec: Spec) -> list[str]:
    extra = [a for a in spec.axes() if a not in ("clutch", "shift", "strategy", "alignment")]
    return ["index", "clutch", "shift", "strategy", "alignment", *extra, *OUTPUT_COLUMNS]


def _cell(value) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    return str(value)


def _parse_cell(col: str, text: str):
    if text == "":
        return None
    if col == "engaged":
        return text == "true"
    if col in ("index", "overrides"):
        return int(text)
    if col in ("clutch", "shift", "strategy", "sync_state", "fault_code", "error"):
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
        out.append({c: _parse_cell(c, v) for c, v in zip(header, rec)})
    return out


def group_axes(spec: Spec) -> list[str]:
    """The columns a sweep's summary and curves are grouped by: clutch and shift where they vary, every other
    grid axis but the alignment (and any categorical random axis), then the strategy."""
    axes = spec.axes()
    other = [a for a, _ in spec.grid if a not in ("alignment", "clutch", "shift", "strategy")]
    other += [a for a, dist, _ in spec.random if _categories(a) and a not in CATEGORICAL and a not in other]
    return [k for k in ("clutch", "shift") if k in axes] + other + ["strategy"]


_STAT_KEYS = ("rows", "invalid", "engaged", "failure_rate", "mean_ms", "p50_ms", "p95_ms", "max_ms")


def summarise(spec: Spec, rows: list[dict]) -> list[dict]:
    """Per strategy (and clutch, shift and the other grid axes where they vary): mean, p50, p95, max duration,
    failure rate."""
    keys = group_axes(spec)
    groups: dict = {}
    for row in rows:
        groups.setdefault(tuple(row[k] for k in keys), []).append(row)
    out = []
    for key in sorted(groups, key=lambda k: tuple(str(x) for x in k)):
        group = groups[key]
        valid = [r for r in group if not r.get("error")]
        durations = np.array([r["duration_ms"] for r in valid if r["engaged"]], dtype=float)
        failed = sum(1 for r in valid if not r["engaged"])

        def stat(fn):
            return round(float(fn(durations)), 4) if durations.size else None

        out.append({**dict(zip(keys, key)), "rows": len(group), "invalid": len(group) - len(valid),
                    "engaged": int(durations.size), "failure_rate": round(failed / len(valid), 6) if valid else None,
                    "mean_ms": stat(np.mean), "p50_ms": stat(lambda d: np.percentile(d, 50)),
                    "p95_ms": stat(lambda d: np.percentile(d, 95)), "max_ms": stat(np.max)})
    return out


def sensitivity(spec: Spec, rows: list[dict]) -> list[dict]:
    """Per random numeric parameter and strategy: change of the mean duration (ms) per one standard deviation
    of the parameter (standardised least-squares slope over engaged rows, all random parameters together)."""
    params = [axis for axis, dist, _ in spec.random if dist != "choice" and not _categories(axis)]
    out = []
    if not params:
        return out
    for strategy in sorted({r["strategy"] for r in rows}):
        sub = [r for r in rows if r["strategy"] == strategy and r["engaged"] and not r.get("error")]
        if len(sub) < len(params) + 2:
            continue
        X = np.array([[float(r[p]) for p in params] for r in sub])
        y = np.array([r["duration_ms"] for r in sub], dtype=float)
        sd = X.std(axis=0)
        usable = sd > 0
        Z = np.column_stack([np.ones(len(sub)), (X[:, usable] - X[:, usable].mean(axis=0)) / sd[usable]])
        coef, *_ = np.linalg.lstsq(Z, y, rcond=None)
        slopes = dict(zip([p for p, u in zip(params, usable) if u], coef[1:]))
        for p in params:
            out.append({"strategy": strategy, "parameter": p, "ms_per_sd": round(float(slopes.get(p, 0.0)), 4),
                        "sd": float(sd[params.index(p)])})
    return out


def format_summary(summary: list[dict]) -> str:
    if not summary:
        return "(no rows)"
    keys = [k for k in summary[0] if k not in _STAT_KEYS]
    width = {k: max(len(k) if k.startswith(("plant.", "ecu.")) else 6, *(len(str(s[k])) for s in summary))
             for k in keys}
    head = "  ".join(f"{k:{width[k]}s}" for k in keys)
    lines = [f"{head}  {'rows':>6s} {'mean':>8s} {'p50':>8s} {'p95':>8s} {'max':>8s} {'failed':>7s}"]
    for s in summary:
        cells = "  ".join(f"{str(s[k]):{width[k]}s}" for k in keys)

        def ms(v):
            return f"{v:8.2f}" if v is not None else f"{'—':>8s}"

        rate = "—" if s["failure_rate"] is None else f"{100 * s['failure_rate']:6.2f}%"
        lines.append(f"{cells}  {s['rows']:6d} {ms(s['mean_ms'])} {ms(s['p50_ms'])} {ms(s['p95_ms'])} "
                     f"{ms(s['max_ms'])} {rate:>7s}" + (f"  ({s['invalid']} invalid)" if s["invalid"] else ""))
    return "\n".join(lines)


# -- execution ----------------------------------------------------------------------------------------------
def _chunks(indices: list[int], size: int) -> list[list[int]]:
    return [indices[i:i + size] for i in range(0, len(indices), size)]


def _loopback_scheduler(address: str, allow_remote: bool) -> None:
    from urllib.parse import urlparse

    from dbc.bus import _loopback

    host = urlparse(address).hostname if "://" in address else address.rsplit(":", 1)[0]
    if not host:
        raise SweepError(f"--scheduler {address}: expected tcp://HOST:PORT")
    if not _loopback(host) and not allow_remote:
        raise SweepError(f"--scheduler {address}: not a loopback address; dctsim talks to other hosts only with "
                         f"--allow-remote")


@dataclass
class SweepResult:
    spec: Spec
    rows: list[dict]
    summary: list[dict]
    sensitivity: list[dict]
    out: Path
    files: list[Path] = field(default_factory=list)
    resumed: int = 0
    wall_s: float = 0.0
    workers: int = 1

    def to_json(self) -> dict:
        return {"name": self.spec.name, "rows": len(self.rows), "resumed_rows": self.resumed,
                "summary": self.summary, "sensitivity": self.sensitivity, "out": str(self.out),
                "files": [str(p) for p in self.files], "wall_s": round(self.wall_s, 3), "workers": self.workers,
                "engagements_per_s": round(len(self.rows) / self.wall_s, 2) if self.wall_s else None}


class Progress:
    """A progress line on stderr with rate and ETA: redrawn in place on a terminal, every 10 % otherwise."""

    def __init__(self, total: int, done: int = 0, stream=None, enabled: bool = True):
        self.total, self.done, self.start_done = total, done, done
        self.stream = stream or sys.stderr
        self.enabled = enabled
        self.tty = self.stream.isatty()
        self.t0 = time.perf_counter()
        self._last_decile = -1

    def update(self, n: int) -> None:
        self.done += n
        if not self.enabled:
            return
        elapsed = time.perf_counter() - self.t0
        rate = (self.done - self.start_done) / elapsed if elapsed > 0 else 0.0
        eta = (self.total - self.done) / rate if rate > 0 else math.inf
        line = (f"[sweep] {self.done}/{self.total} engagements {100 * self.done / self.total:5.1f} %  "
                f"{rate:7.1f}/s  ETA {eta:6.1f} s" if math.isfinite(eta) else "")
        if self.tty:
            print("\r" + line.ljust(78), end="", file=self.stream, flush=True)
        else:
            decile = int(10 * self.done / self.total)
            if decile != self._last_decile:
                self._last_decile = decile
                print(line, file=self.stream, flush=True)

    def close(self) -> None:
        if self.enabled and self.tty:
            print(file=self.stream, flush=True)


def make_executor(workers: int | None, scheduler: str | None, allow_remote: bool = False):
    """(executor, close, worker count): a local process pool, or a Dask cluster's executor."""
    if scheduler:
        _loopback_scheduler(scheduler, allow_remote)
        try:
            from dask.distributed import Client
        except ImportError:
            raise SweepError("--scheduler needs Dask: pip install 'dctsim[dask]'") from None
        try:
            client = Client(scheduler, timeout=10)
        except (OSError, TimeoutError) as exc:
            raise SweepError(f"--scheduler {scheduler}: cannot connect: {exc}") from None
        n = max(1, sum(w.get("nthreads", 1) for w in client.scheduler_info()["workers"].values()))
        executor = client.get_executor(pure=False)
        return executor, client.close, n
    n = workers or os.cpu_count() or 1
    pool = ProcessPoolExecutor(max_workers=n)
    return pool, lambda: pool.shutdown(wait=True, cancel_futures=True), n


def run_sweep(spec: Spec, out: str | Path, *, workers: int | None = None, scheduler: str | None = None,
              allow_remote: bool = False, executor: Executor | None = None, progress: bool = True,
              fresh: bool = False, plots: bool = True, chunk: int | None = None, on_start=None) -> SweepResult:
    """Run every row not yet in ``OUT/rows.partial.csv`` (resume), then write the table, summary and plots.
    Nothing is written before the executor is up (a scheduler that cannot be reached leaves no files);
    ``on_start(workers)`` is called then."""
    out = Path(out)
    partial, meta = out / PARTIAL, out / "sweep.meta.json"
    fingerprint = spec.fingerprint()
    done: dict[int, dict] = {}
    resume = partial.exists() and not fresh
    if resume:
        old = json.loads(meta.read_text()) if meta.exists() else {}
        if old.get("fingerprint") != fingerprint:
            raise SweepError(f"{partial}: rows of a different sweep (the file changed); use --fresh to start over")
        done = {r["index"]: r for r in read_rows(partial) if r["index"] < spec.rows}
    todo = [i for i in range(spec.rows) if i not in done]
    close = None
    n_workers = 1
    if executor is None and todo:
        executor, close, n_workers = make_executor(workers, scheduler, allow_remote)
    if on_start is not None:
        on_start(n_workers)
    start = time.perf_counter()
    bar = Progress(spec.rows, len(done), enabled=progress)
    try:
        out.mkdir(parents=True, exist_ok=True)
        if not resume:
            write_atomic(meta, json.dumps({"name": spec.name, "fingerprint": fingerprint, "rows": spec.rows}))
            write_atomic(partial, rows_csv(spec, []))
        if todo:
            size = chunk or max(1, min(64, len(todo) // (n_workers * 8) or 1))
            with open(partial, "a", encoding="utf-8") as sink:
                pending = {executor.submit(run_chunk, spec, c) for c in _chunks(todo, size)}
                while pending:
                    finished, pending = wait(pending, return_when=FIRST_COMPLETED)
                    for fut in finished:
                        rows = fut.result()
                        sink.write(rows_csv(spec, rows, header=False))
                        sink.flush()
                        for r in rows:
                            done[r["index"]] = r
                        bar.update(len(rows))
    finally:
        bar.close()
        if close is not None:
            close()
    rows = [_normalise(done[i]) for i in range(spec.rows)]
    result = SweepResult(spec, rows, summarise(spec, rows), sensitivity(spec, rows), out, resumed=spec.rows - len(todo),
                         wall_s=time.perf_counter() - start, workers=n_workers)
    result.files = write_outputs(result, plots)
    partial.unlink(missing_ok=True)
    meta.unlink(missing_ok=True)
    return result


def _normalise(row: dict) -> dict:
    """A row as it reads back from CSV, so fresh and resumed rows (and every executor) give the same table."""
    return {k: _parse_cell(k, _cell(v)) for k, v in row.items()}


def write_outputs(result: SweepResult, plots: bool = True) -> list[Path]:
    out, spec = result.out, result.spec
    files = [out / "results.csv", out / "summary.json"]
    write_atomic(files[0], rows_csv(spec, result.rows))
    write_atomic(files[1], json.dumps({"name": spec.name, "rows": len(result.rows), "summary": result.summary,
                                       "sensitivity": result.sensitivity}, indent=2))
    try:
        import pyarrow  # noqa: F401
    except ImportError:
        pass
    else:
        files.append(_write_parquet(result, out / "results.parquet"))
    if plots:
        from scenarios.plots import plot_sweep

        files += plot_sweep(result, out)
    return files


def _write_parquet(result: SweepResult, path: Path) -> Path:
    import pyarrow as pa
    import pyarrow.parquet as pq

    cols = columns(result.spec)
    table = pa.table({c: [r.get(c) for r in result.rows] for c in cols})
    tmp = path.with_suffix(".parquet.tmp")
    pq.write_table(table, tmp)
    os.replace(tmp, path)
    return path
