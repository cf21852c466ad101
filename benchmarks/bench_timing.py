"""Real-time runs of the rig scenario under each timing profile: how many pass on this machine.

    python benchmarks/bench_timing.py [--runs 20] [--timing production sil] [--out DIR]

Runs ``scenarios/files/realistic/rig_wet_up_realtime.toml`` in real time ``--runs`` times back to back per
profile and prints, per profile, the runs that passed, the faults of those that did not, and how many of
those faults the runner blamed on the rig's own lateness. Exits 1 if a run under the SIL profile failed
(the profile's promise: it passes on a desktop OS). Wall-clock figures: they vary with the machine's load.
"""

from __future__ import annotations

import argparse
import sys
from collections import Counter
from pathlib import Path

from dctsim.scenarios.format import load_scenario
from dctsim.scenarios.run import run

ROOT = Path(__file__).resolve().parents[1]
RIG = ROOT / "scenarios" / "files" / "realistic" / "rig_wet_up_realtime.toml"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=20)
    ap.add_argument("--timing", nargs="+", default=["production", "sil"], choices=("production", "sil"))
    ap.add_argument(
        "--out", type=Path, default=Path("bench-timing"), help="run folders (default ./bench-timing)"
    )
    args = ap.parse_args(argv)
    base = load_scenario(RIG)
    verdict = 0
    for timing in args.timing:
        passed, faults, blamed = 0, Counter(), 0
        for k in range(args.runs):
            result = run(base.with_(timing=timing), out=args.out / f"{timing}-{k}")
            passed += result.ok
            if not result.ok:
                faults.update(e.fault_code for e in result.engagements)
                blamed += bool(result.notes)
            print(f"  {timing} run {k + 1}: {result.verdict}", flush=True)
        print(
            f"{timing}: {passed} of {args.runs} real-time runs passed"
            + (f"; failed with {dict(faults)}, {blamed} blamed on the rig's lateness" if faults else ""),
            flush=True,
        )
        if timing == "sil" and passed < args.runs:
            verdict = 1
    return verdict


if __name__ == "__main__":
    sys.exit(main())
