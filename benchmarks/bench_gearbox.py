"""How fast the whole gearbox runs in batch against real time, for docs/benchmarks.md.

    python benchmarks/bench_gearbox.py [--repeat N]        # ≈ 30 s

For each drive sequence and clutch: × real time of ``run_drive(…, "batch")`` (gearbox, TCU with the
pre-selection layer, vehicle; encoded frames in the lockstep order), median of N runs after one warm-up;
and, for scale, the single synchroniser's batch engagement (Table 3's wet up-shift, open loop) the same way.
Wall-clock figures: they vary with the machine and its load.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

from dctsim.scenarios.format import load_scenario
from dctsim.scenarios.nodes.drive import SEQUENCES
from dctsim.scenarios.wirings.batch import run_sequence
from dctsim.scenarios.wirings.drive import run_drive

CASE = Path(__file__).resolve().parents[1] / "scenarios" / "files" / "table3" / "wet_up_open_loop_a25.toml"


def rate(run, simulated_s: float, repeat: int) -> float:
    run()  # warm-up: compiled kernels, caches
    walls = []
    for _ in range(repeat):
        start = time.perf_counter()
        run()
        walls.append(time.perf_counter() - start)
    return simulated_s / statistics.median(walls)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    scenario = load_scenario(CASE)
    single = rate(lambda: run_sequence(scenario), scenario.max_s, args.repeat)
    print(f"single synchroniser, batch: {single:5.2f}× real time ({scenario.max_s:g} s simulated)")
    for name, sequence in SEQUENCES.items():
        for clutch in ("wet", "dry"):
            x = rate(lambda n=name, c=clutch: run_drive(n, c, "batch"), sequence.duration_s, args.repeat)
            print(f"whole gearbox, {name:15s} {clutch}: {x:5.2f}× real time ({sequence.duration_s:g} s)")


if __name__ == "__main__":
    main()
