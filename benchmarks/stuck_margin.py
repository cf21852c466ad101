"""How long does a healthy sleeve stand still under a push where nothing holds it? The stuck-sleeve check's
calibration (``stuck.time_ms``) must lie above the longest such time of every legitimate engagement.

    python benchmarks/stuck_margin.py [--workers N] [--quick]

Runs, in batch, engage → disengage → engage sequences (each request given time to finish, retry or fail)
over both clutches, both shift cases, the three strategies, alignments 0.05 … 0.95, supply pressures 15 …
25 bar and oil at 20, 75 and 110 °C — cold oil and low pressure include the case where the pack's drag holds
the ring blocked for the whole engagement timeout — and prints the longest pushed time without motion any
TCU's check saw (with ``stuck.time_ms`` set out of reach, so that nothing stops at it), and where.
"""

from __future__ import annotations

import argparse
import itertools
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

SCENARIO = """name = "stuck_margin"
[plant]
clutch = "{clutch}"
shift = "{shift}"
alignment = {alignment}
set = {{ "hydraulics.supply_bar" = {supply}, "oil.temperature_C" = {temperature} }}
[ecu]
strategy = "{strategy}"
set = {{ "stuck.time_ms" = 10000 }}
[run]
clock = "lockstep"
max_ms = 2600
settle_ms = 10
[[sequence]]
request = "engage"
at_ms = 10
[[sequence]]
request = "disengage"
at_ms = 1200
[[sequence]]
request = "engage"
at_ms = 1600
"""


def longest(point: tuple) -> tuple[float, tuple]:
    """The longest pushed time without motion (ms) in one grid point's sequence."""
    from dctsim.ecu.single import stuck
    from dctsim.scenarios.format import load_scenario
    from dctsim.scenarios.run import batch

    seen = [0.0]
    original = stuck.StuckSleeveMonitor.sample

    def sample(self, *args):
        active = original(self, *args)
        seen[0] = max(seen[0], self.longest_ms)
        return active

    stuck.StuckSleeveMonitor.sample = sample  # type: ignore[method-assign]
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "stuck_margin.toml"
        path.write_text(SCENARIO.format(**dict(zip(NAMES, point, strict=True))), encoding="utf-8")
        batch.run_sequence(load_scenario(path))
    stuck.StuckSleeveMonitor.sample = original  # type: ignore[method-assign]
    return seen[0], point


NAMES = ("clutch", "shift", "strategy", "alignment", "supply", "temperature")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--quick", action="store_true", help="alignments 0.25 and 0.75 only")
    args = ap.parse_args()
    alignments = (0.25, 0.75) if args.quick else tuple(round(0.05 + 0.1 * k, 2) for k in range(10))
    grid = list(
        itertools.product(
            ("wet", "dry"),
            ("up", "down"),
            ("open-loop", "sleeve-override", "excitation-trigger"),
            alignments,
            (15.0, 18.91, 25.0),
            (20, 75, 110),
        )
    )
    start = time.perf_counter()
    results = []
    with ProcessPoolExecutor(args.workers) as pool:
        for k, result in enumerate(pool.map(longest, grid, chunksize=4), 1):
            results.append(result)
            if k % 50 == 0 or k == len(grid):
                print(f"  {k}/{len(grid)} sequences, {time.perf_counter() - start:.0f} s", file=sys.stderr)
    results.sort(reverse=True)
    print(f"{len(grid)} sequences (engage, disengage, engage each)")
    print("longest pushed time without motion, ms, and where:")
    for ms, point in results[:8]:
        print(f"  {ms:6.1f}  " + ", ".join(f"{n}={v}" for n, v in zip(NAMES, point, strict=True)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
