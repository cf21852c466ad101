"""What every ``dctsim`` command shares: the parser that reports a usage mistake in one line, the option
types, and the parsing of ``KEY=VALUE`` overrides (the only place they are parsed)."""

from __future__ import annotations

import argparse
import os
import sys
import tomllib
from collections.abc import Iterable
from typing import NoReturn

from dctsim.ground.errors import UsageError
from dctsim.scenarios.format.spec import Value


class Parser(argparse.ArgumentParser):
    """argparse, but a usage mistake is one line (``dctsim …: error: …``, exit 2), not a usage dump."""

    def error(self, message: str) -> NoReturn:
        print(f"{self.prog}: error: {message} (see {self.prog} --help)", file=sys.stderr)
        sys.exit(2)


def alignment(text: str) -> float:
    """``--alignment F``: θ_H/δ in [0, 1)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not 0.0 <= value < 1.0:
        raise argparse.ArgumentTypeError(f"{text} is outside [0, 1): F = θ_H/δ (0.5 is tip-on-tip)")
    return value


def check_suffix(path: str | None, suffix: str, option: str) -> None:
    if path is not None and not path.lower().endswith(suffix):
        raise UsageError(f"{option} {path}: expected a {suffix} file")


def parse_value(raw: str) -> Value:
    """A value as TOML reads it (``16``, ``0.5``, ``true``, ``"B"``), else a number, else the bare word."""
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        try:
            return float(raw)
        except ValueError:
            return raw  # bare words such as B or wet
    if isinstance(value, (int, float, str, bool)):
        return value
    return raw


def assignments(items: Iterable[str], option: str) -> dict[str, Value]:
    """``KEY=VALUE`` items (``--set``, ``--cal``) as a mapping of key → typed value, in order."""
    out: dict[str, Value] = {}
    for item in items:
        key, sep, raw = item.partition("=")
        if not sep or not key.strip():
            raise UsageError(f"{option} {item}: expected KEY=VALUE (e.g. section.key=value)")
        out[key.strip()] = parse_value(raw.strip())
    return out


def bus_default(args: argparse.Namespace) -> str:
    """``--bus``, else ``$DCTSIM_BUS``."""
    bus = args.bus or os.environ.get("DCTSIM_BUS")
    if not bus:
        raise UsageError(
            "no bus: give --bus (e.g. the ws://127.0.0.1:PORT/ that `dctsim bus` prints, "
            "or socketcan:vcan0) or set DCTSIM_BUS"
        )
    return str(bus)


def plant_options(p: argparse.ArgumentParser) -> None:
    """``--params``, ``--set``, ``--calibration``."""
    p.add_argument("--params", metavar="FILE", help="plant parameter file (TOML); default: embedded set")
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override one parameter, e.g. hydraulics.supply_bar=16 (repeatable)",
    )
    p.add_argument("--calibration", metavar="FILE", help="TCU calibration file (TOML); default: embedded")
