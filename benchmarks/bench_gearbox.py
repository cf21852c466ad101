"""How fast the whole gearbox runs in batch against real time, and how late its nodes are in real time,
for docs/benchmarks.md.

    python benchmarks/bench_gearbox.py [--repeat N] [--realtime-repeat N]   # ≈ 2 min

For each drive sequence and clutch: × real time of ``run_drive(…, "batch")`` (gearbox, TCU with the
pre-selection layer, vehicle; encoded frames in the lockstep order), median of N runs after one warm-up;
and, for scale, the single synchroniser's batch engagement (Table 3's wet up-shift, open loop) the same way.
Then in real time (three processes on the local bus): each node's lateness p50 / p99 / max over the
launch (4 s), against the single synchroniser's nodes over a 2.5 s shift sequence (``dctsim run … --clock
realtime``), the two in turn ``--realtime-repeat`` times, and the median of the gearbox nodes' p99.
Wall-clock figures: they vary with the machine and its load.
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from pathlib import Path

from dctsim.scenarios.format import load_scenario
from dctsim.scenarios.nodes.vehicle import SEQUENCES
from dctsim.scenarios.run.batch import run_sequence
from dctsim.scenarios.wirings.drive import run_drive

FILES = Path(__file__).resolve().parents[1] / "scenarios" / "files"
CASE = FILES / "table3" / "wet_up_open_loop_a25.toml"
SEQUENCE = FILES / "sequences" / "city_traffic_dry_excitation.toml"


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
    parser.add_argument("--realtime-repeat", type=int, default=5, help="real-time runs of each configuration")
    args = parser.parse_args()
    scenario = load_scenario(CASE)
    single = rate(lambda: run_sequence(scenario), scenario.max_s, args.repeat)
    print(f"single synchroniser, batch: {single:5.2f}× real time ({scenario.max_s:g} s simulated)")
    for name, sequence in SEQUENCES.items():
        for clutch in ("wet", "dry"):
            x = rate(lambda n=name, c=clutch: run_drive(n, c, "batch"), sequence.duration_s, args.repeat)
            print(f"whole gearbox, {name:15s} {clutch}: {x:5.2f}× real time ({sequence.duration_s:g} s)")
    from dctsim.scenarios.run.runner import run

    # real-time lateness is mostly the host's scheduling: the two configurations run in turn, several times,
    # and the gearbox nodes' p99 is compared by its median
    p99: dict[str, list[float]] = {"whole": [], "single": []}
    for k in range(args.realtime_repeat):
        with tempfile.TemporaryDirectory() as tmp:
            run_drive("launch", "wet", "realtime", Path(tmp) / "whole")
            title = f"whole gearbox, launch, real time (run {k + 1})"
            p99["whole"].append(lateness(title, Path(tmp) / "whole"))
            run(load_scenario(SEQUENCE).with_(clock="realtime"), out=Path(tmp) / "single")
            title = f"single synchroniser, city traffic sequence, real time (run {k + 1})"
            p99["single"].append(lateness(title, Path(tmp) / "single"))
    whole, single = (statistics.median(p99[c]) for c in ("whole", "single"))
    print(
        f"gearbox node's lateness p99, median of {args.realtime_repeat}: whole gearbox {whole:.3f} ms, "
        f"single synchroniser {single:.3f} ms (ratio {whole / single:.2f})"
    )


def lateness(title: str, out: Path) -> float:
    """Print each node's lateness; the gearbox node's p99, ms."""
    print(title)
    for node in ("GBX", "TCU", "VEH"):
        c = json.loads((out / f"{node}.json").read_text())["clock"]
        print(
            f"  {node}: {c['ticks']} ticks, lateness p50 {c['lateness_p50_ms']:.3f} ms, p99 "
            f"{c['lateness_p99_ms']:.3f} ms, max {c['lateness_max_ms']:.3f} ms, {c['overruns']} overruns"
        )
    return float(json.loads((out / "GBX.json").read_text())["clock"]["lateness_p99_ms"])


if __name__ == "__main__":
    main()
