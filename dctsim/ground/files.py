"""Writing files so that a crash never leaves half a file behind, and the lock that gives an output folder
to one run. Imports only the standard library: every package may use it."""

from __future__ import annotations

import contextlib
import errno
import os
import stat
import tempfile
from collections.abc import Iterator
from pathlib import Path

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
    try:
        info = os.lstat(path)
    except FileNotFoundError:
        pass
    else:  # a FIFO, a device, a folder would be replaced by the rename (a link is replaced, not followed)
        if not (stat.S_ISREG(info.st_mode) or stat.S_ISLNK(info.st_mode)):
            raise OutputError(f"{path}: not a regular file; a run writes only regular files")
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


def open_regular(path: Path, flags: int = os.O_RDWR | os.O_CREAT) -> int:
    """A descriptor of ``path`` for writing, never through a symbolic link (``O_NOFOLLOW``) and never on a
    FIFO, a device or ``/proc``: :class:`OutputError` in one line for what is no regular file."""
    try:
        fd = os.open(path, flags | os.O_NOFOLLOW | os.O_NONBLOCK | os.O_CLOEXEC, 0o666)
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            raise OutputError(f"{path}: a symbolic link; a run writes no file through a link") from None
        raise OutputError(f"{path}: cannot write there: {exc.strerror or exc}") from None
    if not stat.S_ISREG(os.fstat(fd).st_mode):
        os.close(fd)
        raise OutputError(f"{path}: not a regular file; a run writes only regular files")
    return fd


def _flock(fd: int) -> bool:
    """An exclusive lock on ``fd``, released by the kernel when the process dies (SIGKILL too); False when
    another process holds it. Where there is no flock (Windows), True."""
    try:
        import fcntl
    except ImportError:
        return True
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        return False
    return True


class OutputLock:
    """Holds ``folder`` for one run: a lock on ``folder/.dctsim.lock`` (flock, so the kernel releases it when
    the run dies, SIGKILL included). A second run on the same folder raises :class:`OutputInUse`. The folder
    must be a folder (not a link to one) and the lock file a regular file: a link planted as
    ``.dctsim.lock`` is refused, never truncated through."""

    NAME = ".dctsim.lock"

    def __init__(self, folder: Path):
        folder = Path(folder)
        if folder.is_symlink() or not folder.is_dir():
            raise OutputError(f"{folder}: not a folder (a link or a file); give an output folder")
        self.path = folder / self.NAME
        self._fd: int | None = None
        fd = open_regular(self.path)
        if not _flock(fd):
            holder = os.pread(fd, 32, 0).decode("ascii", "replace").strip()
            os.close(fd)
            raise OutputInUse(
                f"{folder}: in use by another run{f' (pid {holder})' if holder else ''}; give another --out"
            )
        os.ftruncate(fd, 0)
        os.pwrite(fd, str(os.getpid()).encode(), 0)
        self._fd = fd

    def release(self) -> None:
        if self._fd is not None:
            os.ftruncate(self._fd, 0)
            os.close(self._fd)  # closing the file releases the lock
            self._fd = None


class FileLock:
    """Holds one file a run writes (its bus log, an export) for that run: flock on the file itself, opened
    without following a link and without truncating it. A second run writing the same file raises
    :class:`OutputInUse` before it has touched it; a link, a FIFO or a device is :class:`OutputError`."""

    def __init__(self, path: Path | str):
        self.path = Path(path)
        self.created = not os.path.lexists(self.path)
        fd = open_regular(self.path)
        if not _flock(fd):
            os.close(fd)
            raise OutputInUse(f"{self.path}: being written by another run; give another file")
        self._fd: int | None = fd

    def release(self) -> None:
        """Let the file go; one this lock made and nothing wrote (a run that failed first) is removed."""
        if self._fd is None:
            return
        with contextlib.suppress(OSError):
            if self.created and os.fstat(self._fd).st_size == 0:
                os.unlink(self.path)
        os.close(self._fd)
        self._fd = None


__all__ = [
    "FileLock",
    "OutputError",
    "OutputInUse",
    "OutputLock",
    "atomic_file",
    "file_mode",
    "open_regular",
    "write_atomic",
]
