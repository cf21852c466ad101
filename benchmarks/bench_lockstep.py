"""How fast lockstep runs against real time: in process (``dctsim.Rig``) and over the bus (``dctsim run``).

    python benchmarks/bench_lockstep.py [--repeat N]         # ≈ 1 min

Over the bus a run starts processes and a server first; the steady rate is taken from two runs of the same
case that differ only in length (400 and 1400 ms of simulated time): (wall₂ − wall₁) / (sim₂ − sim₁) is the
wall time per simulated second once running, and its inverse the × real time. In process the rig steps a
wet up-shift engagement and then idles, 1.4 s of simulated time. Prints the median of N repeats.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import dctsim
from dctsim.scenarios.format import load_scenario
from dctsim.scenarios.wirings.runner import run

CASE = Path(__file__).resolve().parents[1] / "scenarios" / "files" / "table3" / "wet_up_open_loop_a25.toml"


def in_process(sim_ms: int) -> float:
    """× real time of the in-process rig over ``sim_ms`` of simulated time."""
    with dctsim.Rig(clutch="wet", shift="up", alignment=0.25) as rig:
        start = time.perf_counter()
        rig.send("VEH_ShiftRequest", SyncRequest="Engage", TargetGear=4)
        rig.step(sim_ms)
        wall = time.perf_counter() - start
    return sim_ms * 1e-3 / wall


def over_the_bus(lengths_ms: tuple[int, int]) -> tuple[float, float, float]:
    """(× real time once running, wall s of the short run, wall s of the long run) over the local bus."""
    walls = []
    with tempfile.TemporaryDirectory() as tmp:
        for k, length in enumerate(lengths_ms):
            sc = load_scenario(CASE).with_(max_s=length * 1e-3, name=f"bench{k}", settle_s=length * 1e-3)
            start = time.perf_counter()
            result = run(sc, out=Path(tmp) / f"r{k}")
            walls.append(time.perf_counter() - start)
            if result.errors:
                raise SystemExit(f"bench_lockstep: the run failed: {result.errors[0]}")
    rate = (lengths_ms[1] - lengths_ms[0]) * 1e-3 / (walls[1] - walls[0])
    return rate, walls[0], walls[1]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    inproc = statistics.median(in_process(1400) for _ in range(args.repeat))
    bus = [over_the_bus((400, 1400)) for _ in range(args.repeat)]
    rate = statistics.median(b[0] for b in bus)
    print(f"in process (dctsim.Rig): {inproc:.1f}× real time (1.4 s simulated, median of {args.repeat})")
    print(
        f"lockstep over the local bus (dctsim run): {rate:.2f}× real time once running "
        f"({1 / rate:.2f} ms wall per simulated ms); whole runs of 0.4 / 1.4 s simulated took "
        f"{statistics.median(b[1] for b in bus):.1f} / {statistics.median(b[2] for b in bus):.1f} s "
        f"(median of {args.repeat})"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
