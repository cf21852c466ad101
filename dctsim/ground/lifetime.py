"""Every process the rig starts dies with the process that started it — on every path, SIGKILL included.

The parent starts each child (bus server, nodes) with ``child_env()``, which names the parent's PID in
``DCTSIM_PARENT_PID``; the child calls :func:`die_with_parent` first thing. On Linux that asks the kernel
to SIGKILL the child when the parent dies (``prctl(PR_SET_PDEATHSIG)``): immediate, however busy the host
(a SIGTERM, handled cleanly, took over 2 s on a loaded 2-core machine), and nothing is lost that anyone
would collect — the run that would read the summaries is gone. Elsewhere a watcher thread polls the parent
and sends SIGTERM, and the node, seeing itself orphaned, ends without writing. A child whose parent is
already gone when it starts exits at once.

The death signal belongs to the parent *thread*: a runner must start its children from a thread that
outlives them (the main thread, or a pool thread that waits for its run, as every caller here does).
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import signal
import sys
import threading
import time

PARENT_ENV = "DCTSIM_PARENT_PID"
PR_SET_PDEATHSIG = 1
_parent: int | None = None  # the PID of the run that started this process, once die_with_parent ran


def child_env(**extra: str) -> dict[str, str]:
    """The environment for a child process of this one: ours, plus our PID as its parent's."""
    return {**os.environ, **extra, PARENT_ENV: str(os.getpid())}


def die_with_parent() -> None:
    """In a process the rig started: end when the parent dies (SIGKILL on Linux); exit now if it already has.
    A no-op in a process a user started (no ``DCTSIM_PARENT_PID``)."""
    global _parent
    parent = os.environ.pop(PARENT_ENV, None)  # not inherited by anything this process starts
    if not parent or not parent.isdigit():
        return
    _parent = int(parent)
    if sys.platform.startswith("linux"):
        with contextlib.suppress(OSError, AttributeError):
            ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    else:
        threading.Thread(target=_watch, args=(int(parent),), name="parent-watch", daemon=True).start()
    if os.getppid() != int(parent):  # gone before the request took effect
        os.kill(os.getpid(), signal.SIGKILL)


def worker_dies_with(parent: int) -> None:
    """Initializer of a pool worker (``ProcessPoolExecutor(initializer=…)``) started by process ``parent``:
    it dies with that process, as :func:`die_with_parent` promises for the rig's children."""
    os.environ[PARENT_ENV] = str(parent)
    die_with_parent()


def death_signal_in_child() -> None:
    """``preexec_fn`` of a child: SIGKILL it when this process dies (Linux; kept across the exec, so it holds
    for any program). Elsewhere nothing: our own nodes watch their parent themselves."""
    if sys.platform.startswith("linux"):
        with contextlib.suppress(OSError, AttributeError):
            ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)


def _watch(parent: int) -> None:
    while os.getppid() == parent:
        time.sleep(0.2)
    os.kill(os.getpid(), signal.SIGTERM)


def orphaned() -> bool:
    """The run that started this process is gone: nobody will read what it would write now."""
    return _parent is not None and os.getppid() != _parent
