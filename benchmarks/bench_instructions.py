"""Machine instructions per engagement, counted by valgrind's callgrind: a figure that does not move with the
machine's load, for comparing two versions of the code where wall-clock figures are too noisy.

    python benchmarks/bench_instructions.py [--runs N]

Counts the whole process twice under callgrind — once with 1 engagement, once with 1 + N — and prints the
difference divided by N, for the plant alone (a 0.1 s wet up-shift, solenoid held) and for a batch
engagement (plant, TCU, requester, codec and E2E; the same case under the TCU). The numba cache must be warm
(run ``dctsim table3`` once first): a compile inside the count would swamp it. Needs ``valgrind`` on PATH;
exits 1 without it.
"""

from __future__ import annotations

import argparse
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

WORKLOAD = """
import sys
from dctsim.dbc import Codec
from dctsim.ecu import load_calibration
from dctsim.plant import Plant, load_params
from dctsim.scenarios.run.batch import run_engagement

p, cal, codec = load_params(clutch="wet"), load_calibration(), Codec()

def plant_alone():
    plant = Plant(p, "up", 0.25, trace=False)
    plant.command(active=True)
    for k in range(1, 101):
        plant.advance_to(k * 1e-3)

def batch():
    run_engagement(p, "up", 0.25, "open-loop", cal, codec, settle_s=0.0)

work = {"plant": plant_alone, "batch": batch}[sys.argv[1]]
for _ in range(int(sys.argv[2])):
    work()
"""


def count(kind: str, n: int, script: Path, out: Path) -> int:
    """Instructions of one whole process that runs ``n`` of the ``kind`` workload."""
    res = subprocess.run(
        [
            "valgrind",
            "--tool=callgrind",
            f"--callgrind-out-file={out}",
            sys.executable,
            str(script),
            kind,
            str(n),
        ],
        capture_output=True,
        text=True,
        check=True,
    )
    found = re.search(r"Collected\s*:\s*(\d+)", res.stderr)
    if not found:
        raise RuntimeError(f"callgrind printed no count: {res.stderr.strip()[-200:]}")
    return int(found.group(1))


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=4, help="extra engagements in the second count (default 4)")
    args = ap.parse_args()
    if shutil.which("valgrind") is None:
        print("bench_instructions: valgrind is not on PATH", file=sys.stderr)
        return 1
    with tempfile.TemporaryDirectory() as tmp:
        script = Path(tmp) / "workload.py"
        script.write_text(WORKLOAD)
        for kind, what in (
            ("plant", "plant alone, 0.1 s wet up-shift"),
            ("batch", "batch engagement, wet up-shift open loop (plant + TCU + codec + E2E)"),
        ):
            base = count(kind, 1, script, Path(tmp) / "a.out")
            more = count(kind, 1 + args.runs, script, Path(tmp) / "b.out")
            print(
                f"{what}: {(more - base) / args.runs / 1e6:.1f} M instructions per engagement "
                f"(callgrind, {args.runs} runs)",
                flush=True,
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
