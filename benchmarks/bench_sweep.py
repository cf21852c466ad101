"""Sweep throughput for docs/benchmarks.md.

    python benchmarks/bench_sweep.py [--samples 10000]

A Monte Carlo of wet up-shift open-loop engagements (random alignment, cone friction, supply pressure, drag
scale, oil viscosity), run with 1 and then 2 local workers. Prints engagements per second, per core, and
the speed-up from 1 to 2 workers; checks that both tables are identical. Wall-clock figures.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

from dctsim.scenarios.studies.sweep import load_spec, run_sweep

SPEC = """
[sweep]
name = "bench_monte_carlo"
seed = 7
samples = {samples}
[base]
clutch = "wet"
shift = "up"
strategy = "open-loop"
[random]
alignment = {{ uniform = [0.0, 1.0] }}
"plant.cone.friction_dynamic" = {{ normal = [0.12, 0.008] }}
"plant.hydraulics.supply_bar" = {{ normal = [17.8, 0.5] }}
"plant.drag.scale" = {{ uniform = [0.8, 1.2] }}
"plant.oil.viscosity_Pa_s" = {{ lognormal = [0.017, 0.15] }}
"""


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--samples", type=int, default=10_000)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        path = tmp / "mc.toml"
        path.write_text(SPEC.format(samples=args.samples))
        spec = load_spec(path)
        rates = {}
        for workers in (1, 2):
            t0 = time.perf_counter()
            result = run_sweep(spec, tmp / f"w{workers}", workers=workers)
            wall = time.perf_counter() - t0
            rates[workers] = len(result.rows) / wall
            s = result.summary[0]
            print(
                f"{workers} worker(s): {len(result.rows)} engagements in {wall:.1f} s = "
                f"{rates[workers]:.1f}/s, "
                f"{rates[workers] / workers:.1f}/s per core (mean {s['mean_ms']:.1f} ms, p95 "
                f"{s['p95_ms']:.1f} ms, "
                f"failures {100 * s['failure_rate']:.2f} %)",
                flush=True,
            )
        same = (tmp / "w1" / "results.csv").read_bytes() == (tmp / "w2" / "results.csv").read_bytes()
        print(
            f"speed-up 1 → 2 workers: {rates[2] / rates[1]:.2f}× ({os.cpu_count()} cores); tables "
            f"identical: {same}"
        )
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
