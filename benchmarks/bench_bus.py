"""Bus and real-time figures for docs/benchmarks.md.

    python benchmarks/bench_bus.py [--quick]

Prints:
1. the local bus round trip (client → server → client → server → client), median / p99, over 2000 trips,
   and the same through python-can-remote's own server for comparison;
2. frames/s the local bus carries from one sender to one receiver without loss (paced rates, then flat out);
3. a 10 s real-time multi-process run (plant, TCU, requester): each node's lateness p50/p99/max, overruns;
4. the same Table 3 case in real time N times against lockstep: duration differences.
Wall-clock figures: they vary with the machine and its load; docs/benchmarks.md records one run.
"""

from __future__ import annotations

import argparse
import contextlib
import statistics
import sys
import tempfile
import time
from pathlib import Path

import can
import numpy as np

from dctsim.scenarios.format import Step, load_scenario, shipped_scenarios
from dctsim.scenarios.results.summaries import lateness_text
from dctsim.scenarios.run import LocalBusServer, run
from dctsim.scenarios.transport.bus import open_bus


def round_trip(url: str, n: int = 2000) -> tuple[float, float]:
    a, b = open_bus(url), open_bus(url)
    ping = can.Message(arbitration_id=0x10, data=b"\x01", is_extended_id=False)
    pong = can.Message(arbitration_id=0x11, data=b"\x02", is_extended_id=False)
    times = []
    try:
        for _ in range(n):
            t0 = time.perf_counter()
            a.send(ping)
            b.recv(2)
            b.send(pong)
            a.recv(2)
            times.append(time.perf_counter() - t0)
    finally:
        a.shutdown()
        b.shutdown()
    times = np.asarray(times) * 1e6
    return float(np.median(times)), float(np.percentile(times, 99))


def upstream_round_trip() -> tuple[float, float]:
    """The round trip through python-can-remote's own server (``python -m can_remote``) on 127.0.0.1."""
    import socket
    import subprocess

    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    server = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "can_remote",
            "--interface=virtual",
            "--channel=bench",
            "--host",
            "127.0.0.1",
            "--port",
            str(port),
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        for _ in range(100):  # until it listens
            with socket.socket() as s, contextlib.suppress(OSError):
                s.connect(("127.0.0.1", port))
                break
            time.sleep(0.05)
        return round_trip(f"ws://127.0.0.1:{port}/")
    finally:
        server.terminate()
        server.wait(10)


def throughput(url: str, rate: float | None, n: int) -> tuple[float, int, int]:
    """Send n frames at ``rate`` frames/s (None: as fast as possible); returns (rate at which they *arrived*,
    sent, received). Arrival rate = received frames / (last arrival − send start)."""
    tx, rx = open_bus(url), open_bus(url)
    msg = can.Message(arbitration_id=0x123, data=bytes(8), is_extended_id=False)
    received = 0
    last = 0.0
    try:
        import threading

        done = threading.Event()

        def reader():
            nonlocal received, last
            idle = 0
            while idle < 20:
                if rx.recv(0.05) is None:
                    idle += 1 if done.is_set() else 0
                else:
                    received += 1
                    last = time.perf_counter()

        th = threading.Thread(target=reader)
        th.start()
        t0 = time.perf_counter()
        for i in range(n):
            if rate:
                deadline = t0 + i / rate
                while time.perf_counter() < deadline:
                    pass
            tx.send(msg)
        done.set()
        th.join(60)
        elapsed = last - t0
    finally:
        tx.shutdown()
        rx.shutdown()
    return received / elapsed, n, received


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="shorter runs (3 s real time, 3 repeats)")
    args = ap.parse_args(argv)
    seconds = 3.0 if args.quick else 10.0
    repeats = 3 if args.quick else 10

    server = LocalBusServer()
    try:
        med, p99 = round_trip(server.url)
        print(
            f"local bus round trip (client A → B → A, each hop through the server): median {med:.0f} µs, "
            f"p99 {p99:.0f} µs"
        )
        upstream = upstream_round_trip()
        print(
            f"  the same through python-can-remote 0.3's own server (threads around a virtual channel): "
            f"median {upstream[0]:.0f} µs, p99 {upstream[1]:.0f} µs"
        )
        for rate in (2000, 5000, 10000, 20000, None):
            n = 20000 if rate is None else int(rate * 2)
            achieved, sent, got = throughput(server.url, rate, n)
            label = "flat out" if rate is None else f"{rate:>6d}/s"
            print(f"throughput {label}: {achieved:8.0f} frames/s arrived, {sent - got} of {sent} lost")
    finally:
        server.stop()

    base = load_scenario(next(p for p in shipped_scenarios("table3") if p.stem == "wet_up_open_loop_a25"))
    with tempfile.TemporaryDirectory() as tmp:
        long = base.with_(
            name="soak_rt",
            clock="realtime",
            max_s=seconds + 1.0,
            steps=(Step("engage"), Step("none", at_s=seconds)),
        )
        result = run(long, out=Path(tmp) / "long")
        verdict = 0 if result.ok else 1  # the benchmark fails with its real-time run
        print(f"\n{seconds:.0f} s real-time run (ok={result.ok}, {result.frames_logged} frames logged):")
        print(f"  {result.verdict}")
        for name, fig in result.nodes.items():
            print(
                f"  {name}: {fig['ticks']} ticks, lateness {lateness_text(fig)}, overruns {fig['overruns']}"
            )
        lock = run(base, out=Path(tmp) / "lock").engagements[0].duration_ms
        rt = []
        for i in range(repeats):
            r = run(base.with_(clock="realtime"), out=Path(tmp) / f"rt{i}")
            rt.append(r.engagements[0].duration_ms if r.ok else None)
        deltas = [d - lock for d in rt if d is not None]
        print(
            f"\n{base.name}: lockstep {lock:.2f} ms; real time over {repeats} runs: "
            f"{', '.join('—' if d is None else f'{d:.2f}' for d in rt)} ms"
        )
        if deltas:
            print(
                f"  real time − lockstep: median {statistics.median(deltas):+.2f} ms, "
                f"max |Δ| {max(abs(d) for d in deltas):.2f} ms, failed runs {rt.count(None)}"
            )
    return verdict


if __name__ == "__main__":
    sys.exit(main())
