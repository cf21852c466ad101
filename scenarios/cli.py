"""The ``dctsim`` command line."""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import time
from pathlib import Path

from dbc import DbcError
from ecu import STRATEGIES, CalibrationError, load_calibration
from plant import ParamError, load_params
from plant.params import _BY_KEY as _PARAM_FIELDS
from dbc.bus import BusError
from scenarios.files_io import write_atomic as _write_atomic
from scenarios.nodes import write_trace_csv
from scenarios.scenario import Scenario, ScenarioError, load_scenario


OVERRIDE_INPUTS = _PARAM_FIELDS["hydraulics.override_inputs"]


class UserError(Exception):
    """A mistake in what the user asked for: reported in one line, exit status 2."""


def _alignment(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not 0.0 <= value < 1.0:
        raise argparse.ArgumentTypeError(f"{text} is outside [0, 1): F = θ_H/δ (0.5 is tip-on-tip)")
    return value


def _check_suffix(path: str | None, suffix: str, option: str) -> None:
    if path is not None and not path.lower().endswith(suffix):
        raise UserError(f"{option} {path}: expected a {suffix} file")


def cmd_simulate(args) -> int:
    from scenarios.batch import run_engagement
    from scenarios.plots import plot_engagement

    _check_suffix(args.trace, ".csv", "--trace")
    _check_suffix(args.plot, ".png", "--plot")
    params = load_params(args.params, args.set, clutch=None if args.params else args.clutch)
    if args.params and args.clutch and ("wet" if params.clutch_wet else "dry") != args.clutch:
        raise UserError(f"--params {args.params}: drag.clutch says {'wet' if params.clutch_wet else 'dry'}, "
                        f"--clutch says {args.clutch}")
    cal = load_calibration(args.calibration)
    want_trace = bool(args.trace or args.plot)
    result = run_engagement(params, args.shift, args.alignment, args.strategy, cal, trace=want_trace)
    if args.trace:
        write_trace_csv(result.trace, Path(args.trace))
    if args.plot:
        plot_engagement(result, Path(args.plot))
    if args.json:
        print(json.dumps(result.to_json(), indent=2))
    else:
        print(f"{result.clutch} clutch, {result.shift}-shift, alignment θ_H = {result.alignment:g}·δ, "
              f"strategy {result.strategy}")
        if result.engaged:
            print(f"engaged in {result.duration_ms:.2f} ms (from the Engage request)")
        else:
            print(f"NOT engaged: TCU state {result.sync_state}, fault {result.fault_code}")
        for key, value in result.phases.items():
            print(f"  {key:13s} {'—' if value is None else f'{value:8.2f} ms'}")
        print(f"  overrides     {result.overrides}")
        if result.overrides:
            inputs = OVERRIDE_INPUTS.choices[int(params.override_inputs)]
            print(f"  override inputs {inputs}" + (" (Table 3 runs the paper's ideal-valve: "
                                                "--set hydraulics.override_inputs=ideal-valve)"
                                                if inputs == "solenoid" else ""))
        if result.slip_at_hub_contact_rad_s is not None:
            print(f"  slip at hub contact {result.slip_at_hub_contact_rad_s:+.2f} rad/s")
        for path in (args.trace, args.plot):
            if path:
                print(f"wrote {path}")
    return 0 if result.engaged else 1


def cmd_table3(args) -> int:
    from scenarios.table3 import PAPER_OVERRIDE_INPUTS, format_table, rows_json, run_table3

    cal = load_calibration(args.calibration)
    args.override_inputs = args.override_inputs or PAPER_OVERRIDE_INPUTS
    start = time.perf_counter()
    tty = sys.stderr.isatty()

    def progress(n, total, row):
        if args.quiet:
            return
        msg = (f"[{n:2d}/{total}] {row.clutch} {row.shift:4s} {row.strategy:18s} θ_H={row.alignment:g}δ "
               f"{'—' if row.duration_ms is None else f'{row.duration_ms:6.2f}'} ms")
        print(("\r" + msg.ljust(70)) if tty else msg, end="" if tty else "\n", file=sys.stderr, flush=True)

    rows = run_table3(args.set, cal, trace=bool(args.out), progress=progress, override_inputs=args.override_inputs)
    if tty and not args.quiet:
        print(file=sys.stderr)
    elapsed = time.perf_counter() - start
    if args.out:
        from scenarios.plots import plot_table3

        out = Path(args.out)
        written = plot_table3(rows, out)
        _write_atomic(out / "table3.json", json.dumps(rows_json(rows), indent=2))
        _write_atomic(out / "table3.txt", format_table(rows) + "\n")
        written += [out / "table3.json", out / "table3.txt"]
    if args.json:
        print(json.dumps(rows_json(rows), indent=2))
    else:
        print(format_table(rows))
        print(f"closed-loop rows: override inputs {args.override_inputs}"
              + (" (the paper's ideal input pressures, §2.2)" if args.override_inputs == PAPER_OVERRIDE_INPUTS else ""))
        print(f"\n36 engagements in {elapsed:.2f} s")
        if args.out:
            print(f"wrote {len(written)} files to {args.out}")
    return 0


def _bus_default(args) -> str:
    bus = args.bus or os.environ.get("DCTSIM_BUS")
    if not bus:
        raise UserError("no bus: give --bus (e.g. the ws://127.0.0.1:PORT/ that `dctsim bus` prints, "
                        "or socketcan:vcan0) or set DCTSIM_BUS")
    return bus


def _node_scenario(args) -> Scenario:
    """The scenario a node runs: a scenario file, with any command-line options on top."""
    sc = load_scenario(args.scenario) if args.scenario else Scenario(name="cli")
    changes = {}
    for key in ("clutch", "shift", "alignment", "strategy"):
        value = getattr(args, key, None)
        if value is not None:
            changes[key] = value
    if getattr(args, "params", None):
        changes["params"] = Path(args.params)
    if getattr(args, "set", None):
        changes["param_set"] = sc.param_set + tuple(args.set)
    if getattr(args, "calibration", None):
        changes["calibration"] = Path(args.calibration)
    return sc.with_(**changes)


def cmd_node(args) -> int:
    from dbc import Codec
    from scenarios.batch import build_nodes
    from scenarios.nodes import serve

    bus = _bus_default(args)
    sc = _node_scenario(args)
    codec = Codec()
    gbx, veh, tcu = build_nodes(sc, codec, trace=bool(getattr(args, "trace", None)), self_kill=True)
    node = {"plant": gbx, "ecu": tcu, "veh": veh}[args.command]
    return serve(node, codec, bus_spec=bus, clock=args.clock, wait_start=args.wait_start,
                 period_s=gbx.period, summary_path=args.summary, trace_path=getattr(args, "trace", None),
                 idle_timeout_s=args.idle_timeout, phase_offset_s=args.task_offset_ms * 1e-3)


def cmd_bus(args) -> int:
    import socket

    from scenarios.localbus import main as localbus_main

    from dbc.bus import _loopback

    if args.port and (_loopback(args.host) or args.allow_remote):  # a busy port: one line, before anything else
        try:
            with socket.socket(socket.AF_INET6 if ":" in args.host else socket.AF_INET) as probe:
                probe.bind((args.host, args.port))
        except OSError as exc:
            raise UserError(f"--port {args.port}: cannot bind {args.host}:{args.port}: {exc.strerror or exc}") from None
    print("dctsim local bus on 127.0.0.1; attach with --bus (URL below), or from any python-can tool:",
          file=sys.stderr)
    print("  python -m can.logger -i dctsim -c URL -f run.blf      python -m can.viewer -i dctsim -c URL",
          file=sys.stderr)
    print("  cantools monitor -i dctsim -c URL dbc/dctsim.dbc      (Ctrl-C stops the bus)", file=sys.stderr)
    argv = ["--port", str(args.port), "--host", args.host] + (["--allow-remote"] if args.allow_remote else [])
    return localbus_main(argv)


def _print_run(result) -> None:
    if len(result.requests) > 1:
        for req in result.requests:
            done = req.get("completed_s")
            print(f"  {req['requested_s'] * 1e3:8.1f} ms  {req['request']:9s} → {req.get('outcome', 'not served')}"
                  + (f" after {(done - req['requested_s']) * 1e3:.1f} ms" if done is not None else ""))
    for i, eng in enumerate(result.engagements):
        state = (f"engaged in {eng['duration_ms']:.2f} ms" if eng["engaged"]
                 else f"NOT engaged: TCU {eng['sync_state']}, fault {eng['fault_code']}")
        print(f"{result.scenario} [{result.clock}] engagement {i + 1}: {state}; "
              f"overrides {eng['overrides']}, {eng['frames']} frames")
        for key, value in eng["phases"].items():
            print(f"  {key:13s} {'—' if value is None else f'{value:8.2f} ms'}")
    for name, fig in result.nodes.items():
        extra = ""
        if "lateness_p50_ms" in fig:
            extra = (f", lateness p50 {fig['lateness_p50_ms']:.3f} / p99 {fig['lateness_p99_ms']:.3f} / "
                     f"max {fig['lateness_max_ms']:.3f} ms, {fig['overruns']} overruns")
        missing = f", {fig['frames_missing']} sent frames missing from the log" if fig.get("frames_missing") else ""
        print(f"  node {name}: {fig.get('ticks', 0)} ticks{extra}{missing}")
    for name in result.killed:
        print(f"  node {name}: killed by the scenario's fault")
    for c in result.checks:
        print(f"  {'PASS' if c['ok'] else 'FAIL'}  {c['check']}: {c['detail']}")
    print(f"log {result.log} ({result.frames_logged} frames), trace and summaries in {result.out}, "
          f"{result.wall_s:.1f} s")
    for err in result.errors:
        print(f"dctsim run: error: {err}", file=sys.stderr)


def cmd_run(args) -> int:
    from scenarios.runner import Runner

    sc = load_scenario(args.scenario)
    from dbc import Codec
    from scenarios.batch import build_nodes

    build_nodes(sc, Codec())  # parameters and calibration checked here, before any process starts
    if args.log:
        suffix = "".join(Path(args.log).suffixes[-2:]).lower()
        known = {".asc", ".blf", ".csv", ".db", ".log", ".mf4", ".trc", ".txt"}
        if not any(suffix.endswith(k) or suffix.endswith(k + ".gz") for k in known):
            raise UserError(f"--log {args.log}: unknown log format (use .blf, .asc, .log, .csv, .trc, .db, .mf4)")
    progress = (lambda text: print(f"[run] {text}", file=sys.stderr, flush=True)) if not args.quiet else None
    runner = Runner(sc, clock=args.clock, bus=args.bus, log=args.log, out=args.out, progress=progress)

    def interrupt(signum, _frame):
        runner.interrupted = signal.Signals(signum).name

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, interrupt)
    result = runner.run()
    if args.json:
        print(json.dumps(result.to_json(), indent=2))
    else:
        _print_run(result)
    return 0 if result.ok else 1


def _scalar(text: str):
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text


def _pairs(items, option: str) -> dict:
    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise UserError(f"{option} {item}: expected KEY=VALUE")
        out[key.strip()] = _scalar(value.strip())
    return out


def cmd_replay(args) -> int:
    from scenarios.replay import Selection, read_recording, replay

    from dbc import Codec

    codec = Codec()
    log = Path(args.log)
    scenario_path = Path(args.scenario) if args.scenario else log.parent / "scenario.toml"
    if not scenario_path.exists():
        raise UserError(f"{scenario_path}: no scenario for the live nodes (a recording made by `dctsim run` has "
                        f"one beside its log; otherwise give --scenario)")
    sc = load_scenario(scenario_path)
    changes = {"name": f"replay-{sc.name}"}
    if args.calibration:
        changes["calibration"] = Path(args.calibration)
    if args.cal:
        changes["calibration_set"] = {**sc.calibration_set, **_pairs(args.cal, "--cal")}
    if args.params:
        changes["params"] = Path(args.params)
    if args.set:
        changes["param_set"] = sc.param_set + tuple(args.set)
    sc = sc.with_(**changes)
    # validate what the live nodes will load before anything starts
    from scenarios.batch import build_nodes

    build_nodes(sc, codec)
    sel = Selection(drive=tuple(dict.fromkeys(args.drive)), start_s=args.start, window_s=args.window,
                    only=tuple(args.filter), speed=args.speed, loop=args.loop)
    if args.compare and (args.loop != 1):
        raise UserError("--compare with --loop: the comparison needs one pass of the recording")
    recording = read_recording(log, codec)
    progress = (lambda text: print(f"[replay] {text}", file=sys.stderr, flush=True)) if not args.quiet else None
    out = args.out or str(Path("dctsim-out") / sc.name)
    result = replay(recording, sc, sel, clock=args.clock, compare_live=args.compare, tolerances=args.tolerance,
                    codec=codec, bus=args.bus, out=out, log=args.replay_log, progress=progress)
    if args.json:
        print(json.dumps(result.to_json(), indent=2))
    else:
        live = [n for n in ("GBX", "VEH", "TCU") if n not in sel.drive]
        print(f"replayed {result.played} frames of {log} ({recording.clock} recording) driving "
              f"{', '.join(sel.drive)}; live: {', '.join(live) or 'none'} [{args.clock}]")
        if result.send_timing:
            st = result.send_timing
            print(f"send time vs log: median {st['median_ms']:.3f} / p99 {st['p99_ms']:.3f} / max {st['max_ms']:.3f} ms, "
                  f"at the end {st['drift_end_ms']:+.3f} ms")
        if result.run.engagements:
            _print_run(result.run)
        if result.comparison is not None:
            print(result.comparison.table())
            first = result.comparison.first()
            if first is not None:
                print(f"DIVERGED: first {first.signal} at {first.first_divergence_s * 1e3:.1f} ms: recorded "
                      f"{first.recorded:g}, live {first.live:g} (tolerance {first.tolerance:g})")
            elif result.comparison.diverged:
                print("DIVERGED: frames missing or extra (see above)")
            else:
                print("no divergence: every live frame within tolerance of the recording")
        for err in result.run.errors:
            print(f"dctsim replay: error: {err}", file=sys.stderr)
    return 0 if result.ok else 1


def cmd_sweep(args) -> int:
    from scenarios.sweep import PARTIAL, format_summary, load_spec, run_sweep

    spec = load_spec(args.spec)
    out = Path(args.out or Path("dctsim-out") / f"sweep-{spec.name}")
    if args.workers is not None and args.workers < 1:
        raise UserError(f"--workers {args.workers}: must be ≥ 1")
    def started(workers):
        if not args.quiet:
            where = f"Dask scheduler {args.scheduler} ({workers} workers)" if args.scheduler else f"{workers} local workers"
            print(f"[sweep] {spec.name}: {spec.rows} engagements on {where} → {out}", file=sys.stderr, flush=True)

    try:
        result = run_sweep(spec, out, workers=args.workers, scheduler=args.scheduler, allow_remote=args.allow_remote,
                           progress=not args.quiet, fresh=args.fresh, plots=not args.no_plots, on_start=started)
    except KeyboardInterrupt:
        kept = max(0, sum(1 for _ in open(out / PARTIAL, encoding="utf-8")) - 1) if (out / PARTIAL).exists() else 0
        print(f"dctsim sweep: interrupted; {kept} finished engagements kept in {out / PARTIAL}; run the same "
              f"command again to resume", file=sys.stderr)
        return 130
    if args.json:
        print(json.dumps(result.to_json(), indent=2))
    else:
        print(format_summary(result.summary))
        if result.sensitivity:
            print("\nsensitivity (ms of mean duration per +1 σ):")
            for s in result.sensitivity:
                print(f"  {s['strategy']:18s} {s['parameter']:36s} {s['ms_per_sd']:+8.3f}")
        rate = len(result.rows) / result.wall_s if result.wall_s else 0.0
        print(f"\n{len(result.rows)} engagements ({result.resumed} resumed) in {result.wall_s:.1f} s "
              f"({rate:.0f}/s on {result.workers} workers); wrote {', '.join(p.name for p in result.files)} to {out}")
    return 0


class _Parser(argparse.ArgumentParser):
    """argparse, but a usage mistake is one line (``dctsim …: error: …``, exit 2), not a usage dump."""

    def error(self, message):
        print(f"{self.prog}: error: {message} (see {self.prog} --help)", file=sys.stderr)
        sys.exit(2)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="dctsim", description="Virtual DCT synchroniser plant and TCU over CAN.")
    parser.add_argument("--dbc", metavar="FILE", help="use this DBC instead of the embedded one (same message and "
                                                      "signal names; also $DCTSIM_DBC, passed on to node processes)")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    def plant_options(p):
        p.add_argument("--params", metavar="FILE", help="plant parameter file (TOML); default: embedded set")
        p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                       help="override one parameter, e.g. hydraulics.supply_bar=16 (repeatable)")
        p.add_argument("--calibration", metavar="FILE", help="TCU calibration file (TOML); default: embedded")

    s = sub.add_parser("simulate", help="one engagement, plant and TCU in one process")
    s.add_argument("--clutch", choices=("wet", "dry"), default=None, help="embedded parameter set (default wet)")
    s.add_argument("--shift", choices=("up", "down"), default="up")
    s.add_argument("--alignment", type=_alignment, default=0.25, metavar="F", help="θ_H/δ in [0, 1)")
    s.add_argument("--strategy", choices=STRATEGIES, default="open-loop")
    plant_options(s)
    s.add_argument("--json", action="store_true", help="print one JSON object")
    s.add_argument("--trace", metavar="FILE.csv", help="write the plant's internal trace")
    s.add_argument("--plot", metavar="FILE.png", help="plot travel, slip and pressures")
    s.set_defaults(func=cmd_simulate)

    t = sub.add_parser("table3", help="the paper's Table 3: 36 engagements, ours beside the paper's")
    plant_options(t)
    t.add_argument("--json", action="store_true")
    t.add_argument("--out", metavar="DIR", help="write figures and the table here")
    t.add_argument("--quiet", action="store_true", help="no progress lines")
    t.add_argument("--override-inputs", choices=OVERRIDE_INPUTS.choices, default=None,
                   help="hydraulics while the override acts: the paper's ideal input pressures (ideal-valve, "
                        "default), eq. 9's solenoid lags (solenoid) or ideal cylinder pressures")
    t.set_defaults(func=cmd_table3)

    def node_options(p, clock_default="realtime"):
        p.add_argument("--bus", metavar="BUS", help="ws://127.0.0.1:PORT/, socketcan:vcan0, INTERFACE[:CHANNEL][,k=v…]"
                                                   " (default: $DCTSIM_BUS)")
        p.add_argument("--clock", choices=("realtime", "lockstep"), default=clock_default)
        p.add_argument("--scenario", metavar="FILE", help="take the case from a scenario file")
        p.add_argument("--wait-start", action="store_true", help="real time: start the clock on SIM_Control Start")
        p.add_argument("--summary", metavar="FILE.json", help="write the node's summary here when it stops")
        p.add_argument("--idle-timeout", type=float, default=60.0, metavar="S",
                       help="lockstep: give up when no SIM_Tick comes for S seconds (default 60)")
        p.add_argument("--task-offset-ms", type=float, default=0.5, metavar="MS",
                       help="real time: the TCU's task runs this long after the sensor tick (default 0.5)")

    pl = sub.add_parser("plant", help="the gearbox (GBX) as a node on a bus")
    node_options(pl)
    pl.add_argument("--clutch", choices=("wet", "dry"), default=None)
    pl.add_argument("--shift", choices=("up", "down"), default=None)
    pl.add_argument("--alignment", type=_alignment, default=None, metavar="F")
    pl.add_argument("--params", metavar="FILE")
    pl.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    pl.add_argument("--trace", metavar="FILE.csv", help="write the internal trace when the node stops")
    pl.set_defaults(func=cmd_node)

    ec = sub.add_parser("ecu", help="the TCU as a node on a bus")
    node_options(ec)
    ec.add_argument("--strategy", choices=STRATEGIES, default=None)
    ec.add_argument("--calibration", metavar="FILE")
    ec.set_defaults(func=cmd_node)

    vh = sub.add_parser("veh", help="the shift requester (VEH) as a node, driven by a scenario's sequence")
    node_options(vh)
    vh.set_defaults(func=cmd_node)

    b = sub.add_parser("bus", help="start the local bus (127.0.0.1) and run until stopped")
    b.add_argument("--port", type=int, default=0, help="TCP port (default: a free one)")
    b.add_argument("--host", default="127.0.0.1", help="bind address (default 127.0.0.1; others need --allow-remote)")
    b.add_argument("--allow-remote", action="store_true",
                   help="allow a non-loopback --host (prints a warning: the bus has no authentication)")
    b.set_defaults(func=cmd_bus)

    r = sub.add_parser("run", help="a scenario with bus, plant, ECU and requester as separate processes")
    r.add_argument("scenario", metavar="SCENARIO.toml")
    r.add_argument("--clock", choices=("lockstep", "realtime"), default=None, help="default: the scenario's")
    r.add_argument("--bus", metavar="BUS", default=None, help="local (default: start one) or an existing bus")
    r.add_argument("--log", metavar="FILE", help="bus log; format by suffix (.blf .asc .log .csv .trc …); "
                                                "default OUT/bus.log")
    r.add_argument("--out", metavar="DIR", help="summaries, trace, log (default dctsim-out/NAME)")
    r.add_argument("--json", action="store_true")
    r.add_argument("--quiet", action="store_true")
    r.set_defaults(func=cmd_run)

    rp = sub.add_parser("replay", help="play nodes from a recorded log, run the others live, compare")
    rp.add_argument("log", metavar="LOG", help="a bus log in any python-can format (e.g. OUT/bus.log of dctsim run)")
    rp.add_argument("--drive", nargs="+", default=["VEH"], metavar="NODE", choices=("GBX", "TCU", "VEH"),
                    help="nodes played from the log (default VEH); the others run live")
    rp.add_argument("--clock", choices=("lockstep", "realtime"), default="lockstep")
    rp.add_argument("--compare", action="store_true", help="compare the live nodes' frames with the recording")
    rp.add_argument("--tolerance", action="append", default=[], metavar="SIGNAL=VALUE",
                    help="tolerance for one signal (Signal or Message.Signal; repeatable)")
    rp.add_argument("--scenario", metavar="FILE", help="the live nodes' case (default: scenario.toml beside LOG)")
    rp.add_argument("--calibration", metavar="FILE", help="another TCU calibration for the live TCU")
    rp.add_argument("--cal", action="append", default=[], metavar="KEY=VALUE",
                    help="change one calibration value, e.g. override.stop_speed_mm_s=20 (repeatable)")
    rp.add_argument("--params", metavar="FILE", help="another plant parameter file for the live GBX")
    rp.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="change one plant parameter")
    rp.add_argument("--start", type=float, default=0.0, metavar="S", help="start this far into the recording")
    rp.add_argument("--window", type=float, default=None, metavar="S", help="play only this long")
    rp.add_argument("--filter", action="append", default=[], metavar="MESSAGE",
                    help="play only these messages (name or ID; repeatable)")
    rp.add_argument("--loop", type=int, default=1, metavar="N", help="play the recording N times")
    rp.add_argument("--speed", type=float, default=1.0, metavar="F", help="time scale (2 = twice as fast)")
    rp.add_argument("--bus", default=None, metavar="BUS", help="local (default) or an existing bus")
    rp.add_argument("--out", metavar="DIR", help="summaries and the replay's own log (default dctsim-out/replay-NAME)")
    rp.add_argument("--replay-log", metavar="FILE", help="the replay's bus log (default OUT/bus.log)")
    rp.add_argument("--json", action="store_true")
    rp.add_argument("--quiet", action="store_true")
    rp.set_defaults(func=cmd_replay)

    sw = sub.add_parser("sweep", help="grids and Monte Carlo draws of engagements on a process pool or Dask")
    sw.add_argument("spec", metavar="SPEC.toml")
    sw.add_argument("--workers", type=int, default=None, help="local worker processes (default: all cores)")
    sw.add_argument("--scheduler", metavar="ADDRESS", help="a Dask scheduler, e.g. tcp://127.0.0.1:8786")
    sw.add_argument("--allow-remote", action="store_true", help="allow a non-loopback --scheduler")
    sw.add_argument("--out", metavar="DIR", help="table, summary, plots (default dctsim-out/sweep-NAME)")
    sw.add_argument("--fresh", action="store_true", help="discard the rows of an interrupted run instead of resuming")
    sw.add_argument("--no-plots", action="store_true")
    sw.add_argument("--json", action="store_true")
    sw.add_argument("--quiet", action="store_true")
    sw.set_defaults(func=cmd_sweep)
    return parser


def _lazy_user_errors():
    from scenarios.replay import ReplayError
    from scenarios.sweep import SweepError

    return (ReplayError, SweepError)


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if getattr(args, "command", None) == "simulate" and args.clutch is None and args.params is None:
        args.clutch = "wet"
    try:
        if args.dbc:
            os.environ["DCTSIM_DBC"] = str(Path(args.dbc).resolve())
            from dbc import Codec

            Codec()  # a missing or malformed DBC: one line now, before anything runs
        return args.func(args)
    except (UserError, ParamError, CalibrationError, DbcError, ScenarioError, BusError, *_lazy_user_errors()) as exc:
        print(f"dctsim: error: {exc}", file=sys.stderr)
        return 2
    except RuntimeError as exc:  # RunError / NodeError / PlantDiverged: the run could not complete
        if type(exc).__name__ not in ("RunError", "NodeError", "PlantDiverged"):
            raise
        print(f"dctsim: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("dctsim: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
