"""Reading an input file a user names (scenario, parameters, calibration, sweep spec, DBC, recording): a
regular file of bounded size, or a one-line error — never a hang on a device, a FIFO or a file of gigabytes;
TOML read with one-line errors too. Imports only the standard library: every package may use it."""

from __future__ import annotations

import os
import stat
import tomllib
from pathlib import Path
from typing import Any

#: an input file is a few kB (a DBC a few hundred); anything this big is not one
MAX_INPUT_BYTES = 4 * 1024 * 1024


def check_regular_file(path: Path | str, error: type[Exception], what: str) -> os.stat_result:
    """Raise ``error`` naming ``path`` unless it is a regular file (of any size: a recording may be big); its
    stat."""
    try:
        info = os.stat(path)
    except FileNotFoundError:
        raise error(f"{path}: {what} file not found") from None
    except OSError as exc:
        raise error(f"{path}: cannot read: {exc.strerror or exc}") from None
    if not stat.S_ISREG(info.st_mode):
        raise error(f"{path}: not a regular file")
    return info


def check_input_file(path: Path | str, error: type[Exception], what: str) -> None:
    """Raise ``error`` naming ``path`` unless it is a regular file of at most MAX_INPUT_BYTES."""
    info = check_regular_file(path, error, what)
    if info.st_size > MAX_INPUT_BYTES:
        raise error(f"{path}: {info.st_size} bytes, more than a {what} file can be ({MAX_INPUT_BYTES})")


def read_text_bounded(path: Path | str, error: type[Exception], what: str) -> str:
    """The text of the input file at ``path`` (see :func:`check_input_file`); ``error`` if it cannot be
    read as UTF-8 text."""
    check_input_file(path, error, what)
    try:
        with open(path, encoding="utf-8") as fh:
            text = fh.read(MAX_INPUT_BYTES + 1)
    except (OSError, UnicodeDecodeError) as exc:
        raise error(f"{path}: cannot read: {exc}") from None
    if len(text) > MAX_INPUT_BYTES:
        raise error(f"{path}: more than a {what} file can be ({MAX_INPUT_BYTES} bytes)")
    return text


def parse_toml(text: str, where: Path | str, error: type[Exception]) -> dict[str, Any]:
    """``text`` as a TOML document; malformed or too deeply nested raises ``error`` naming ``where``."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{where}: TOML syntax error: {exc}") from None
    except RecursionError:
        raise error(f"{where}: TOML nested too deeply") from None


def read_toml(path: Path | str, error: type[Exception], what: str) -> dict[str, Any]:
    """The TOML document at ``path``; a missing, unreadable, oversized or malformed file raises ``error``
    naming it."""
    return parse_toml(read_text_bounded(path, error, what), path, error)
