"""Soak: a real-time multi-shift run with faults injected at random (seeded), for docs/benchmarks.md.

    python benchmarks/bench_soak.py [--minutes 5] [--seed 1]

Engage / disengage cycles of 4th with the vehicle side changing (3rd ↔ 5th on the other shaft, output
speed ramps), for --minutes of real time, with a fault every ≈ 2 s on average: drop, delay, corrupt, frozen
or skipped alive counter, stuck or out-of-range signal, on the sleeve position, the solenoid command, the
pressures or the shift request (5–60 ms each). Checks and prints:
- no hang: the run ends with the sequence complete, every request has an outcome;
- every engagement engaged, or failed *and reported* (the TCU's record carries a fault code);
- no frame missing from the log: frames each node sent (its own count) = frames of that node logged;
- node lateness (p50 / p99 / max) and overruns; faults injected and faults the TCU and the gearbox detected.
"""

from __future__ import annotations

import argparse
import json
import random
import sys
import time
from collections import Counter
from pathlib import Path

from dctsim.scenarios.format import Fault, Scenario, Step
from dctsim.scenarios.results.summaries import lateness_text
from dctsim.scenarios.run import Runner

TARGETS = {  # message → fault kinds that make sense for it (unprotected frames are not corrupted)
    "GBX_SleevePosition": (
        "drop",
        "delay",
        "corrupt",
        "freeze_counter",
        "skip_counter",
        "stuck",
        "out_of_range",
    ),
    "TCU_SyncCmd": ("drop", "delay", "corrupt", "freeze_counter", "skip_counter"),
    "GBX_Pressures": ("drop", "stuck", "out_of_range"),
    "VEH_ShiftRequest": ("drop", "delay"),
}
SIGNALS = {"GBX_SleevePosition": ("SleevePosition", 25.0), "GBX_Pressures": ("Cylinder1Pressure", 150.0)}


def build(minutes: float, seed: int) -> Scenario:
    rng = random.Random(seed)
    seconds = minutes * 60.0
    steps, t, k = [], 0.3, 0
    while t < seconds - 2.0:
        up = k % 2 == 0
        steps += [
            Step("engage", at_s=t),
            Step("disengage", after_s=0.1),
            Step(
                "none",
                after_s=0.02,
                engaged_gear=5 if up else 3,
                output_rpm=2400.0 if up else 3000.0,
                ramp_s=0.2,
            ),
        ]
        t += 1.0
        k += 1
    faults, f = [], 1.0
    while f < seconds - 3.0:
        message = rng.choice(sorted(TARGETS))
        kind = rng.choice(TARGETS[message])
        length = rng.uniform(0.005, 0.06)
        signal, value = (
            SIGNALS.get(message, (None, None)) if kind in ("stuck", "out_of_range") else (None, None)
        )
        faults.append(
            Fault(
                kind,
                message,
                None,
                round(f, 3),
                round(f + length, 3),
                delay_s=0.008 if kind == "delay" else 0.0,
                byte=1 if message == "TCU_SyncCmd" else 2,
                signal=signal,
                value=value if kind == "out_of_range" else None,
            )
        )
        f += rng.expovariate(0.5)
    return Scenario(
        name="soak",
        clutch="wet",
        strategy="open-loop",
        clock="realtime",
        max_s=seconds + 30.0,
        settle_s=0.05,
        steps=tuple(steps),
        faults=tuple(faults),
    )


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--minutes", type=float, default=5.0)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--out", default=None, help="the run's folder (default ./bench-soak/seed-N)")
    ap.add_argument("--timing", choices=("production", "sil"), default="production")
    args = ap.parse_args()
    sc = build(args.minutes, args.seed).with_(timing=args.timing)
    out = Path(args.out) if args.out else Path("bench-soak") / f"seed-{args.seed}"
    engages = sum(1 for s in sc.steps if s.request == "engage")
    print(
        f"soak: {args.minutes:g} min real time, {engages} engagements, {len(sc.faults)} faults "
        f"({dict(Counter(f.kind for f in sc.faults))}), seed {args.seed}, out {out}",
        flush=True,
    )
    t0 = time.monotonic()
    result = Runner(sc, clock="realtime", out=out, node_timeout_s=60.0).run()
    wall = time.monotonic() - t0
    problems = list(result.errors)
    tcu = json.loads((out / "TCU.json").read_text())
    gbx = json.loads((out / "GBX.json").read_text())
    records = [r for r in tcu["requests"] if r["request"] == "engage"]
    outcomes = [r.get("outcome") for r in result.requests]
    if any(o is None or o == "timeout" for o in outcomes):
        problems.append(f"unserved requests: {sum(1 for o in outcomes if o in (None, 'timeout'))}")
    engaged = sum(1 for r in records if r.get("state") == "Engaged")
    reported = sum(
        1 for r in records if r.get("state") in ("Failed", "SafeState") and r.get("fault") != "None"
    )
    silent = len(records) - engaged - reported
    if silent:
        problems.append(f"{silent} engagements neither engaged nor failed-and-reported")
    if len(records) != engages:
        problems.append(f"{engages} engage requests, {len(records)} TCU engage records")
    print(
        f"wall {wall:.0f} s; engagements: {len(records)} = {engaged} engaged + {reported} failed and "
        "reported "
        f"+ {silent} other"
    )
    detected = Counter(e["fault"] for e in tcu["fault_log"])
    print(
        f"TCU detected: {dict(detected)}; gearbox vents: {len(gbx['vents'])} "
        f"({dict(Counter(v['reason'] for v in gbx['vents']))})"
    )
    for name, fig in result.nodes.items():
        sent = sum(fig.get("frames_sent", {}).values())
        print(
            f"node {name}: {fig['ticks']} ticks, lateness {lateness_text(fig)}, {fig['overruns']} overruns; "
            f"frames sent {sent}, logged {fig['frames_logged']}, missing {fig['frames_missing']}"
        )
        if fig["frames_missing"]:
            problems.append(f"{name}: {fig['frames_missing']} frames missing from the log")
    for note in result.notes:
        print(f"note: {note}")
    if result.notes:  # a fault the rig's lateness caused is a soak that did not test the ECU
        problems.append(f"{len(result.notes)} TCU faults came with the rig falling behind real time")
    print(f"log {result.log}: {result.frames_logged} frames")
    print("OK" if not problems else "PROBLEMS: " + "; ".join(problems))
    return 0 if not problems else 1


if __name__ == "__main__":
    sys.exit(main())
