"""The highest and lowest cylinder pressures over many engagements, sampled every 5 µs.

    python benchmarks/pressure_peaks.py [--alignments N]      # ≈ 30 s for 50 alignments (600 engagements)

Both clutches and shifts, the three strategies, N alignments in [0, 1); prints the peak and the lowest
pressure (bar gauge) with the case each came from. The TCU's pressure plausibility limits and the physics
notes on the cylinders (docs/physics.md) are checked against these figures.
"""

from __future__ import annotations

import argparse
import sys

from dctsim.plant import load_params
from dctsim.scenarios.run.batch import run_engagement


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--alignments", type=int, default=50)
    args = ap.parse_args()
    peak: tuple[float, tuple] = (float("-inf"), ())
    lowest: tuple[float, tuple] = (float("inf"), ())
    for clutch in ("wet", "dry"):
        p = load_params(clutch=clutch, overrides={"numerics.trace_interval_us": 5})
        for shift in ("up", "down"):
            for k in range(args.alignments):
                for strategy in ("open-loop", "sleeve-override", "excitation-trigger"):
                    case = (clutch, shift, k / args.alignments, strategy)
                    trace = run_engagement(p, shift, k / args.alignments, strategy, trace=True).trace
                    assert trace is not None
                    high = max(trace["p_active_pa"].max(), trace["p_idle_pa"].max()) / 1e5
                    low = min(trace["p_active_pa"].min(), trace["p_idle_pa"].min()) / 1e5
                    peak = max(peak, (float(high), case))
                    lowest = min(lowest, (float(low), case))
    n = 12 * args.alignments
    print(
        f"{n} engagements: peak {peak[0]:.1f} bar ({' '.join(map(str, peak[1]))}), "
        f"lowest {lowest[0]:.2f} bar ({' '.join(map(str, lowest[1]))})"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
