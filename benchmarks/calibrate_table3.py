"""Fit the [CALIB] plant parameters to the open-loop rows of the paper's Table 3 (done in the open).

    python benchmarks/calibrate_table3.py [--evals N] [--set KEY=VALUE ...] [--workers N]

Differential evolution (scipy, seeded) over the few parameters the paper does not give and that set the durations,
each clipped to its physically plausible range (model-notes §2). Prints the best set and its errors;
the chosen values are then written, by hand and with a [CALIB] tag, into plant/params/*.toml.
Only the 12 open-loop cases are fitted: the strategies' rows are predictions, not fits.
"""

import argparse

import numpy as np
from scipy.optimize import differential_evolution

from plant import Plant, load_params
from scenarios.table3 import ALIGNMENTS, PAPER_MS

#: parameter → (low, high): plausible ranges from model-notes §2; "dry:" keys apply to the dry set only
RANGES = {
    "hydraulics.supply_bar": (12, 25),
    "hydraulics.solenoid_time_constant_ms": (2, 10),
    "hydraulics.orifice_active_mm": (1.5, 4.0),  # high-flow on/off valve feeding a 20 mm bore
    "speeds.downshift_engaged_ratio": (0.80, 0.92),
    "wet:drag.clutch_viscous_Nms_per_rad": (0.053, 0.067),  # keeps γ₄·T_CL at 8–10 N·m (SEED §4.3)
    "dry:drag.shaft_group_Nm": (0.2, 3.0),
    "sleeve.hub_contact_mm": (4.5, 6.5),  # X_C; full travel kept 3 mm beyond it
    "chamfer.count": (30, 60),
}


FIXED: list[str] = []  # --set: parameters held at a value during the fit (both clutches)


def durations(values: dict, fixed=None) -> dict:
    fixed = FIXED if fixed is None else fixed
    out = {}
    for clutch in ("wet", "dry"):
        sets = [f"{k.split(':')[-1]}={v}" for k, v in values.items() if ":" not in k or k.startswith(clutch + ":")]
        # tied parameters follow the fitted one (a held one is as the user set it, ties and all)
        if "hydraulics.orifice_active_mm" in values:
            sets.append(f"hydraulics.orifice_idle_mm={values['hydraulics.orifice_active_mm']}")
        if "sleeve.hub_contact_mm" in values:
            sets.append(f"sleeve.full_travel_mm={values['sleeve.hub_contact_mm'] + 3.0}")
        sets = [f"chamfer.count={round(values['chamfer.count'])}" if s.startswith("chamfer.count=") else s for s in sets]
        p = load_params(clutch=clutch, overrides=list(fixed) + sets)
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


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--evals", type=int, default=200)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="hold a plant parameter at this value during the fit (repeatable); a held one's "
                         "tied parameter (orifice_idle_mm, full_travel_mm) is yours to set too")
    ap.add_argument("--workers", type=int, default=1, help="processes for the population (scipy workers)")
    args = ap.parse_args()
    FIXED[:] = args.set
    held = {item.split("=", 1)[0] for item in args.set}
    keys = [k for k in RANGES if k.split(":")[-1] not in held]  # a held parameter is not fitted
    lo = np.array([RANGES[k][0] for k in keys])
    hi = np.array([RANGES[k][1] for k in keys])

    cost = _Cost(keys, lo, hi, list(args.set))
    res = differential_evolution(cost, [(0, 1)] * len(keys), seed=1, popsize=5,
                                 maxiter=max(1, args.evals // (5 * len(keys))), tol=1e-6, polish=False,
                                 workers=args.workers, updating="deferred" if args.workers > 1 else "immediate")
    best = cost.unpack(res.x)
    d = durations(best)
    for k, v in best.items():
        print(f"{k} = {v:.4g}")
    for (c, s, i), v in d.items():
        paper = PAPER_MS[(c, "open-loop", s)][i]
        print(f"{c} {s} {ALIGNMENTS[i]}: {v:7.2f} vs {paper:6.2f} ({100 * (v / paper - 1):+.1f} %)")
    print("cost", res.fun, "evals", res.nfev)


class _Cost:
    """The fit's objective, picklable for scipy's worker pool."""

    def __init__(self, keys, lo, hi, fixed):
        self.keys, self.lo, self.hi, self.fixed = keys, lo, hi, fixed

    def unpack(self, z) -> dict:
        """Unit-cube point → parameter values in their ranges."""
        return {k: float(v) for k, v in zip(self.keys, self.lo + np.clip(z, 0, 1) * (self.hi - self.lo))}

    def __call__(self, z):
        d = durations(self.unpack(z), self.fixed)
        rel = np.array([d[(c, s, i)] / PAPER_MS[(c, "open-loop", s)][i] - 1 for (c, s, i) in d])
        return float(np.mean(rel**2) + 10 * np.maximum(np.abs(rel) - 0.04, 0).max() ** 2)


if __name__ == "__main__":
    main()
