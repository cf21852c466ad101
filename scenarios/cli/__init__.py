"""The ``dctsim`` command line: one module per command (as cantools' ``subparsers/``), assembled here.

Errors map by class, never by name: a :class:`~dctsim.errors.UserError` (a file, an option, a value that
cannot be used) is one line and exit status 2; a :class:`~dctsim.errors.RunFailure` (a run that could not
complete) is one line and exit status 1.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from dctsim.ground.errors import RunFailure, UserError
from dctsim.scenarios.cli import dbc, diag, drive, nodes, replay, run, simulate, sweep, table3
from dctsim.scenarios.cli.common import Parser
from dctsim.scenarios.transport.bus import ALLOW_REMOTE_ENV

COMMANDS = (simulate, table3, nodes, run, replay, sweep, dbc, diag, drive)


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(prog="dctsim", description="Virtual DCT synchroniser plant and TCU over CAN.")
    parser.add_argument(
        "--dbc",
        metavar="FILE",
        help="use this DBC instead of the embedded one (same message and "
        "signal names; also $DCTSIM_DBC, passed on to node processes)",
    )
    parser.add_argument(
        "--allow-remote",
        action="store_true",
        help="allow a --bus that reaches beyond this machine (udp_multicast, a socketcand or remote "
        "server on another host; also $DCTSIM_ALLOW_REMOTE=1). Off by default: dctsim talks to "
        "loopback and local interfaces only",
    )
    sub = parser.add_subparsers(dest="command", required=True, parser_class=Parser)
    for command in COMMANDS:
        command.add(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        if args.allow_remote:
            os.environ[ALLOW_REMOTE_ENV] = "1"
        if args.dbc:
            os.environ["DCTSIM_DBC"] = str(Path(args.dbc).resolve())
            from dctsim.dbc import Codec

            Codec()  # a missing or malformed DBC: one line now, before anything runs
        return int(args.func(args))
    except UserError as exc:
        print(f"dctsim: error: {exc}", file=sys.stderr)
        return 2
    except RunFailure as exc:
        print(f"dctsim: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("dctsim: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # the reader went away (`dctsim dbc | head`): stop quietly, as Unix tools do
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 141


if __name__ == "__main__":
    sys.exit(main())
