"""How fast the whole gearbox runs in batch against real time, and how late its nodes are in real time,
for docs/benchmarks.md.

    python benchmarks/bench_gearbox.py [--repeat N] [--realtime-repeat N]   # ≈ 2 min

For each shipped drive and clutch: × real time of its batch run (gearbox, TCU with the pre-selection layer,
vehicle; encoded frames in the lockstep order; ``dctsim run --clock batch``), median of N runs after one
warm-up;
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
from dctsim.scenarios.results.summaries import lateness_text
from dctsim.scenarios.run import Runner, batch
from dctsim.scenarios.run.batch import run_sequence

FILES = Path(__file__).resolve().parents[1] / "scenarios" / "files"
DRIVES = {p.stem: load_scenario(p) for p in sorted((FILES / "drive").glob("*.toml"))}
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
    for name, drive in DRIVES.items():
        for clutch in ("wet", "dry"):
            sc = drive.with_(clutch=clutch)
            x = rate(lambda s=sc: batch.run(s), sc.max_s, args.repeat)
            print(f"whole gearbox, {name:15s} {clutch}: {x:5.2f}× real time ({sc.max_s:g} s)")

    # real-time lateness is mostly the host's scheduling: the two configurations run in turn, several times,
    # and the gearbox nodes' p99 is compared by its median
    p99: dict[str, list[float]] = {"whole": [], "single": []}
    for k in range(args.realtime_repeat):
        with tempfile.TemporaryDirectory() as tmp:
            launch = DRIVES["launch"].with_(clutch="wet", timing="sil")
            Runner(launch, clock="realtime", out=Path(tmp) / "whole").run()
            title = f"whole gearbox, launch, real time (run {k + 1})"
            p99["whole"].append(lateness(title, Path(tmp) / "whole"))
            Runner(load_scenario(SEQUENCE), clock="realtime", out=Path(tmp) / "single").run()
            title = f"single synchroniser, city traffic sequence, real time (run {k + 1})"
            p99["single"].append(lateness(title, Path(tmp) / "single"))
    if not args.realtime_repeat:
        return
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
        print(f"  {node}: {c['ticks']} ticks, lateness {lateness_text(c)}, {c['overruns']} overruns")
    return float(json.loads((out / "GBX.json").read_text())["clock"]["lateness_p99_ms"])


if __name__ == "__main__":
    main()
