"""What several test files need alike: the ``dctsim`` command, the check that a command refused its input
in one line with exit 2, and the hostile paths a user could hand it (a FIFO, a link onto a file to keep)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

DCTSIM = [sys.executable, "-m", "dctsim"]


def one_line_exit_2(args, cwd, needle, *, env=None, timeout=180):
    """Run ``dctsim args``: it must exit 2 with one stderr line naming ``needle`` and no traceback."""
    proc = subprocess.run(DCTSIM + args, capture_output=True, text=True, cwd=cwd, timeout=timeout, env=env)
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert proc.returncode == 2, (args, proc.returncode, proc.stderr)
    assert needle in proc.stderr and "Traceback" not in proc.stderr, proc.stderr
    assert len(lines) == 1, proc.stderr
    return proc


def fifo(tmp_path: Path, name: str) -> Path:
    """A FIFO at ``tmp_path / name`` (opening it for reading would block)."""
    path = tmp_path / name
    os.mkfifo(path)
    return path


def link_onto_a_keeper(tmp_path: Path, name: str, target: str) -> Path:
    """``tmp_path / name``, a symbolic link onto ``tmp_path / target``, which holds "keep me"."""
    (tmp_path / target).write_text("keep me")
    path = tmp_path / name
    path.symlink_to(tmp_path / target)
    return path
