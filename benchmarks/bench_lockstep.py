"""How fast lockstep runs against real time: in process (``dctsim.Rig``), the rig in lockstep over the local
bus (``Rig(clock="lockstep")``), and ``dctsim run``; and the floor the transport itself sets.

    python benchmarks/bench_lockstep.py [--repeat N]         # ≈ 2 min

- in process: the rig steps a wet up-shift engagement and then idles, 1.4 s of simulated time;
- the rig over the bus: the same, timed from the first tick (the TCU's process already up; the rig is the
  bus, the lockstep hub, and the gearbox);
- ``dctsim run``: a run starts processes and a server first, so the steady rate is taken from two runs of the
  same case that differ only in length (400 and 1400 ms of simulated time): (wall₂ − wall₁) / (sim₂ − sim₁);
  with and without the plant's trace (written by the gearbox as it goes, ≈ 6 µs a row, 20 rows a tick);
- the transport floor: a tick's three hops (time master → A → B → time master, no work at all) through the
  local bus server (each node a client of the server in a process of its own) and through the lockstep hub
  (the time master is the bus): the most lockstep over each can give.
Prints the median of N repeats.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import can

import dctsim
from dctsim.scenarios.format import load_scenario
from dctsim.scenarios.run import runner as runner_module
from dctsim.scenarios.run.runner import run
from dctsim.scenarios.run.supervisor import LocalBusServer
from dctsim.scenarios.transport.bus import open_bus

CASE = Path(__file__).resolve().parents[1] / "scenarios" / "files" / "table3" / "wet_up_open_loop_a25.toml"


def rig_rate(sim_ms: int, clock: str) -> float:
    """× real time of ``dctsim.Rig`` over ``sim_ms`` of simulated time (an engagement, then idle)."""
    with dctsim.Rig(clutch="wet", shift="up", alignment=0.25, clock=clock) as rig:
        start = time.perf_counter()
        rig.send("VEH_ShiftRequest", SyncRequest="Engage", TargetGear=4)
        rig.step(sim_ms)
        wall = time.perf_counter() - start
    return sim_ms * 1e-3 / wall


def over_the_bus(lengths_ms: tuple[int, int], trace: bool) -> float:
    """× real time of ``dctsim run`` once running (two lengths, start-up cancelled out)."""
    walls = []
    saved = runner_module.TRACE_MAX_S
    runner_module.TRACE_MAX_S = saved if trace else 0.0
    try:
        with tempfile.TemporaryDirectory() as tmp:
            for k, length in enumerate(lengths_ms):
                sc = load_scenario(CASE).with_(max_s=length * 1e-3, name=f"bench{k}", settle_s=length * 1e-3)
                start = time.perf_counter()
                result = run(sc, out=Path(tmp) / f"r{k}")
                walls.append(time.perf_counter() - start)
                if result.errors:
                    raise SystemExit(f"bench_lockstep: the run failed: {result.errors[0]}")
    finally:
        runner_module.TRACE_MAX_S = saved
    return (lengths_ms[1] - lengths_ms[0]) * 1e-3 / (walls[1] - walls[0])


ECHO = r"""
import sys, can
from dctsim.scenarios.transport.bus import open_bus
bus = open_bus(sys.argv[1]); take, give = int(sys.argv[2]), int(sys.argv[3])
bus.set_filters([{"can_id": take, "can_mask": 0x7FF, "extended": False}])
print("up", flush=True)
while (msg := bus.recv(5)) is not None:
    bus.send_batch([can.Message(arbitration_id=give, data=msg.data, is_extended_id=False),
                    can.Message(arbitration_id=give + 0x100, data=b"a", is_extended_id=False)])
"""


def transport_floor(hub: bool, ticks: int = 3000) -> float:
    """µs per tick of a chain master → A → B → master, no work in A or B: through the local bus server, or
    (``hub``) through a lockstep hub in this process."""
    tmp = tempfile.TemporaryDirectory()
    server = None
    if hub:
        from dctsim.scenarios.transport.hub import Hub

        master: can.BusABC = Hub(Path(tmp.name) / "bus.sock")
        spec = master.spec  # type: ignore[attr-defined]
    else:
        server = LocalBusServer()
        spec = server.url
        master = open_bus(spec)
    nodes = [
        subprocess.Popen(
            [sys.executable, "-c", ECHO, spec, str(i), str(o)], stdout=subprocess.PIPE, text=True
        )
        for i, o in ((0x10, 0x20), (0x20, 0x30))
    ]
    try:
        for node in nodes:
            assert node.stdout is not None and node.stdout.readline().strip() == "up"
        master.set_filters([{"can_id": 0x30, "can_mask": 0x7FF, "extended": False}])
        end = time.monotonic() + 0.3
        while time.monotonic() < end:  # the hub accepts its clients as it receives
            master.recv(0.05)
        start = time.perf_counter()
        for k in range(ticks):
            master.send(can.Message(arbitration_id=0x10, data=k.to_bytes(4, "little"), is_extended_id=False))
            while (msg := master.recv(5)) is not None and msg.arbitration_id != 0x30:
                pass
        return (time.perf_counter() - start) / ticks * 1e6
    finally:
        for node in nodes:
            node.kill()
            node.wait()
            if node.stdout is not None:
                node.stdout.close()
        master.shutdown()
        if server is not None:
            server.stop()
        tmp.cleanup()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    n = args.repeat
    rig_rate(50, "inprocess")  # the compiled plant loaded once
    inproc = statistics.median(rig_rate(1400, "inprocess") for _ in range(n))
    print(f"in process (dctsim.Rig): {inproc:.2f}× real time (1.4 s simulated, median of {n})")
    bus_rig = statistics.median(rig_rate(1400, "lockstep") for _ in range(n))
    print(
        f"dctsim.Rig(clock='lockstep') over the local bus: {bus_rig:.2f}× real time "
        f"({1 / bus_rig:.2f} ms wall per simulated ms; median of {n})"
    )
    for trace in (True, False):
        rate = statistics.median(over_the_bus((400, 1400), trace) for _ in range(n))
        print(
            f"dctsim run, lockstep over the local bus, {'with' if trace else 'without'} the plant's trace: "
            f"{rate:.2f}× real time once running ({1 / rate:.2f} ms wall per simulated ms; median of {n})"
        )
    for hub in (False, True):
        floor = statistics.median(transport_floor(hub) for _ in range(n))
        where = "the lockstep hub (the time master is the bus)" if hub else "the local bus server"
        print(
            f"transport floor through {where}: {floor:.0f} µs per tick (three hops, no work) = at most "
            f"{1e3 / floor:.1f}× real time (median of {n})"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
