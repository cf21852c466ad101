"""Plant known one-line bugs, one at a time, in a copy of the checkout and say which test catches each.

    python tests/mutation/planted.py [--out DIR] [--only NAME ...]

Each entry of ``PLANTED`` is a bug a reviewer once planted that the suite then let through: the file, the
text replaced, its replacement and the tests that should now fail. The script copies the checkout (as
``run.py`` does), applies one bug, runs those tests and lists every test that fails, or says ``SURVIVED``;
exit 1 if any survives. A regression guard for the guards themselves.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from run import ROOT, copy_checkout, import_tree

#: name → (file, text, replacement, tests that state the requirement)
PLANTED = {
    "cone torque without n_c": (
        "plant/physics/cone.py",
        "return cone_count * friction * axial_force",
        "return friction * axial_force",
        ["tests/test_physics.py", "tests/test_plant_blocks.py"],
    ),
    "counter jump of 3 accepted": (
        "ecu/calibration.toml",
        "max_delta_counter = 2",
        "max_delta_counter = 3",
        ["tests/test_requirements.py"],
    ),
    "input timeout after 2 cycles": (
        "ecu/calibration.toml",
        "input_timeout_cycles = 5",
        "input_timeout_cycles = 2",
        ["tests/test_requirements.py", "tests/test_faults.py"],
    ),
    "engagement timeout 400 ms": (
        "ecu/calibration.toml",
        "engagement_timeout_ms = 500",
        "engagement_timeout_ms = 400",
        ["tests/test_requirements.py", "tests/test_ecu.py"],
    ),
    "replay forgets missing frames": (
        "scenarios/replay/compare.py",
        "            result.missing[name] = result.missing.get(name, 0) + 1\n"
        "            result.first_missing_s.setdefault(name, recorded[0])\n",
        "            pass\n",
        ["tests/test_replay.py"],
    ),
    "sweep p95 is the median": (
        "scenarios/studies/sweep/stats.py",
        '"p95_ms": _stat(lambda d: np.percentile(d, 95), durations)',
        '"p95_ms": _stat(lambda d: np.percentile(d, 50), durations)',
        ["tests/test_sweep.py"],
    ),
    "runner never misses a frame": (
        "scenarios/run/outputs.py",
        'fig["frames_missing"] = max(0, sent - mine)',
        'fig["frames_missing"] = 0',
        ["tests/test_multiprocess.py::test_frames_a_node_sent_that_the_log_lacks_are_counted_per_node"],
    ),
}


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", type=Path, default=ROOT / "build" / "planted")
    ap.add_argument("--only", nargs="+", choices=sorted(PLANTED), metavar="NAME")
    args = ap.parse_args()
    src = import_tree(copy_checkout(args.out))
    env = {k: v for k, v in os.environ.items() if k != "DCTSIM_DBC"}
    env["PYTHONPATH"] = str(src)
    survived = 0
    for name in args.only or PLANTED:
        path, old, new, tests = PLANTED[name]
        target = src / path
        original = target.read_text()
        if original.count(old) != 1:
            print(
                f"{name}: the text to replace is not in {path} exactly once: update PLANTED", file=sys.stderr
            )
            return 2
        target.write_text(original.replace(old, new))
        try:
            proc = subprocess.run(
                [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", *tests],
                cwd=src,
                env=env,
                capture_output=True,
                text=True,
            )
        finally:
            target.write_text(original)
        failed = [ln.split()[1] for ln in proc.stdout.splitlines() if ln.startswith("FAILED ")]
        if proc.returncode == 0:
            survived += 1
            print(f"{name}: SURVIVED ({' '.join(tests)})", flush=True)
        else:
            print(f"{name}: killed by {len(failed)} test(s)" if failed else f"{name}: exit {proc.returncode}")
            for test in failed:
                print(f"    {test}", flush=True)
    return 1 if survived else 0


if __name__ == "__main__":
    sys.exit(main())
