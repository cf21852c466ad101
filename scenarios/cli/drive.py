"""``dctsim drive``: the short form of ``dctsim run`` for the whole gearbox — a shipped drive by name (or a
gearbox scenario file), its clutch and each rail's strategy on the command line, in batch by default; the
shifts, each rail's engagements with their phases, the faults, the verdict, and a plot of rail travel,
shaft speeds, gears and solenoids."""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path
from typing import Any

from dctsim.dbc.layout import RAILS
from dctsim.ecu.strategies import STRATEGIES
from dctsim.ground.errors import UsageError
from dctsim.scenarios.cli.run import run_options, run_scenario
from dctsim.scenarios.format.scenario import SCENARIO_DIR, Scenario, load_scenario

#: the shipped drives of the whole gearbox, by name
DRIVES = SCENARIO_DIR / "drive"


def shipped_drives() -> list[str]:
    return sorted(p.stem for p in DRIVES.glob("*.toml"))


def add(sub: Any) -> None:
    d = sub.add_parser(
        "drive", help="a drive of the whole gearbox (four rails, pre-selection): dctsim run's short form"
    )
    d.add_argument(
        "sequence",
        metavar="DRIVE",
        help=f"a shipped drive ({', '.join(shipped_drives())}) or a whole-gearbox scenario file (.toml)",
    )
    d.add_argument("--clutch", choices=("wet", "dry"), default=None, help="default: the drive's (wet)")
    d.add_argument(
        "--strategy",
        action="append",
        metavar="RAIL=NAME",
        help="a rail's synchroniser strategy, e.g. 2/4=sleeve-override (repeatable; default the drive's, "
        "open-loop)",
    )
    d.add_argument("--plot", metavar="FILE.png", help="plot rail travel, shaft speeds, gears, solenoids")
    run_options(d, clock_default="batch")
    d.set_defaults(func=run)


def drive_scenario(name: str) -> Scenario:
    """A shipped drive by name, or a scenario file of the whole gearbox."""
    if name in shipped_drives():
        return load_scenario(DRIVES / f"{name}.toml")
    if name.endswith(".toml") or Path(name).exists():
        sc = load_scenario(name)
        if not sc.gearbox:
            raise UsageError(
                f"{name}: a single synchroniser's scenario (dctsim run it; a drive has [gearbox])"
            )
        return sc
    raise UsageError(
        f"drive {name!r}: no such drive (there are {', '.join(shipped_drives())}; or a .toml file)"
    )


def strategies_of(assignments: list[str] | None) -> dict[str, str]:
    """``["2/4=sleeve-override", …]`` → rail → strategy."""
    out = {}
    for text in assignments or ():
        rail, _, strategy = text.partition("=")
        if rail not in RAILS:
            raise UsageError(f"--strategy {text!r}: no rail {rail!r} (the rails are {', '.join(RAILS)})")
        if strategy not in STRATEGIES:
            raise UsageError(f"--strategy {text!r}: the strategies are {', '.join(STRATEGIES)}")
        out[rail] = strategy
    return out


def run(args: argparse.Namespace) -> int:
    from dataclasses import replace

    if args.plot and not args.plot.lower().endswith(".png"):
        raise UsageError(f"--plot {args.plot}: a .png file")
    sc = drive_scenario(args.sequence)
    if args.clutch:
        sc = sc.with_(clutch=args.clutch)
    strategies = strategies_of(args.strategy)
    if strategies:
        assert sc.drive is not None  # a gearbox scenario has its drive
        sc = sc.with_(drive=replace(sc.drive, strategies={**sc.drive.strategies, **strategies}))
    if args.clock == "realtime" and args.timing is None:
        sc = sc.with_(timing="sil")  # three processes on a desktop OS: the tolerant input timeouts
    if not args.plot:
        return run_scenario(sc, args)
    with tempfile.TemporaryDirectory(prefix="dctsim-drive-") as tmp:
        if args.out is None and args.log is None:
            args.out = tmp  # the plot is drawn from the run's bus log
        status = run_scenario(sc, args)
        from dctsim.scenarios.reports.drive_plot import plot_drive

        log = Path(args.log) if args.log else Path(args.out) / "bus.log"
        title = f"{sc.name} (whole gearbox, {sc.clutch} clutch, {args.clock})"
        print(f"plot: {plot_drive(log, Path(args.plot), title)}")
        return status
