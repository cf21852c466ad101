"""DBC files parsed once: cantools' database of a file's text, kept for that text.

Parsing the embedded DBC takes ≈ 13 ms; every codec made in a process (a batch drive sequence's, each
sweep worker's run) would pay it again. The database is only read; each codec keeps its own caches.
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Any

import cantools

#: by (resolved path, the file's SHA-256): the bytes, not the time stamp, whose granularity is coarser than
#: a test that rewrites a file
_DATABASES: dict[tuple[str, str], Any] = {}


def load_database(path: Path):
    """cantools' database of the DBC file ``path`` (strict), parsed once for the file's contents. Raises what
    ``cantools.database.load_file`` raises (and OSError if the file cannot be read)."""
    key = (str(path.resolve()), hashlib.sha256(path.read_bytes()).hexdigest())
    db = _DATABASES.get(key)
    if db is None:
        db = cantools.database.load_file(str(path), strict=True)
        if len(_DATABASES) > 16:
            _DATABASES.clear()
        _DATABASES[key] = db
    return db
