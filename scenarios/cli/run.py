"""``dctsim run``: a scenario with bus, plant, ECU and requester as separate processes."""

from __future__ import annotations

import argparse
import json
import signal
import sys
from pathlib import Path
from types import FrameType
from typing import Any

from dctsim.dbc import Codec
from dctsim.ground.errors import UsageError
from dctsim.scenarios.format.scenario import load_scenario
from dctsim.scenarios.wirings.buslog import check_log_format

#: log formats by suffix (python-can's writers; ``.gz`` compressed text formats too)
LOG_SUFFIXES = {".asc", ".blf", ".csv", ".db", ".log", ".mf4", ".trc", ".txt"}


def add(sub: Any) -> None:
    r = sub.add_parser("run", help="a scenario with bus, plant, ECU and requester as separate processes")
    r.add_argument("scenario", metavar="SCENARIO.toml")
    r.add_argument("--clock", choices=("lockstep", "realtime"), default=None, help="default: the scenario's")
    r.add_argument(
        "--timing",
        choices=("production", "sil"),
        default=None,
        help="the TCU's and gearbox's timeouts: production, or sil (tolerant, for real time on a desktop "
        "OS; docs/calibration.md); default: the scenario's",
    )
    r.add_argument("--bus", metavar="BUS", default=None, help="local (default: start one) or an existing bus")
    r.add_argument(
        "--log",
        metavar="FILE",
        help="bus log; format by suffix (.blf .asc .log .csv .trc …); default OUT/bus.log",
    )
    r.add_argument("--out", metavar="DIR", help="summaries, trace, log (default dctsim-out/NAME)")
    r.add_argument("--json", action="store_true")
    r.add_argument("--quiet", action="store_true")
    r.set_defaults(func=run)


def check_log_suffix(log: str | None, option: str = "--log") -> None:
    if log:
        suffix = "".join(Path(log).suffixes[-2:]).lower()
        if not any(suffix.endswith((k, k + ".gz")) for k in LOG_SUFFIXES):
            raise UsageError(
                f"{option} {log}: unknown log format (use .blf, .asc, .log, .csv, .trc, .db, .mf4)"
            )
        check_log_format(log, option)


def run(args: argparse.Namespace) -> int:
    from dctsim.scenarios.nodes.assembly import build_nodes
    from dctsim.scenarios.reports.text import format_run
    from dctsim.scenarios.wirings.runner import Runner

    sc = load_scenario(args.scenario)
    if args.timing:
        sc = sc.with_(timing=args.timing)
    build_nodes(sc, Codec())  # parameters and calibration checked here, before any process starts
    check_log_suffix(args.log)
    progress = (lambda text: print(f"[run] {text}", file=sys.stderr, flush=True)) if not args.quiet else None
    runner = Runner(sc, clock=args.clock, bus=args.bus, log=args.log, out=args.out, progress=progress)

    def interrupt(signum: int, _frame: FrameType | None) -> None:
        runner.interrupt(signal.Signals(signum).name)

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, interrupt)
    result = runner.run()
    if args.json:
        print(json.dumps(result.to_json(), indent=2))
    else:
        print(format_run(result))
        for err in result.errors:
            print(f"dctsim run: error: {err}", file=sys.stderr)
    return 0 if result.ok else 1
