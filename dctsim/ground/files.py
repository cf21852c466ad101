"""Writing files so that a crash never leaves half a file behind, and the lock that gives an output folder
to one run. Imports only the standard library: every package may use it."""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import IO

from dctsim.ground.errors import OutputError, OutputInUse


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


@contextlib.contextmanager
def atomic_file(path: Path | str, *, fsync: bool = False) -> Iterator[Path]:
    """A temporary file beside ``path`` to write whole (by any writer: a plot, a log, a table); it becomes
    ``path`` by an atomic rename when the block ends without an error, with the permissions a new file
    gets, and is removed otherwise. A reader sees the old file or the new one, never half of it."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, name = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix="".join(path.suffixes))
    os.close(fd)
    tmp = Path(name)
    try:
        yield tmp
        if fsync:
            with open(tmp, "rb") as fh:
                os.fsync(fh.fileno())
        os.chmod(tmp, file_mode())  # mkstemp makes it 0600; a result file is as readable as any other
        os.replace(tmp, path)
        if fsync:
            _sync_folder(path.parent)  # the rename itself reaches the disk (a power loss keeps the new file)
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()


def _sync_folder(folder: Path) -> None:
    try:
        fd = os.open(folder, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    except OSError:
        return  # a platform that cannot open a folder (Windows) syncs its renames itself
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def write_atomic(path: Path | str, content: str | bytes, *, fsync: bool = False) -> None:
    """Write ``content`` (text as UTF-8) to ``path`` through a temporary file and an atomic rename."""
    with atomic_file(path, fsync=fsync) as tmp:
        if isinstance(content, bytes):
            tmp.write_bytes(content)
        else:
            with open(tmp, "w", encoding="utf-8", newline="") as fh:
                fh.write(content)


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


__all__ = ["OutputError", "OutputInUse", "OutputLock", "atomic_file", "file_mode", "write_atomic"]
