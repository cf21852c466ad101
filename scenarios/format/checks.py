"""The checks every field of a scenario file goes through: one-line errors naming the file and the field."""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import NoReturn

from dctsim.ground.errors import ScenarioError

_NAME = re.compile(r"[A-Za-z0-9_.-]+")


def fail(path: Path | str, where: str, message: str) -> NoReturn:
    raise ScenarioError(f"{path}: {where}: {message}" if where else f"{path}: {message}")


def field(where: str, key: str) -> str:
    """The field ``key`` of the table at ``where`` (a key alone at the top)."""
    return f"{where}.{key}" if where else key


def take(table: dict, key: str, kind, path, where, default=None, check=None):
    if key not in table:
        return default
    value = table[key]
    kinds = kind if isinstance(kind, tuple) else (kind,)
    if float in kinds and isinstance(value, int) and not isinstance(value, bool):
        value = float(value)
    if not isinstance(value, kinds) or (isinstance(value, bool) and bool not in kinds):
        names = " or ".join(k.__name__ for k in kinds)
        fail(path, field(where, key), f"expected {names}, got {type(value).__name__} {value!r}")
    if check is not None:
        problem = check(value)
        if problem:
            fail(path, field(where, key), problem)
    return value


def known(table: dict, keys: set, path, where):
    for key in table:
        if key not in keys:
            fail(path, field(where, key), f"unknown field (known: {', '.join(sorted(keys))})")


def plain_name(value: str) -> str | None:
    """A run's name names its output folder (``dctsim-out/NAME``): letters, digits, ``.``, ``_``, ``-``; not
    a path (no ``/``, ``..`` or leading dot), at most 100 characters."""
    if not value or len(value) > 100 or value.startswith(".") or not _NAME.fullmatch(value):
        return f"{value!r} is not a plain name (letters, digits, '.', '_', '-'; not a path)"
    return None


def name_of_file(path: Path) -> str:
    """The name a file without ``name = …`` runs under: its stem, made plain (other characters → ``_``)."""
    return re.sub(r"[^A-Za-z0-9_.-]", "_", Path(path).stem).lstrip(".")[:100] or "unnamed"


def nonneg(value):
    return None if value >= 0 else "must be ≥ 0"


def one_of(options):
    return lambda v: None if v in options else f"{v!r} is not one of {', '.join(options)}"


def listed(raw: dict, key: str, check, path: Path) -> tuple[str, ...]:
    """``expect.KEY``: a list of names, each passing ``check``."""
    values = take(raw, key, list, path, "expect")
    for value in values:
        take({key: value}, key, str, path, "expect", check=check)
    return tuple(values)


def section(doc, key, path):
    body = doc.get(key, {})
    if not isinstance(body, dict):
        fail(path, key, "expected a [table]")
    return body


def within(low: float, high: float):
    def check(v: float) -> str | None:
        return None if math.isfinite(v) and low <= v <= high else f"{v!r} is not within {low:g} … {high:g}"

    return check
