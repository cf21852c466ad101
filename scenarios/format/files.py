"""Files: reading TOML with one-line errors, writing so that a crash never leaves half a file behind, and
the lock that gives an output folder to one run."""

from __future__ import annotations

import os
import tempfile
import tomllib
from pathlib import Path
from typing import IO

from dctsim.errors import UserError
from dctsim.inputs import read_text_bounded


def file_mode() -> int:
    """The permissions open() gives a new file under the process's umask now (read from /proc on Linux:
    setting the umask to read it would race other threads)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return 0o666 & ~int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    umask = os.umask(0o022)
    os.umask(umask)
    return 0o666 & ~umask


def read_toml(path: Path, error: type[Exception], what: str) -> dict:
    """The TOML document at ``path``; a missing, unreadable, oversized or malformed file raises ``error``
    naming it."""
    text = read_text_bounded(Path(path), error, what)
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{path}: TOML syntax error: {exc}") from None
    except RecursionError:
        raise error(f"{path}: TOML nested too deeply") from None


def write_atomic(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file in the same directory and an atomic rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="") as fh:
            fh.write(text)
        os.chmod(tmp, file_mode())  # mkstemp makes it 0600; a result file is as readable as any other
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


class OutputError(UserError, RuntimeError):
    """An output folder a run cannot use: not writable, or held by another run."""


class OutputInUse(OutputError):
    """An output folder another run holds."""


class OutputLock:
    """Holds ``folder`` for one run: a lock on ``folder/.dctsim.lock`` (flock, so the kernel releases it when
    the run dies, SIGKILL included). A second run on the same folder raises :class:`OutputInUse`. POSIX
    only; elsewhere no lock is taken."""

    NAME = ".dctsim.lock"

    def __init__(self, folder: Path):
        self.path = Path(folder) / self.NAME
        self._fh: IO[str] | None = None
        try:
            import fcntl
        except ImportError:  # Windows
            return
        fh = open(self.path, "a+", encoding="utf-8")  # noqa: SIM115 (held until release)
        try:
            fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            fh.seek(0)
            holder = fh.read().strip()
            fh.close()
            raise OutputInUse(
                f"{folder}: in use by another run{f' (pid {holder})' if holder else ''}; give another --out"
            ) from None
        fh.seek(0)
        fh.truncate()
        fh.write(str(os.getpid()))
        fh.flush()
        self._fh = fh

    def release(self) -> None:
        if self._fh is not None:
            self._fh.truncate(0)
            self._fh.close()  # closing the file releases the lock
            self._fh = None
