"""How fast a lockstep test suite runs against real time, set-up included: ``tests/test_ecu_suite.py`` in the
lockstep wiring (``--dctsim-clock lockstep``), the rigs' processes kept for the session (the default) and
each rig's own (``--dctsim-fresh``), back to back.

    python benchmarks/bench_rig_suite.py [--repeat N] [--tests K]

Each run is a pytest process of its own. Printed per mode: the simulated time of all its rigs (the ticks
they ran), the rigs' own wall time (set-up, steps and close, as the tests spend it), the whole pytest
command's wall time (its start, collection and the rest), and real time over each — the median of N runs.
``--tests K`` repeats the suite's lockstep tests of our TCU K times over (a longer suite of short tests,
``OWN_WIRING`` below) instead of the whole file: the tests in the file that choose a wiring of their own (a
user's ECU that never announces itself, one in real time, no ECU) are left out then.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SUITE = ROOT / "tests" / "test_ecu_suite.py"
#: the suite's tests that take the run's wiring and our TCU (the short tests a lockstep suite is made of)
OWN_WIRING = "not never_announces and not keeps_its_own_time and not no_ecu and not to_the_last_digit"

PLUGIN = textwrap.dedent(
    """
    import json, os, time
    import pytest
    from dctsim.scenarios.rig import rig as rigmod

    totals = {"sim_s": 0.0, "rig_wall_s": 0.0, "rigs": 0}
    init, close = rigmod.Rig.__init__, rigmod.Rig.close

    def timed_init(self, *a, **k):
        self._bench_t0 = time.perf_counter()
        init(self, *a, **k)

    def timed_close(self):
        if not self.closed:
            totals["sim_s"] += (self.tick + 1) * self.period
            totals["rigs"] += 1
            out = close(self)
            totals["rig_wall_s"] += time.perf_counter() - self._bench_t0
            return out
        return close(self)

    rigmod.Rig.__init__, rigmod.Rig.close = timed_init, timed_close

    def pytest_unconfigure(config):
        with open(os.environ["BENCH_OUT"], "w") as f:
            json.dump(totals, f)
    """
)


def one_run(fresh: bool, tests: int, folder: Path) -> dict:
    out = folder / "totals.json"
    (folder / "bench_rig_plugin.py").write_text(PLUGIN, encoding="utf-8")
    args = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-p", "bench_rig_plugin"]
    args += ["--dctsim-clock", "lockstep", *(["--dctsim-fresh"] if fresh else [])]
    if tests:
        args += ["-k", OWN_WIRING, "--keep-duplicates", *[str(SUITE)] * tests]
    else:
        args.append(str(SUITE))
    env = {**os.environ, "BENCH_OUT": str(out), "PYTHONPATH": str(folder)}
    start = time.perf_counter()
    done = subprocess.run(args, cwd=ROOT, env=env, capture_output=True, text=True, timeout=1800)
    wall = time.perf_counter() - start
    if done.returncode != 0:
        raise SystemExit(f"the suite failed:\n{done.stdout[-3000:]}{done.stderr[-2000:]}")
    totals = json.loads(out.read_text())
    return {**totals, "wall_s": wall}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--tests", type=int, default=0, help="the suite's own-wiring tests, this many times over")
    args = ap.parse_args()
    runs: dict[str, list[dict]] = {"kept": [], "fresh": []}
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(args.repeat):
            for mode in ("kept", "fresh"):  # back to back: a noisy host moves both alike
                runs[mode].append(one_run(mode == "fresh", args.tests, Path(tmp)))
                took = runs[mode][-1]["wall_s"]
                print(f"  run {k + 1}/{args.repeat} {mode}: {took:.1f} s", file=sys.stderr)
    what = f"{args.tests} × the own-wiring tests" if args.tests else "the whole file"
    print(f"tests/test_ecu_suite.py, lockstep wiring, {what}; median of {args.repeat}")
    head = ("mode", "rigs", "sim s", "rigs wall s", "pytest wall s", "×RT rigs", "×RT pytest")
    print("{:6} {:>4} {:>7} {:>11} {:>13} {:>8} {:>10}".format(*head))
    for mode, rs in runs.items():
        sim = statistics.median(r["sim_s"] for r in rs)
        rig_wall = statistics.median(r["rig_wall_s"] for r in rs)
        wall = statistics.median(r["wall_s"] for r in rs)
        rigs = rs[0]["rigs"]
        row = (mode, rigs, sim, rig_wall, wall, sim / rig_wall, sim / wall)
        print("{:6} {:4d} {:7.2f} {:11.2f} {:13.2f} {:8.2f} {:10.2f}".format(*row))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
