"""Rigs over the bus that cost little: a lockstep rig with our TCU leaves its TCU process and its hub to
the next such rig.

Setting a rig up over the bus costs about a second — a Python process started and its imports, the hub,
the handshake — which, for a test of a 100 ms engagement, is most of its time. Inside
:func:`kept_processes` (the pytest plugin runs a whole session in it) a closing rig hands its bus session
to the next rig of the same kind (configuration and fast task period); that rig writes the TCU the scenario
to build itself afresh from (its control pipe, :mod:`scenarios.process.control`), sends ``SIM_Control``
Reset and waits for the TCU's Ready. Nothing of the previous test remains: the TCU node — state, requests,
fault log, its fault memory in RAM, faults injected — is built anew from the new scenario, the gearbox is the
new rig's own (it steps in the rig's process), and the clock starts again at tick 0. A rig with an NVM file
(``nvm=``), a user's ECU or real time starts its own processes; a session whose TCU has died, or whose rig
failed, is stopped, not kept.
"""

from __future__ import annotations

import contextlib
import shutil
from collections.abc import Iterator

from dctsim.scenarios.rig.engines import stop_session
from dctsim.scenarios.run.session import BusSession

#: the sessions kept, by (configuration, fast task period in s); None outside :func:`kept_processes`
_KEPT: dict[tuple[str, float], list[BusSession]] | None = None


def take(key: tuple[str, float]) -> BusSession | None:
    """A kept session whose TCU still runs, for a new rig; None if none (or not keeping)."""
    while _KEPT is not None and _KEPT.get(key):
        session = _KEPT[key].pop()
        proc = session.supervisor.procs.get("TCU")
        if proc is not None and proc.poll() is None:
            return session
        stop(session)  # its TCU has gone (an idle timeout, a crash): not for the next test
    return None


def give(key: tuple[str, float], session: BusSession) -> bool:
    """Keep ``session`` for the next rig of ``key``; False when not keeping (the caller stops it)."""
    if _KEPT is None:
        return False
    _KEPT.setdefault(key, []).append(session)
    return True


def keeping() -> bool:
    return _KEPT is not None


def stop(session: BusSession) -> list[str]:
    """Stop a session's TCU and its bus; remove its folder. What went wrong."""
    errors = stop_session(session)
    shutil.rmtree(session.out, ignore_errors=True)
    return errors


@contextlib.contextmanager
def kept_processes() -> Iterator[None]:
    """Within: lockstep rigs with our TCU reuse each other's processes (see the module); on leaving, every
    kept process is stopped."""
    global _KEPT
    outer = _KEPT
    _KEPT = {} if outer is None else outer
    try:
        yield
    finally:
        if outer is None:
            kept, _KEPT = _KEPT, None
            for sessions in kept.values():
                for session in sessions:
                    stop(session)
