"""The ``dctsim`` command line."""

from __future__ import annotations

import argparse
import csv
import io
import json
import os
import sys
import tempfile
import time
from pathlib import Path

from dbc import DbcError
from ecu import STRATEGIES, CalibrationError, load_calibration
from plant import ParamError, load_params
from plant.dynamics import TRACE_COLUMNS


class UserError(Exception):
    """A mistake in what the user asked for: reported in one line, exit status 2."""


def _write_atomic(path: Path, text: str) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="") as fh:
            fh.write(text)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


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
        buf = io.StringIO()
        writer = csv.writer(buf)
        writer.writerow(TRACE_COLUMNS)
        columns = [result.trace[c] for c in TRACE_COLUMNS]
        for i in range(len(columns[0])):
            writer.writerow([f"{col[i]:.9g}" for col in columns])
        _write_atomic(Path(args.trace), buf.getvalue())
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
        if result.slip_at_hub_contact_rad_s is not None:
            print(f"  slip at hub contact {result.slip_at_hub_contact_rad_s:+.2f} rad/s")
        for path in (args.trace, args.plot):
            if path:
                print(f"wrote {path}")
    return 0 if result.engaged else 1


def cmd_table3(args) -> int:
    from scenarios.table3 import format_table, rows_json, run_table3

    cal = load_calibration(args.calibration)
    start = time.perf_counter()
    tty = sys.stderr.isatty()

    def progress(n, total, row):
        if args.quiet:
            return
        msg = (f"[{n:2d}/{total}] {row.clutch} {row.shift:4s} {row.strategy:18s} θ_H={row.alignment:g}δ "
               f"{'—' if row.duration_ms is None else f'{row.duration_ms:6.2f}'} ms")
        print(("\r" + msg.ljust(70)) if tty else msg, end="" if tty else "\n", file=sys.stderr, flush=True)

    rows = run_table3(args.set, cal, trace=bool(args.out), progress=progress)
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
        print(f"\n36 engagements in {elapsed:.2f} s")
        if args.out:
            print(f"wrote {len(written)} files to {args.out}")
    return 0


class _Parser(argparse.ArgumentParser):
    """argparse, but a usage mistake is one line (``dctsim …: error: …``, exit 2), not a usage dump."""

    def error(self, message):
        print(f"{self.prog}: error: {message} (see {self.prog} --help)", file=sys.stderr)
        sys.exit(2)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="dctsim", description="Virtual DCT synchroniser plant and TCU over CAN.")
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
    t.set_defaults(func=cmd_table3)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if getattr(args, "command", None) == "simulate" and args.clutch is None and args.params is None:
        args.clutch = "wet"
    try:
        return args.func(args)
    except (UserError, ParamError, CalibrationError, DbcError) as exc:
        print(f"dctsim: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("dctsim: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
