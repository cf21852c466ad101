"""Fit the [CALIB] plant parameters to the open-loop rows of the paper's Table 3 (done in the open).

    python benchmarks/calibrate_table3.py [--evals N] [--seed N] [--set KEY=VALUE ...] [--workers N]
                                          [--predict]

Differential evolution (scipy, seeded) over the few parameters the paper does not give and that set the
durations,
each clipped to its physically plausible range (model-notes §2). Prints the best set and its errors;
the chosen values are then written, by hand and with a [CALIB] tag, into plant/params/*.toml; the durations,
cost and predicted table printed are those of the values to 4 digits, as they ship.
Only the 12 open-loop cases are fitted: the strategies' rows are predictions, not fits.
"""

import argparse

import numpy as np
from scipy.optimize import differential_evolution

from dctsim.plant import Plant, load_params
from dctsim.plant.params import fit_tool_for
from dctsim.scenarios.cli.common import assignments
from dctsim.scenarios.studies.table3 import ALIGNMENTS, PAPER_MS, positions_for

#: parameter → (low, high): plausible ranges from model-notes §2; "dry:" keys apply to the dry set only
RANGES = {
    "hydraulics.supply_bar": (12, 25),
    "hydraulics.solenoid_time_constant_ms": (2, 10),
    "hydraulics.orifice_active_mm": (1.5, 4.0),  # high-flow on/off valve feeding a 20 mm bore
    "speeds.downshift_engaged_ratio": (0.80, 0.92),
    "wet:drag.clutch_viscous_Nms_per_rad": (0.053, 0.067),  # keeps γ₄·T_CL at 8–10 N·m (SEED §4.3)
    "sleeve.hub_contact_mm": (4.5, 6.5),  # X_C; full travel kept 3 mm beyond it
    "chamfer.count": (30, 60),
}


FIXED: dict = {}  # --set: parameters held at a value during the fit (both clutches)


def plant_overrides(values: dict, clutch: str, fixed=None) -> dict:
    """Overrides (key → value) of one clutch's parameter set for fitted ``values`` (and the held ones)."""
    fixed = FIXED if fixed is None else fixed
    sets = {k.split(":")[-1]: v for k, v in values.items() if ":" not in k or k.startswith(clutch + ":")}
    # tied parameters follow the fitted one (a held one is as the user set it, ties and all)
    if "hydraulics.orifice_active_mm" in values:
        sets["hydraulics.orifice_idle_mm"] = values["hydraulics.orifice_active_mm"]
    if "sleeve.hub_contact_mm" in values:
        sets["sleeve.full_travel_mm"] = values["sleeve.hub_contact_mm"] + 3.0
    if "chamfer.count" in sets:
        sets["chamfer.count"] = round(values["chamfer.count"])
    return {**fixed, **sets}


def tcu_overrides(values: dict, fixed=None) -> dict:
    """The TCU calibration's positions moved with the fitted (or held) X_C."""
    fixed = FIXED if fixed is None else fixed
    x_c = values.get("sleeve.hub_contact_mm", fixed.get("sleeve.hub_contact_mm"))
    return {} if x_c is None else positions_for(float(x_c))


def durations(values: dict, fixed=None) -> dict:
    """The 12 open-loop durations (ms) of the plant alone, solenoid energised until engaged."""
    out = {}
    for clutch in ("wet", "dry"):
        p = fit_tool_for(
            load_params(clutch=clutch, overrides=plant_overrides(values, clutch, fixed)), "open-loop"
        )
        for shift in ("up", "down"):
            for i, alignment in enumerate(ALIGNMENTS):
                plant = Plant(p, shift, alignment, trace=False)
                plant.command(active=True)
                t = 0.0
                while not plant.engaged and t < 0.2:
                    t += 1e-3
                    plant.advance_to(t)
                ev = plant.events()["engaged"]
                out[(clutch, shift, i)] = 1e3 * ev if ev else 400.0
    return out


def objective(values: dict, fixed=None) -> float:
    """The fit's cost: mean squared relative error of the 12 open-loop rows, plus a penalty beyond ±4 %."""
    d = durations(values, fixed)
    rel = np.array([d[(c, s, i)] / PAPER_MS[(c, "open-loop", s)][i] - 1 for (c, s, i) in d])
    return float(np.mean(rel**2) + 10 * np.maximum(np.abs(rel) - 0.04, 0).max() ** 2)


def fit(evals: int, seed: int = 1, workers: int = 1, fixed=None) -> tuple[dict, float]:
    """Differential evolution over RANGES less the held parameters; the best values and their cost."""
    fixed = FIXED if fixed is None else dict(fixed)
    held = set(fixed)
    keys = [k for k in RANGES if k.split(":")[-1] not in held]  # a held parameter is not fitted
    lo = np.array([RANGES[k][0] for k in keys])
    hi = np.array([RANGES[k][1] for k in keys])
    cost = _Cost(keys, lo, hi, fixed)
    res = differential_evolution(
        cost,
        [(0, 1)] * len(keys),
        seed=seed,
        popsize=5,
        maxiter=max(1, evals // (5 * len(keys))),
        tol=1e-6,
        polish=False,
        workers=workers,
        updating="deferred" if workers > 1 else "immediate",
    )
    return cost.unpack(res.x), float(res.fun)


def predict(values: dict, fixed=None):
    """Table 3 through the TCU (positions moved with X_C) for a fitted set: the rows."""
    from dctsim.ecu import load_calibration
    from dctsim.scenarios.studies.table3 import run_table3

    per_clutch = {c: plant_overrides(values, c, fixed) for c in ("wet", "dry")}
    return run_table3(clutch_overrides=per_clutch, cal=load_calibration(None, tcu_overrides(values, fixed)))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--evals", type=int, default=2400)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="hold a plant parameter at this value during the fit (repeatable); a held one's "
        "tied parameter (orifice_idle_mm, full_travel_mm) is yours to set too",
    )
    ap.add_argument(
        "--workers",
        type=int,
        default=1,
        help="processes for the population (scipy workers; "
        "> 1 updates the population in batches: another path)",
    )
    ap.add_argument(
        "--predict", action="store_true", help="then run the whole Table 3 through the TCU with it"
    )
    ap.add_argument(
        "--range",
        action="append",
        default=[],
        metavar="KEY=LOW:HIGH",
        help="fit a parameter of RANGES over another range (repeatable; e.g. "
        "wet:drag.clutch_viscous_Nms_per_rad=0.02:0.067 frees the clutch-pack drag below the paper's "
        "8–10 N·m, docs/table3.md)",
    )
    args = ap.parse_args()
    FIXED.update(assignments(args.set, "--set"))
    for item in args.range:
        key, _, span = item.partition("=")
        low, _, high = span.partition(":")
        if key not in RANGES or not low or not high or not float(low) < float(high):
            ap.error(f"--range {item}: KEY=LOW:HIGH with KEY one of {', '.join(RANGES)}")
        RANGES[key] = (float(low), float(high))
    best, _ = fit(args.evals, args.seed, args.workers)
    # what ships is the set to 4 digits: its rows and cost are printed, not the unrounded optimum's (a row
    # near a chamfer knife-edge moves by milliseconds on the fourth digit of an orifice)
    best = {k: float(f"{v:.4g}") for k, v in best.items()}
    cost = objective(best)
    d = durations(best)
    for k, v in best.items():
        print(f"{k} = {v:g}")
    for k, v in tcu_overrides(best).items():
        print(f"ecu {k} = {v:g}")
    for (c, s, i), v in d.items():
        paper = PAPER_MS[(c, "open-loop", s)][i]
        print(f"{c} {s} {ALIGNMENTS[i]}: {v:7.2f} vs {paper:6.2f} ({100 * (v / paper - 1):+.1f} %)")
    print("cost", cost)
    if args.predict:
        from dctsim.scenarios.reports.text import format_table

        print(format_table(predict(best)))


class _Cost:
    """The fit's objective, picklable for scipy's worker pool."""

    def __init__(self, keys, lo, hi, fixed):
        self.keys, self.lo, self.hi, self.fixed = keys, lo, hi, fixed

    def unpack(self, z) -> dict:
        """Unit-cube point → parameter values in their ranges."""
        return {
            k: float(v)
            for k, v in zip(self.keys, self.lo + np.clip(z, 0, 1) * (self.hi - self.lo), strict=True)
        }

    def __call__(self, z):
        return objective(self.unpack(z), self.fixed)


if __name__ == "__main__":
    main()
