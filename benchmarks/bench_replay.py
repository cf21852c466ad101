"""Real-time replay timing for docs/benchmarks.md.

    python benchmarks/bench_replay.py [--seconds 60]

1. Records a long shift sequence (engage, disengage, repeated; vehicle speed and the other shaft's gear
   changing) in batch, written as a python-can log with the lockstep timestamps (1 ms grid).
2. Replays it in real time with `--drive GBX VEH` against a live TCU process: every recorded frame is sent
   through python-can's MessageSync against absolute deadlines from the log timestamps.
Prints the send-time error against the log (median, p99, max over all frames) and the error of the last
frame (drift at the end). Wall-clock figures: they vary with the machine and its load.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import can

from dctsim.dbc import Codec
from dctsim.scenarios.format import Scenario, Step, dump_scenario
from dctsim.scenarios.nodes import build_nodes
from dctsim.scenarios.replay import Selection, read_recording, replay
from dctsim.scenarios.run.batch import run_direct


def long_sequence(seconds: float) -> Scenario:
    steps, t = [], 0.0
    rpm = (3000, 2400)
    k = 0
    while t < seconds - 1.0:
        up = k % 2 == 0
        steps += [
            Step("engage", at_s=t),
            Step("disengage", after_s=0.1),
            Step("none", after_s=0.02, engaged_gear=5 if up else 3, output_rpm=rpm[up], ramp_s=0.3),
        ]
        t += 1.0
        k += 1
    return Scenario(
        name="bench_replay",
        clutch="wet",
        strategy="sleeve-override",
        max_s=seconds,
        settle_s=0.5,
        steps=tuple(steps),
    )


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=60.0)
    args = ap.parse_args()
    codec = Codec()
    sc = long_sequence(args.seconds)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        log = tmp / "rec" / "bus.log"
        log.parent.mkdir()
        (log.parent / "scenario.toml").write_text(dump_scenario(sc))
        t0 = time.perf_counter()
        nodes = build_nodes(sc, codec)
        with can.Logger(str(log)) as writer:

            def sink(t, frame_id, data):
                writer.on_message_received(
                    can.Message(timestamp=t, arbitration_id=frame_id, data=data, is_extended_id=False)
                )

            frames = run_direct(nodes, codec, 1e-3, sc.max_s, sink)
        print(
            f"recorded {frames} frames over {args.seconds:.0f} s simulated (batch, "
            f"{time.perf_counter() - t0:.1f} s)"
        )
        rec = read_recording(log, codec)
        print(
            f"replaying {sum(1 for f in rec.frames if f.sender in ('GBX', 'VEH'))} GBX+VEH frames in real "
            "time "
            f"against a live TCU …",
            flush=True,
        )
        result = replay(
            rec, sc, Selection(drive=("GBX", "VEH")), clock="realtime", codec=codec, out=tmp / "out"
        )
        st = result.send_timing
        print(
            f"send time − log time over {st['frames']} frames: median {st['median_ms']:.3f} ms, "
            f"p99 {st['p99_ms']:.3f} ms, max {st['max_ms']:.3f} ms; last frame (drift at the end) "
            f"{st['drift_end_ms']:+.3f} ms"
        )
        if result.run.errors:
            print("errors:", result.run.errors)
            return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
