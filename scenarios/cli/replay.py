"""``dctsim replay``: play nodes from a recorded log, run the others live, compare back to back."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from dctsim.dbc import Codec
from dctsim.ground.errors import UsageError
from dctsim.scenarios.cli.common import assignments
from dctsim.scenarios.format.scenario import load_scenario


def add(sub: Any) -> None:
    rp = sub.add_parser("replay", help="play nodes from a recorded log, run the others live, compare")
    rp.add_argument(
        "log", metavar="LOG", help="a bus log in any python-can format (e.g. OUT/bus.log of dctsim run)"
    )
    rp.add_argument(
        "--drive",
        nargs="+",
        default=["VEH"],
        metavar="NODE",
        choices=("GBX", "TCU", "VEH"),
        help="nodes played from the log (default VEH); the others run live",
    )
    rp.add_argument("--clock", choices=("lockstep", "realtime"), default="lockstep")
    rp.add_argument(
        "--compare", action="store_true", help="compare the live nodes' frames with the recording"
    )
    rp.add_argument(
        "--tolerance",
        action="append",
        default=[],
        metavar="SIGNAL=VALUE",
        help="tolerance for one signal (Signal or Message.Signal; repeatable)",
    )
    rp.add_argument(
        "--scenario", metavar="FILE", help="the live nodes' case (default: scenario.toml beside LOG)"
    )
    rp.add_argument("--calibration", metavar="FILE", help="another TCU calibration for the live TCU")
    rp.add_argument(
        "--cal",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="change one calibration value, e.g. override.stop_speed_mm_s=20 (repeatable)",
    )
    rp.add_argument("--params", metavar="FILE", help="another plant parameter file for the live GBX")
    rp.add_argument(
        "--set", action="append", default=[], metavar="KEY=VALUE", help="change one plant parameter"
    )
    rp.add_argument("--start", type=float, default=0.0, metavar="S", help="start this far into the recording")
    rp.add_argument("--window", type=float, default=None, metavar="S", help="play only this long")
    rp.add_argument(
        "--filter",
        action="append",
        default=[],
        metavar="MESSAGE",
        help="play only these messages (name or ID; repeatable)",
    )
    rp.add_argument("--loop", type=int, default=1, metavar="N", help="play the recording N times")
    rp.add_argument("--speed", type=float, default=1.0, metavar="F", help="time scale (2 = twice as fast)")
    rp.add_argument("--bus", default=None, metavar="BUS", help="local (default) or an existing bus")
    rp.add_argument(
        "--out", metavar="DIR", help="summaries and the replay's own log (default dctsim-out/replay-NAME)"
    )
    rp.add_argument("--replay-log", metavar="FILE", help="the replay's bus log (default OUT/bus.log)")
    rp.add_argument(
        "--export",
        metavar="FILE",
        help="write the frames --drive/--filter/--start/--window/--loop/--speed select to FILE (a log in "
        "any python-can format by suffix, e.g. for python -m can.player) and stop; nothing runs",
    )
    rp.add_argument("--json", action="store_true")
    rp.add_argument("--quiet", action="store_true")
    rp.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from dctsim.scenarios.nodes.assembly import build_nodes
    from dctsim.scenarios.replay import Selection, read_recording, replay
    from dctsim.scenarios.reports.text import format_run

    codec = Codec()
    log = Path(args.log)
    if args.export:
        return export(args, codec)
    scenario_path = Path(args.scenario) if args.scenario else log.parent / "scenario.toml"
    if not scenario_path.exists():
        raise UsageError(
            f"{scenario_path}: no scenario for the live nodes (a recording made by `dctsim run` has "
            f"one beside its log; otherwise give --scenario)"
        )
    sc = load_scenario(scenario_path)
    changes: dict[str, Any] = {"name": f"replay-{sc.name}"}
    if args.calibration:
        changes["calibration"] = Path(args.calibration)
    if args.cal:
        changes["calibration_set"] = {**sc.calibration_set, **assignments(args.cal, "--cal")}
    if args.params:
        changes["params"] = Path(args.params)
    if args.set:
        changes["param_set"] = {**sc.param_set, **assignments(args.set, "--set")}
    sc = sc.with_(**changes)
    build_nodes(sc, codec)  # validate what the live nodes will load before anything starts
    sel = Selection(
        drive=tuple(dict.fromkeys(args.drive)),
        start_s=args.start,
        window_s=args.window,
        only=tuple(args.filter),
        speed=args.speed,
        loop=args.loop,
    )
    if args.compare and (args.loop != 1):
        raise UsageError("--compare with --loop: the comparison needs one pass of the recording")
    recording = read_recording(log, codec)
    for warning in recording.warnings:
        print(f"dctsim: warning: {warning}", file=sys.stderr)
    progress = (
        (lambda text: print(f"[replay] {text}", file=sys.stderr, flush=True)) if not args.quiet else None
    )
    out = args.out or str(Path("dctsim-out") / sc.name)
    result = replay(
        recording,
        sc,
        sel,
        clock=args.clock,
        compare_live=args.compare,
        tolerances=args.tolerance,
        codec=codec,
        bus=args.bus,
        out=out,
        log=args.replay_log,
        progress=progress,
        stop_on_signals=True,
    )
    if args.json:
        doc = result.to_json()
        doc["origin"] = {"from": recording.origin_from, "log_time_s": recording.origin}
        print(json.dumps(doc, indent=2))
    else:
        live = [n for n in ("GBX", "VEH", "TCU") if n not in sel.drive]
        print(
            f"replayed {result.played} frames of {log} ({recording.clock} recording) driving "
            f"{', '.join(sel.drive)}; live: {', '.join(live) or 'none'} [{args.clock}]"
        )
        print(f"time origin: {origin_line(recording, result.run.requests)}")
        if result.send_timing:
            st = result.send_timing
            print(
                f"send time vs log: median {st['median_ms']:.3f} / p99 {st['p99_ms']:.3f} / max "
                f"{st['max_ms']:.3f} ms, at the end {st['drift_end_ms']:+.3f} ms"
            )
        if result.run.engagements or result.run.rails:
            print(format_run(result.run, verdict=False))
        if result.comparison is not None:
            print(result.comparison.table())
            first = result.comparison.first()
            if first is not None:
                assert first.first_divergence_s is not None
                print(
                    f"DIVERGED: first {first.signal} at {first.first_divergence_s * 1e3:.1f} ms: recorded "
                    f"{first.recorded:g}, live {first.live:g} (tolerance {first.tolerance:g})"
                )
            elif result.comparison.diverged:
                print("DIVERGED: frames missing or extra (see above)")
            else:
                print("no divergence: every live frame within tolerance of the recording")
        print(f"{result.verdict} (exit {result.exit_code})")
        for err in result.run.errors:
            print(f"dctsim replay: error: {err}", file=sys.stderr)
    return result.exit_code


def origin_line(recording: Any, requests: list) -> str:
    """Where the replay's t = 0 is in the recording, and where its first request falls."""
    first = f"; the first request at {requests[0]['requested_s']:.3f} s" if requests else ""
    return f"{recording.origin_from} of the recording (log time {recording.origin:.6f} s){first}"


def export(args: argparse.Namespace, codec: Codec) -> int:
    """``--export FILE``: the selected frames of the recording as a log of their own, times as the replay
    would play them (s from the recording's origin); written to a temporary file, then renamed."""
    import can

    from dctsim.ground.errors import OutputError
    from dctsim.ground.files import atomic_file
    from dctsim.scenarios.cli.run import check_log_suffix
    from dctsim.scenarios.replay import Selection, read_recording
    from dctsim.scenarios.replay.selection import select
    from dctsim.scenarios.run.buslog import finish_writer, open_writer

    target = Path(args.export)
    check_log_suffix(str(target), "--export")
    sel = Selection(
        drive=tuple(args.drive),
        start_s=args.start,
        window_s=args.window,
        only=tuple(args.filter),
        speed=args.speed,
        loop=args.loop,
    )
    recording = read_recording(Path(args.log), codec)
    for warning in recording.warnings:
        print(f"dctsim: warning: {warning}", file=sys.stderr)
    played, _, _ = select(recording, sel, codec)
    with atomic_file(target) as tmp:
        writer = open_writer(tmp)
        for f in played:
            writer.on_message_received(
                can.Message(arbitration_id=f.arbitration_id, data=f.data, is_extended_id=False, timestamp=f.t)
            )
        written = finish_writer(writer)
        if written is not None and written < len(played):
            raise OutputError(f"--export {target}: only {written} of {len(played)} frames written; not kept")
    names = sorted({f.name for f in played})
    print(f"exported {len(played)} frames ({', '.join(names)}) of {', '.join(sel.drive)} to {target}")
    return 0
