"""``dctsim drive``: a drive sequence of the whole gearbox — gearbox, TCU with its pre-selection layer and
the vehicle — in batch or in lockstep over the local bus; the shifts, each rail's engagements, the faults,
and a plot of rail travel, shaft speeds, gears and solenoids.

``dctsim drive-node`` runs one of its nodes on a bus (the lockstep run starts three).
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from dctsim.scenarios.nodes.drive import SEQUENCES

PHASES = ("cone_contact", "synchronised", "unblocked", "hub_contact", "interlocked", "engaged")


def add(sub: Any) -> None:
    d = sub.add_parser("drive", help="a drive sequence of the whole gearbox (four rails, pre-selection)")
    d.add_argument(
        "sequence",
        metavar="SEQUENCE",
        help=f"a drive sequence: {', '.join(sorted(SEQUENCES))}, or a drive-sequence file (.toml)",
    )
    d.add_argument("--clutch", choices=("wet", "dry"), default="wet")
    d.add_argument(
        "--clock",
        choices=("batch", "lockstep", "realtime"),
        default="batch",
        help="batch (one process), lockstep or realtime (three processes on the local bus)",
    )
    d.add_argument("--out", metavar="DIR", help="write bus.log and the nodes' summaries here")
    d.add_argument("--plot", metavar="FILE.png", help="plot rail travel, shaft speeds, gears, solenoids")
    d.add_argument(
        "--strategy",
        action="append",
        metavar="RAIL=NAME",
        help="a rail's synchroniser strategy, e.g. 2/4=sleeve-override (repeatable; default open-loop)",
    )
    d.set_defaults(func=run)
    n = sub.add_parser("drive-node", help="one node of a drive sequence on a bus (lockstep)")
    n.add_argument("role", choices=("gbx", "tcu", "veh"))
    n.add_argument("--sequence", required=True, metavar="NAME|FILE.toml")
    n.add_argument("--clutch", choices=("wet", "dry"), default="wet")
    n.add_argument("--bus", required=True, metavar="BUS")
    n.add_argument("--summary", metavar="FILE.json")
    n.add_argument("--clock", choices=("lockstep", "realtime"), default="lockstep")
    n.add_argument("--strategy", action="append", metavar="RAIL=NAME")
    n.set_defaults(func=run_node)


def run(args: argparse.Namespace) -> int:
    import tempfile

    from dctsim.scenarios.reports.drive_plot import plot_drive
    from dctsim.scenarios.wirings.drive import run_drive, strategies_of

    if args.plot and not args.plot.lower().endswith(".png"):
        from dctsim.ground.errors import UserError

        raise UserError(f"--plot {args.plot}: a .png file")
    with tempfile.TemporaryDirectory(prefix="dctsim-drive-") as tmp:
        out = Path(args.out) if args.out else (Path(tmp) if args.clock != "batch" or args.plot else None)
        result = run_drive(args.sequence, args.clutch, args.clock, out, strategies_of(args.strategy))
        print(f"{result.sequence} ({result.clutch} clutch, {result.clock}):")
        shifts = ", ".join(f"{s['gear']} at {s['t'] * 1e3:.0f} ms" for s in result.shifts)
        print(f"  shifts: {shifts or 'none'}")
        episodes = result.summaries["GBX"]["rails"]
        for rail, engagements in result.engagements.items():
            if engagements:
                done = ", ".join(
                    f"{e['requested_s'] * 1e3:.0f} ms → {e.get('state', 'open')}"
                    + (f" in {e['engagement_time_s'] * 1e3:.1f} ms" if e.get("engagement_time_s") else "")
                    for e in engagements
                )
                print(f"  rail {rail}: {done}")
            for gear, runs in episodes[rail]["episodes"].items():
                for run in runs:
                    if run.get("engaged") is not None:
                        times = ", ".join(f"{p.replace('_', ' ')} {run[p] * 1e3:.1f}" for p in PHASES)
                        print(f"    gear {gear}: {times} ms")
        faults = ", ".join(f"{f['fault']} ({f['where']}) at {f['t'] * 1e3:.0f} ms" for f in result.faults)
        print(f"  faults: {faults or 'none'}")
        if args.plot and result.log_path is not None:
            print(f"  plot: {plot_drive(result.log_path, Path(args.plot), result)}")
        if args.out:
            print(f"  log and summaries: {args.out}")
    return 0


def run_node(args: argparse.Namespace) -> int:
    from dctsim.dbc import Codec
    from dctsim.scenarios.wirings.drive import build, sequence_named, strategies_of
    from dctsim.scenarios.wirings.process import serve

    codec = Codec()
    realtime = args.clock == "realtime"
    sequence = sequence_named(args.sequence)
    strategies = strategies_of(args.strategy)
    node = build(args.role.upper(), sequence, args.clutch, codec, realtime, strategies)
    return serve(
        node,
        codec,
        bus_spec=args.bus,
        clock=args.clock,
        wait_start=realtime,
        period_s=1e-3,
        summary_path=args.summary,
        end_when_done=realtime and node.name == "VEH",
    )
