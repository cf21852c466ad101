"""``dctsim simulate``: one engagement, plant and TCU in one process (batch)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from dctsim.ecu import STRATEGIES, load_calibration
from dctsim.ground.errors import UsageError
from dctsim.plant import load_params
from dctsim.plant.params import OVERRIDE_INPUTS
from dctsim.scenarios.cli.common import alignment, assignments, check_suffix, plant_options
from dctsim.scenarios.results.trace import check_trace_path, write_trace
from dctsim.scenarios.run import batch


def add(sub: Any) -> None:
    s = sub.add_parser("simulate", help="one engagement, plant and TCU in one process")
    s.add_argument(
        "--clutch", choices=("wet", "dry"), default=None, help="embedded parameter set (default wet)"
    )
    s.add_argument("--shift", choices=("up", "down"), default="up")
    s.add_argument("--alignment", type=alignment, default=0.25, metavar="F", help="θ_H/δ in [0, 1)")
    s.add_argument("--strategy", choices=STRATEGIES, default="open-loop")
    plant_options(s)
    s.add_argument("--json", action="store_true", help="print one JSON object")
    s.add_argument(
        "--trace", metavar="FILE.csv", help="write the plant's internal trace (.csv, .parquet, .mf4)"
    )
    s.add_argument("--plot", metavar="FILE.png", help="plot travel, slip and pressures")
    s.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from dctsim.scenarios.reports.plots import plot_engagement

    if args.clutch is None and args.params is None:
        args.clutch = "wet"
    if args.trace:
        check_trace_path(args.trace)
    check_suffix(args.plot, ".png", "--plot")
    params = load_params(
        args.params,
        assignments(args.set, "--set"),
        clutch=None if args.params else args.clutch,
        source="--set",
    )
    if args.params and args.clutch and ("wet" if params.clutch_wet else "dry") != args.clutch:
        raise UsageError(
            f"--params {args.params}: drag.clutch says {'wet' if params.clutch_wet else 'dry'}, "
            f"--clutch says {args.clutch}"
        )
    cal = load_calibration(args.calibration)
    want_trace = bool(args.trace or args.plot)
    result = batch.run_engagement(params, args.shift, args.alignment, args.strategy, cal, trace=want_trace)
    if args.trace:
        assert result.trace is not None
        write_trace(result.trace, Path(args.trace))
    if args.plot:
        plot_engagement(result, Path(args.plot))
    if args.json:  # the engagement record, as `dctsim run --json` gives it: the same keys
        print(json.dumps(result.to_json(), indent=2))
    else:
        print(
            f"{result.clutch} clutch, {result.shift}-shift, alignment θ_H = {result.alignment:g}·δ, "
            f"strategy {result.strategy}"
        )
        sets = f" with {len(args.set)} --set" if args.set else ""
        print(f"  parameters    {args.params or f'embedded {result.clutch} set'}{sets}")
        print(f"  calibration   {args.calibration or 'embedded (ecu/calibration.toml)'}")
        if result.engaged:
            print(f"engaged in {result.duration_ms:.2f} ms (from the Engage request)")
        else:
            print(f"NOT engaged: TCU state {result.sync_state}, fault {result.fault_code}")
        for key, value in result.phases.items():
            print(f"  {key:13s} {'—' if value is None else f'{value:8.2f} ms'}")
        print(f"  overrides     {result.overrides}")
        if result.overrides:
            inputs = OVERRIDE_INPUTS[int(params.override_inputs)]
            print(
                f"  override inputs {inputs}"
                + (
                    " (Table 3 runs ideal-push-back: --set hydraulics.override_inputs=ideal-push-back)"
                    if inputs == "solenoid"
                    else ""
                )
            )
        if result.slip_at_hub_contact_rad_s is not None:
            print(f"  slip at hub contact {result.slip_at_hub_contact_rad_s:+.2f} rad/s")
        if result.clash_energy_J is not None:
            print(f"  clash at the interlock {result.clash_energy_J * 1e3:.2f} mJ (½·I·s² it zeroed)")
        for path in (args.trace, args.plot):
            if path:
                print(f"wrote {path}")
    return 0 if result.engaged else 1
