"""``dctsim table3``: the paper's Table 3 — 36 engagements, ours beside the paper's."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

from dctsim.ecu import load_calibration
from dctsim.ground.errors import UsageError
from dctsim.ground.files import write_atomic
from dctsim.plant.params import OVERRIDE_INPUTS, PARAM_SETS
from dctsim.scenarios.cli.common import assignments, plant_options
from dctsim.scenarios.studies.table3 import (
    PAPER_OVERRIDE_INPUTS,
    Row,
    rows_json,
    run_table3,
    wet_minus_dry_rms_ms,
)


def add(sub: Any) -> None:
    t = sub.add_parser("table3", help="the paper's Table 3: 36 engagements, ours beside the paper's")
    plant_options(t)
    t.add_argument(
        "--param-set",
        choices=sorted(PARAM_SETS),
        default="shipped",
        help="embedded parameter set (both clutches): shipped (the paper's clutch-pack drag), or "
        "table3-fit (the open-loop fit with that drag freed, contradicting the paper's §4.3; the TCU's "
        "positions follow its X_C)",
    )
    t.add_argument("--json", action="store_true")
    t.add_argument("--out", metavar="DIR", help="write figures and the table here")
    t.add_argument("--quiet", action="store_true", help="no progress lines")
    t.add_argument(
        "--override-inputs",
        choices=OVERRIDE_INPUTS,
        default=None,
        help="hydraulics while the override acts: ideal input pressures for the push-back and eq. 9's lags "
        "when the active side is applied again (ideal-push-back, default: the paper's Fig. 9), ideal on both "
        "edges (ideal-valve), eq. 9's solenoid lags (solenoid) or ideal cylinder pressures (ideal-cylinder)",
    )
    t.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from dctsim.scenarios.reports.text import format_table

    if args.params:
        raise UsageError(
            f"--params {args.params}: Table 3 runs both clutches, each on its own file; pick an embedded "
            f"set with --param-set ({', '.join(sorted(PARAM_SETS))}) and change it with --set"
        )
    cal = load_calibration(args.calibration) if args.calibration else None
    override_inputs = args.override_inputs or PAPER_OVERRIDE_INPUTS
    start = time.perf_counter()
    tty = sys.stderr.isatty()

    def progress(n: int, total: int, row: Row) -> None:
        if args.quiet:
            return
        msg = (
            f"[{n:2d}/{total}] {row.clutch} {row.shift:4s} {row.strategy:18s} θ_H={row.alignment:g}δ "
            f"{'—' if row.duration_ms is None else f'{row.duration_ms:6.2f}'} ms"
        )
        print(("\r" + msg.ljust(70)) if tty else msg, end="" if tty else "\n", file=sys.stderr, flush=True)

    rows = run_table3(
        assignments(args.set, "--set"),
        cal,
        trace=bool(args.out),
        progress=progress,
        override_inputs=override_inputs,
        param_set=args.param_set,
    )
    if tty and not args.quiet:
        print(file=sys.stderr)
    elapsed = time.perf_counter() - start
    written: list[Path] = []
    if args.out:
        from dctsim.scenarios.reports.plots import plot_table3

        out = Path(args.out)
        written = plot_table3(rows, out)
        write_atomic(out / "table3.json", json.dumps(rows_json(rows), indent=2))
        write_atomic(out / "table3.txt", format_table(rows) + "\n")
        written += [out / "table3.json", out / "table3.txt"]
    if args.json:
        print(json.dumps(rows_json(rows), indent=2))
    else:
        print(format_table(rows))
        print(
            f"closed-loop rows: override inputs {override_inputs}"
            + (
                " (the paper's ideal input pressures for the push-back, §2.2, then eq. 9's lags, Fig. 9)"
                if override_inputs == PAPER_OVERRIDE_INPUTS
                else ""
            )
        )
        rms = wet_minus_dry_rms_ms(rows)
        if rms is not None:
            print(f"open loop, wet − dry against the paper's six differences: RMS {rms:.2f} ms (T_CL alone)")
        if args.param_set != "shipped":
            print(f"parameter set {args.param_set}: an alternative to the shipped one (docs/table3.md)")
        print(f"\n36 engagements in {elapsed:.2f} s")
        if args.out:
            print(f"wrote {len(written)} files to {args.out}")
    return 0
