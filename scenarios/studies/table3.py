"""The seed paper's Table 3: 36 engagements (clutch × strategy × alignment × shift), ours beside the
paper's."""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from dctsim.dbc import Codec
from dctsim.ecu import Calibration, load_calibration
from dctsim.ground.errors import ParamError
from dctsim.plant import load_params
from dctsim.plant.params import PARAM_SETS, Value
from dctsim.scenarios.results.engagement import EngagementResult
from dctsim.scenarios.run.batch import run_engagement

#: the paper's three alignment cases θ_H < δ/2, = δ/2, > δ/2, read as δ/4, δ/2, 3δ/4 (model-notes §1.9.6)
ALIGNMENTS = (0.25, 0.5, 0.75)
ALIGNMENT_LABELS = {0.25: "< δ/2", 0.5: "= δ/2", 0.75: "> δ/2"}
#: paper strategy names → ours
STRATEGY_NAMES = {
    "open-loop": "Open loop",
    "sleeve-override": "Closed loop",
    "excitation-trigger": "Control tool",
}
CLUTCHES = ("wet", "dry")
SHIFTS = ("up", "down")

#: Table 3 of the seed paper, duration of engagement in ms: (clutch, strategy, shift) → (<δ/2, =δ/2, >δ/2)
PAPER_MS = {
    ("wet", "open-loop", "up"): (89.57, 83.09, 81.84),
    ("wet", "open-loop", "down"): (56.57, 57.89, 62.62),
    ("wet", "sleeve-override", "up"): (101.49, 83.03, 81.79),
    ("wet", "sleeve-override", "down"): (56.52, 57.84, 73.28),
    ("wet", "excitation-trigger", "up"): (86.05, 82.54, 83.93),
    ("wet", "excitation-trigger", "down"): (56.58, 83.46, 76.51),
    ("dry", "open-loop", "up"): (83.53, 86.80, 84.18),
    ("dry", "open-loop", "down"): (57.65, 60.02, 58.72),
    ("dry", "sleeve-override", "up"): (83.53, 86.80, 92.37),
    ("dry", "sleeve-override", "down"): (57.65, 60.02, 67.04),
    ("dry", "excitation-trigger", "up"): (80.58, 79.77, 79.06),
    ("dry", "excitation-trigger", "down"): (56.01, 54.14, 54.07),
}


@dataclass
class Row:
    clutch: str
    strategy: str
    alignment: float
    shift: str
    duration_ms: float | None
    paper_ms: float
    result: EngagementResult

    @property
    def error_pct(self) -> float | None:
        return None if self.duration_ms is None else 100.0 * (self.duration_ms / self.paper_ms - 1.0)


def cases():
    for clutch in CLUTCHES:
        for strategy in STRATEGY_NAMES:
            for i, alignment in enumerate(ALIGNMENTS):
                for shift in SHIFTS:
                    yield clutch, strategy, alignment, shift, PAPER_MS[(clutch, strategy, shift)][i]


#: The paper's method for its closed-loop rows: the override simulated "using ideal input pressures" (§2.2),
#: read with Fig. 9's text: the push-back ideal (eq. (9)'s lag skipped), then "a delay as the pressures are
#: released in the second cylinder and the active cylinder is again pressurised" — eq. (9)'s lags on the
#: re-application. It changes nothing until an override fires.
PAPER_OVERRIDE_INPUTS = "ideal-push-back"


#: the TCU's positions that follow the gearbox's X_C (mm past it): the override's hub zone 0.1 mm past it
#: (past the chamfer tips), the tool trigger 0.1 mm before it, "engaged" 0.2 mm short of full travel
#: (X_C + 3 mm) — as shipped, 5.9 / 5.7 / 8.6 mm for X_C = 5.8 mm (docs/calibration.md)
TCU_FROM_X_C = {"position.hub_zone_mm": 0.1, "excitation.trigger_mm": -0.1, "position.engaged_mm": 2.8}


def positions_for(x_c_mm: float) -> dict[str, float]:
    """The TCU calibration's positions for a gearbox whose hub contact X_C is ``x_c_mm``."""
    return {key: round(x_c_mm + offset, 4) for key, offset in TCU_FROM_X_C.items()}


def run_table3(
    overrides: Mapping[str, Value] | None = None,
    cal: Calibration | None = None,
    trace: bool = False,
    progress: Callable[[int, int, Row], None] | None = None,
    override_inputs: str = PAPER_OVERRIDE_INPUTS,
    clutch_overrides: Mapping[str, Mapping[str, Value]] | None = None,
    param_set: str = "shipped",
) -> list[Row]:
    """The 36 engagements on the embedded parameter set ``param_set`` (``PARAM_SETS``; for another set
    than the shipped one the TCU's positions follow its X_C, :func:`positions_for`). Plant overrides
    (key → value) apply in this order, the last winning: ``clutch_overrides`` (clutch → overrides of that
    clutch's set only), ``override_inputs``, ``overrides`` (both clutches)."""
    if param_set not in PARAM_SETS:
        raise ParamError(f"parameter set {param_set!r}: one of {', '.join(PARAM_SETS)}")
    files = PARAM_SETS[param_set]
    codec = Codec()
    if cal is None:
        x_c = load_params(files["wet"]).hub_contact * 1e3 if param_set != "shipped" else None
        cal = load_calibration(None, positions_for(x_c) if x_c is not None else None)
    params = {
        clutch: load_params(
            files[clutch],
            overrides={
                **(clutch_overrides or {}).get(clutch, {}),
                "hydraulics.override_inputs": override_inputs,
                **(overrides or {}),
            },
            source="--set",
        )
        for clutch in CLUTCHES
    }
    rows = []
    all_cases = list(cases())
    for n, (clutch, strategy, alignment, shift, paper) in enumerate(all_cases, 1):
        result = run_engagement(params[clutch], shift, alignment, strategy, cal, codec, trace=trace)
        row = Row(clutch, strategy, alignment, shift, result.duration_ms, paper, result)
        rows.append(row)
        if progress:
            progress(n, len(all_cases), row)
    return rows


def difference_with_open_loop(rows: list[Row]) -> dict:
    """(clutch, strategy, alignment, shift) → (ours, paper) difference with the same case in open loop, ms."""
    base = {(r.clutch, r.alignment, r.shift): r for r in rows if r.strategy == "open-loop"}
    out = {}
    for r in rows:
        if r.strategy == "open-loop":
            continue
        b = base[(r.clutch, r.alignment, r.shift)]
        ours = None if r.duration_ms is None or b.duration_ms is None else r.duration_ms - b.duration_ms
        out[(r.clutch, r.strategy, r.alignment, r.shift)] = (ours, r.paper_ms - b.paper_ms)
    return out


def same_sign(ours: float | None, paper: float) -> bool:
    """Our difference with open loop has the paper's sign (no difference has none)."""
    return ours is not None and ours != 0.0 and (ours > 0) == (paper > 0)


def within_tolerance(r: Row) -> bool:
    """The row's duration is within ±5 % of the paper's (the first of the two measures)."""
    return r.error_pct is not None and abs(r.error_pct) <= 5.0


def match_counts(rows: list[Row]) -> tuple[int, int, int]:
    """The two measures of the comparison: rows within ±5 %, and of the paper's differences with open loop
    > 1 ms, how many ours has with the same sign, out of how many."""
    within = sum(1 for r in rows if within_tolerance(r))
    signed = [(ours, paper) for ours, paper in difference_with_open_loop(rows).values() if abs(paper) > 1.0]
    return within, sum(1 for ours, paper in signed if same_sign(ours, paper)), len(signed)


def rows_json(rows: list[Row]) -> dict[str, Any]:
    return {
        "rows": [
            {
                "clutch": r.clutch,
                "strategy": r.strategy,
                "alignment": r.alignment,
                "shift": r.shift,
                "duration_ms": r.duration_ms,
                "paper_ms": r.paper_ms,
                "overrides": r.result.overrides,
                "engaged": r.result.engaged,
            }
            for r in rows
        ],
        "summary": summary(rows),
    }


def summary(rows: list[Row]) -> dict[str, Any]:
    """The two measures of the comparison, and the worst row."""
    within, same, signed = match_counts(rows)
    errors = [abs(r.error_pct) for r in rows if r.error_pct is not None]
    return {
        "rows": len(rows),
        "within_5_percent": within,
        "worst_error_percent": round(max(errors), 2) if errors else None,
        "differences_over_1_ms": signed,
        "differences_with_the_papers_sign": same,
        "open_loop_worst_error_percent": round(
            max(abs(r.error_pct) for r in rows if r.strategy == "open-loop" and r.error_pct is not None), 2
        ),
        "open_loop_wet_minus_dry_rms_ms": wet_minus_dry_rms_ms(rows),
    }


def wet_minus_dry_rms_ms(rows: list[Row]) -> float | None:
    """RMS over the six open-loop cases of (ours − the paper's) wet-minus-dry difference, ms. In this
    model the wet and dry sets differ only by the clutch pack's drag T_CL, so this measures T_CL alone."""
    ol = {(r.clutch, r.shift, r.alignment): r.duration_ms for r in rows if r.strategy == "open-loop"}
    errors = []
    for shift in ("up", "down"):
        for i, alignment in enumerate(ALIGNMENTS):
            wet, dry = ol.get(("wet", shift, alignment)), ol.get(("dry", shift, alignment))
            if wet is None or dry is None:
                return None
            paper = PAPER_MS[("wet", "open-loop", shift)][i] - PAPER_MS[("dry", "open-loop", shift)][i]
            errors.append((wet - dry) - paper)
    return round(math.sqrt(sum(e * e for e in errors) / len(errors)), 2)
