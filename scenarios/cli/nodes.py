"""``dctsim plant``, ``dctsim ecu``, ``dctsim veh``: one node on a bus — of the scenario's configuration (the
single synchroniser, or the whole gearbox with a ``[gearbox]`` scenario) — and ``dctsim bus``: the local
bus."""

from __future__ import annotations

import argparse
import socket
import sys
from pathlib import Path
from typing import Any

from dctsim.dbc import Codec
from dctsim.ecu import STRATEGIES
from dctsim.ground.errors import NodeError, UsageError
from dctsim.scenarios.cli.common import alignment, assignments, bus_default
from dctsim.scenarios.format.scenario import Scenario, load_scenario
from dctsim.scenarios.results.trace import TRACE_LIMIT_BYTES


def add(sub: Any) -> None:
    def node_options(p: argparse.ArgumentParser, clock_default: str = "realtime") -> None:
        p.add_argument(
            "--bus",
            metavar="BUS",
            help="ws://127.0.0.1:PORT/, socketcan:vcan0, INTERFACE[:CHANNEL][,k=v…] (default: $DCTSIM_BUS)",
        )
        p.add_argument("--clock", choices=("realtime", "lockstep"), default=clock_default)
        p.add_argument("--scenario", metavar="FILE", help="take the case from a scenario file")
        p.add_argument(
            "--wait-start", action="store_true", help="real time: start the clock on SIM_Control Start"
        )
        p.add_argument("--summary", metavar="FILE.json", help="write the node's summary here when it stops")
        p.add_argument(
            "--idle-timeout",
            type=float,
            default=60.0,
            metavar="S",
            help="lockstep: give up when no SIM_Tick comes for S seconds (default 60)",
        )
        p.add_argument(
            "--duration",
            type=positive_seconds,
            default=None,
            metavar="S",
            help="stop after S seconds of the node's own clock (default: until Stop or Ctrl-C)",
        )
        p.add_argument(
            "--task-offset-ms",
            type=float,
            default=0.5,
            metavar="MS",
            help="real time: the TCU's task runs this long after the sensor tick (default 0.5)",
        )
        p.add_argument(
            "--control",
            action="store_true",
            help="take faults at run time as JSON lines on stdin and write the plant's state on stdout "
            "(what dctsim.Rig does over the bus)",
        )
        p.add_argument(
            "--chain-after",
            type=node_names,
            default=(),
            metavar="NODES",
            help="lockstep on dctsim's bus: run each tick once these nodes (e.g. GBX,VEH) have acked it, "
            "instead of waiting for the tick of this node's phase (what dctsim run does)",
        )

    pl = sub.add_parser(
        "plant", help="the gearbox (GBX) as a node on a bus: the single synchroniser, or the whole gearbox's"
    )
    node_options(pl)
    pl.add_argument("--clutch", choices=("wet", "dry"), default=None)
    pl.add_argument("--shift", choices=("up", "down"), default=None)
    pl.add_argument("--alignment", type=alignment, default=None, metavar="F")
    pl.add_argument("--params", metavar="FILE")
    pl.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    pl.add_argument(
        "--trace",
        metavar="FILE",
        help="stream the internal trace to FILE (.csv; .parquet or .mf4 converted from FILE.partial.csv "
        "when the node stops)",
    )
    pl.add_argument(
        "--trace-limit-mb",
        type=positive_seconds,
        default=TRACE_LIMIT_BYTES / 1e6,
        metavar="MB",
        help=f"the trace stops growing at MB megabytes, warning once (default {TRACE_LIMIT_BYTES / 1e6:.0f})",
    )
    pl.set_defaults(func=run_node)

    ec = sub.add_parser(
        "ecu", help="the TCU as a node on a bus (the whole gearbox's with a [gearbox] --scenario)"
    )
    node_options(ec)
    ec.add_argument("--strategy", choices=STRATEGIES, default=None)
    ec.add_argument("--calibration", metavar="FILE")
    ec.add_argument(
        "--nvm",
        metavar="FILE",
        help="keep the fault memory (DTCs) in FILE across restarts, as an ECU's NVM (default: in memory)",
    )
    ec.set_defaults(func=run_node)

    vh = sub.add_parser(
        "veh",
        help="the vehicle (VEH) as a node, driven by a scenario's sequence or drive; ends when it is done",
    )
    node_options(vh)
    vh.add_argument(
        "--keep-running",
        action="store_true",
        help="do not end when the sequence is done (until Stop, Ctrl-C or --duration)",
    )
    vh.set_defaults(func=run_node)

    b = sub.add_parser("bus", help="start the local bus (127.0.0.1) and run until stopped")
    b.add_argument("--port", type=int, default=0, help="TCP port (default: a free one)")
    b.add_argument(
        "--host", default="127.0.0.1", help="bind address (default 127.0.0.1; others need --allow-remote)"
    )
    b.add_argument(
        "--allow-remote",
        action="store_true",
        help="allow a non-loopback --host (prints a warning: the bus has no authentication)",
    )
    b.set_defaults(func=run_bus)


def node_names(text: str) -> tuple[str, ...]:
    """``GBX,VEH`` → the node names (each one of the rig's), for ``--chain-after``."""
    from dctsim.dbc.lockstep import NODE_ORDER

    names = tuple(n.strip() for n in text.split(",") if n.strip())
    unknown = [n for n in names if n not in NODE_ORDER]
    if unknown:
        raise argparse.ArgumentTypeError(f"{', '.join(unknown)}: not a node (one of {', '.join(NODE_ORDER)})")
    return names


def positive_seconds(text: str) -> float:
    """A positive, finite number (argparse type)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not (0.0 < value < float("inf")):
        raise argparse.ArgumentTypeError(f"{text!r}: must be positive and finite")
    return value


def node_scenario(args: argparse.Namespace) -> Scenario:
    """The scenario a node runs: a scenario file (of either configuration), with any command-line options on
    top."""
    sc = load_scenario(args.scenario) if args.scenario else Scenario(name="cli")
    if sc.gearbox and getattr(args, "shift", None) is not None:
        raise UsageError("--shift: the whole gearbox starts from its scenario's [gearbox] start_gear")
    if sc.gearbox and getattr(args, "trace", None):
        raise UsageError(
            "--trace: the whole gearbox keeps no plant trace (its rails' phases are in --summary)"
        )
    changes: dict[str, Any] = {}
    for key in ("clutch", "shift", "alignment", "strategy"):
        value = getattr(args, key, None)
        if value is not None:
            changes[key] = value
    if getattr(args, "params", None):
        changes["params"] = Path(args.params)
    if getattr(args, "set", None):
        changes["param_set"] = {**sc.param_set, **assignments(args.set, "--set")}
    if getattr(args, "calibration", None):
        changes["calibration"] = Path(args.calibration)
    return sc.with_(**changes)


def run_node(args: argparse.Namespace) -> int:
    from dctsim.ground.lifetime import die_with_parent

    die_with_parent()  # a node a run started ends with the run, even if the run is killed
    if getattr(args, "trace", None):
        from dctsim.scenarios.results.trace import check_trace_path

        check_trace_path(args.trace)
    from dctsim.scenarios.nodes.assembly import build_nodes
    from dctsim.scenarios.nodes.faults import FaultyNode
    from dctsim.scenarios.process.serve import serve

    bus = bus_default(args)
    codec = Codec()
    nvm = Path(args.nvm) if getattr(args, "nvm", None) else None
    trace = bool(getattr(args, "trace", None))

    def node_of(sc: Scenario) -> tuple[Any, float]:
        nodes = build_nodes(
            sc,
            codec,
            trace=trace,
            self_kill=True,
            nvm=nvm,
            random_seeds=args.clock == "realtime",  # a lockstep run with a tester stays deterministic
        )
        node = {"plant": nodes.gbx, "ecu": nodes.tcu, "veh": nodes.veh}[args.command]
        if args.control and not isinstance(node, FaultyNode):  # faults come at run time: the wrapper is there
            node = FaultyNode(node, [], codec, self_kill=True)
        return node, nodes.period_s

    node, period_s = node_of(node_scenario(args))

    def rebuild(path: str) -> Any:
        """A rig's Reset: the node afresh from the scenario file it names (same period, no NVM, no trace)."""
        fresh, period = node_of(load_scenario(path))
        if period != period_s:
            raise NodeError(f"Reset to {path}: its fast task period differs from this node's")
        return fresh

    kept = args.clock == "lockstep" and args.control and nvm is None and not trace
    return serve(
        node,
        codec,
        bus_spec=bus,
        clock=args.clock,
        wait_start=args.wait_start,
        period_s=period_s,
        summary_path=args.summary,
        trace_path=getattr(args, "trace", None),
        idle_timeout_s=args.idle_timeout,
        phase_offset_s=args.task_offset_ms * 1e-3,
        duration_s=args.duration,
        end_when_done=args.command == "veh" and not args.keep_running,
        trace_limit_bytes=int(getattr(args, "trace_limit_mb", TRACE_LIMIT_BYTES / 1e6) * 1e6),
        control=args.control,
        chain_after=args.chain_after,
        rebuild=rebuild if kept else None,
    )


def run_bus(args: argparse.Namespace) -> int:
    from dctsim.scenarios.transport.bus import is_loopback
    from dctsim.scenarios.transport.localbus import main as localbus_main

    if not 0 <= args.port <= 65535:
        raise UsageError(f"--port {args.port}: a TCP port is 0 (a free one) to 65535")
    if args.port and (
        is_loopback(args.host) or args.allow_remote
    ):  # a busy port: one line, before anything else
        try:
            with socket.socket(socket.AF_INET6 if ":" in args.host else socket.AF_INET) as probe:
                probe.bind((args.host, args.port))
        except OSError as exc:
            raise UsageError(
                f"--port {args.port}: cannot bind {args.host}:{args.port}: {exc.strerror or exc}"
            ) from None
    print(
        "dctsim local bus on 127.0.0.1; attach with --bus (URL below), or from any python-can tool:",
        file=sys.stderr,
    )
    print(
        "  python -m can.logger -i dctsim -c URL -f run.blf      python -m can.viewer -i dctsim -c URL",
        file=sys.stderr,
    )
    print("  cantools monitor -i dctsim -c URL dbc/dctsim.dbc      (Ctrl-C stops the bus)", file=sys.stderr)
    argv = ["--port", str(args.port), "--host", args.host] + (["--allow-remote"] if args.allow_remote else [])
    return localbus_main(argv)
