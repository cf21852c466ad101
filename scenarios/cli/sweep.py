"""``dctsim sweep``: grids and Monte Carlo draws of engagements on a process pool or Dask."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from dctsim.ground.errors import UsageError


def add(sub: Any) -> None:
    sw = sub.add_parser("sweep", help="grids and Monte Carlo draws of engagements on a process pool or Dask")
    sw.add_argument("spec", metavar="SPEC.toml")
    sw.add_argument("--workers", type=int, default=None, help="local worker processes (default: all cores)")
    sw.add_argument("--scheduler", metavar="ADDRESS", help="a Dask scheduler, e.g. tcp://127.0.0.1:8786")
    sw.add_argument("--allow-remote", action="store_true", help="allow a non-loopback --scheduler")
    sw.add_argument(
        "--connect-timeout",
        type=float,
        default=10.0,
        metavar="S",
        help="give up on an unreachable --scheduler after S seconds (default 10)",
    )
    sw.add_argument("--out", metavar="DIR", help="table, summary, plots (default dctsim-out/sweep-NAME)")
    sw.add_argument(
        "--fresh", action="store_true", help="discard the rows of an interrupted run instead of resuming"
    )
    sw.add_argument("--no-plots", action="store_true")
    sw.add_argument("--json", action="store_true")
    sw.add_argument("--quiet", action="store_true")
    sw.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from dctsim.scenarios.reports.progress import Progress
    from dctsim.scenarios.reports.text import format_summary
    from dctsim.scenarios.studies.sweep import PARTIAL, load_spec, read_rows, run_sweep

    spec = load_spec(args.spec)
    out = Path(args.out or Path("dctsim-out") / f"sweep-{spec.name}")
    if args.workers is not None and args.workers < 1:
        raise UsageError(f"--workers {args.workers}: must be ≥ 1")
    if not args.connect_timeout > 0:
        raise UsageError(f"--connect-timeout {args.connect_timeout}: must be > 0 seconds")
    bar = Progress("sweep", "engagements", enabled=not args.quiet)

    def started(workers: int) -> None:
        if not args.quiet:
            where = (
                f"Dask scheduler {args.scheduler} ({workers} workers)"
                if args.scheduler
                else f"{workers} local workers"
            )
            print(
                f"[sweep] {spec.name}: {spec.rows} engagements on {where} → {out}",
                file=sys.stderr,
                flush=True,
            )
        bar.start()

    try:
        try:
            result = run_sweep(
                spec,
                out,
                workers=args.workers,
                scheduler=args.scheduler,
                allow_remote=args.allow_remote,
                connect_timeout_s=args.connect_timeout,
                fresh=args.fresh,
                on_start=started,
                on_progress=bar,
            )
        finally:
            bar.close()
    except KeyboardInterrupt:
        kept = len(read_rows(out / PARTIAL)) if (out / PARTIAL).exists() else 0
        print(
            f"dctsim sweep: interrupted; {kept} finished engagements kept in {out / PARTIAL}; run the same "
            f"command again to resume",
            file=sys.stderr,
        )
        return 130
    if not args.no_plots:
        from dctsim.scenarios.reports.sweep_plots import plot_sweep

        result.files += plot_sweep(result, out)
    if args.json:
        print(json.dumps(result.to_json(), indent=2))
    else:
        print(format_summary(result.summary))
        if result.sensitivity:
            print("\nsensitivity (ms of mean duration per +1 σ):")
            for s in result.sensitivity:
                print(f"  {s['strategy']:18s} {s['parameter']:36s} {s['ms_per_sd']:+8.3f}")
        rate = result.rate
        lost = f", {result.workers_lost} lost during the sweep" if result.workers_lost else ""
        print(
            f"\n{len(result.rows)} engagements ({result.resumed} resumed) in {result.wall_s:.1f} s "
            f"({rate:.0f}/s on {result.workers} workers{lost}); wrote "
            f"{', '.join(p.name for p in result.files)} to {out}"
        )
    return 0
