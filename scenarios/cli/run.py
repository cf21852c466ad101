"""``dctsim run``: a scenario of either configuration — the single synchroniser or the whole gearbox — in
batch (one process), or with bus, plant, ECU and vehicle as separate processes in lockstep or real time."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from dctsim.dbc import Codec
from dctsim.ground.errors import UsageError
from dctsim.scenarios.format.scenario import Scenario, load_scenario
from dctsim.scenarios.results.run import RunResult
from dctsim.scenarios.run.buslog import check_log_format

#: log formats by suffix (python-can's writers; ``.gz`` compressed text formats too)
LOG_SUFFIXES = {".asc", ".blf", ".csv", ".db", ".log", ".mf4", ".trc", ".txt"}
CLOCKS = ("batch", "lockstep", "realtime")


def add(sub: Any) -> None:
    r = sub.add_parser(
        "run",
        help="a scenario (single synchroniser or whole gearbox) in batch, or with bus, plant, ECU and "
        "vehicle as separate processes",
    )
    r.add_argument("scenario", metavar="SCENARIO.toml")
    run_options(r)
    r.set_defaults(func=run)


def run_options(r: argparse.ArgumentParser, clock_default: str | None = None) -> None:
    """The options ``dctsim run`` and its short forms share."""
    r.add_argument(
        "--clock",
        choices=CLOCKS,
        default=clock_default,
        help="batch (one process), lockstep or realtime (processes on a bus); default: "
        + (clock_default or "the scenario's"),
    )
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


def check_log_suffix(log: str | None, option: str = "--log") -> None:
    if log:
        suffix = "".join(Path(log).suffixes[-2:]).lower()
        if not any(suffix.endswith((k, k + ".gz")) for k in LOG_SUFFIXES):
            raise UsageError(
                f"{option} {log}: unknown log format (use .blf, .asc, .log, .csv, .trc, .db, .mf4)"
            )
        check_log_format(log, option)


def run(args: argparse.Namespace) -> int:
    sc = load_scenario(args.scenario)
    return run_scenario(sc, args)


def run_scenario(sc: Scenario, args: argparse.Namespace) -> int:
    """Run ``sc`` as the options say, print its report (or ``--json``); the exit status of its verdict."""
    from dctsim.scenarios.nodes.assembly import build_nodes
    from dctsim.scenarios.reports.text import format_run

    if args.timing:
        sc = sc.with_(timing=args.timing)
    build_nodes(sc, Codec())  # parameters and calibration checked here, before any process starts
    check_log_suffix(args.log)
    clock = args.clock or sc.clock
    if clock == "batch":
        if args.bus is not None:
            raise UsageError("--bus: a batch run has no bus (--clock lockstep or realtime)")
        result = _batch(sc, args)
    else:
        result = _over_the_bus(sc, args, clock)
    if args.json:
        print(json.dumps(result.to_json(), indent=2))
    else:
        print(format_run(result))
        for err in result.errors:
            print(f"dctsim run: error: {err}", file=sys.stderr)
    return result.exit_code


def _batch(sc: Scenario, args: argparse.Namespace) -> RunResult:
    from dctsim.scenarios.run import batch

    return batch.run(sc, log=args.log, out=args.out)  # in batch, files only where asked for


def _over_the_bus(sc: Scenario, args: argparse.Namespace, clock: str) -> RunResult:
    from dctsim.scenarios.run.runner import Runner

    progress = (lambda text: print(f"[run] {text}", file=sys.stderr, flush=True)) if not args.quiet else None
    runner = Runner(
        sc, clock=clock, bus=args.bus, log=args.log, out=args.out, progress=progress, stop_on_signals=True
    )
    return runner.run()
