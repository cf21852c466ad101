"""How much do Table 3's predicted rows depend on which open-loop calibration is shipped?

    python benchmarks/calibration_spread.py [--fits K] [--evals N] [--workers N]

The 12 open-loop rows do not pin the seven fitted [CALIB] parameters down: differential evolution started from
different seeds ends at different sets that fit about equally well. This runs K such fits
(calibrate_table3.fit, seeds 1…K), then the whole Table 3 through the TCU for each (positions moved with
X_C), and prints each fit's cost and counts, and per row the spread of our duration over the fits beside
the paper's. A row whose paper value lies outside that spread is missed for a reason calibration within
the plausible ranges does not reach. The shipped set is included as fit 0.
"""

import argparse
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

import calibrate_table3 as cal

from dctsim.plant import load_params
from dctsim.plant.params import FIELDS
from dctsim.scenarios.studies.table3 import match_counts


def shipped() -> dict:
    """The set in plant/params/*.toml, as calibrate_table3 names its values (read, not copied)."""
    files = {c: load_params(clutch=c) for c in ("wet", "dry")}
    out = {}
    for key in cal.RANGES:
        clutch, _, name = key.rpartition(":")
        field = FIELDS[name]
        out[key] = getattr(files[clutch or "wet"], field.attr) / field.factor
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--fits", type=int, default=4)
    ap.add_argument("--evals", type=int, default=2400)
    ap.add_argument("--workers", type=int, default=1)
    args = ap.parse_args()
    shipped_set = shipped()
    fits = [("shipped", shipped_set, cal.objective(shipped_set, fixed={}))]
    for seed in range(1, args.fits + 1):
        t0 = time.perf_counter()
        values, cost = cal.fit(args.evals, seed=seed, workers=args.workers, fixed={})
        print(
            f"[fit {seed}/{args.fits}] cost {cost:.5f} in {time.perf_counter() - t0:.0f} s", file=sys.stderr
        )
        if all(
            abs(values[k] - shipped_set[k])
            <= 1e-3 * abs(shipped_set[k]) + (0.5 if k == "chamfer.count" else 0)
            for k in shipped_set
        ):
            fits[0] = (f"seed {seed}*", shipped_set, fits[0][2])  # the shipped set is this fit, rounded
            continue
        fits.append((f"seed {seed}", values, cost))
    tables = []
    print(
        f"{'fit':8s} {'cost':>8s} {'max OL err':>10s} {'±5 %':>5s} {'signs':>6s}  "
        + "  ".join(k.split(".")[-1][:12] for k in shipped_set)
    )
    for name, values, cost in fits:
        rows = cal.predict(values)
        tables.append(rows)
        ol = max(abs(r.error_pct) for r in rows if r.strategy == "open-loop")
        within, same, n = match_counts(rows)
        print(
            f"{name:8s} {cost:8.5f} {ol:9.1f}% {within:2d}/36 {same:2d}/{n}  "
            + "  ".join(f"{values[k]:12.4g}" for k in shipped_set)
        )
    print()
    print(f"{'row':40s} {'paper':>7s} {'min':>7s} {'median':>7s} {'max':>7s}  paper inside")
    inside = 0
    for i, r in enumerate(tables[0]):
        ours = [t[i].duration_ms for t in tables if t[i].duration_ms is not None]
        lo, hi = min(ours), max(ours)
        ok = lo * 0.95 <= r.paper_ms <= hi * 1.05
        inside += ok
        print(
            f"{r.clutch} {r.strategy:18s} θ_H={r.alignment:<4g} {r.shift:4s}  {r.paper_ms:7.2f} {lo:7.2f} "
            f"{statistics.median(ours):7.2f} {hi:7.2f}  {'yes' if ok else 'NO'}"
        )
    print(
        f"\nthe paper within ±5 % of the spread over {len(tables)} calibrations: {inside}/36"
        + ("  (* = the shipped set)" if fits[0][0] != "shipped" else "")
    )


if __name__ == "__main__":
    main()
