"""Rigs over the bus that cost little: in lockstep with our TCU a rig hands its TCU process and hub on to the
next rig (``kept_processes``, the pytest plugin's default for a session), which resets the TCU — and nothing
of the previous test remains."""

from __future__ import annotations

import os
import signal

import pytest

import dctsim
from dctsim.ecu.diag import dtc as d
from dctsim.scenarios.rig import kept


@pytest.fixture(autouse=True)
def own_session():
    """These tests open kept sessions of their own (the plugin keeps one for the whole pytest session)."""
    saved, kept._KEPT = kept._KEPT, None
    yield
    kept._KEPT = saved


def _tcu_pid(rig) -> int:
    return rig.engine.supervisor.procs["TCU"].pid


def _engage(rig, ms=150):
    rig.step(20)
    rig.send("VEH_ShiftRequest", SyncRequest="Engage")
    rig.step(ms)


def _fresh(**options):
    """The frames of an engagement on a rig of its own processes (outside any kept session)."""
    saved, kept._KEPT = kept._KEPT, None
    try:
        with dctsim.Rig(clock="lockstep", **options) as rig:
            _engage(rig)
            return rig.raw_frames()
    finally:
        kept._KEPT = saved


@pytest.mark.slow
def test_the_next_rig_takes_the_tcu_process_over_and_nothing_of_the_previous_test_remains():
    """The first test leaves a fault injected, a SafeState, a confirmed DTC; the next rig, on the same TCU
    process, sees exactly the frames a rig of its own processes sees, and an empty fault memory."""
    with dctsim.kept_processes():
        with dctsim.Rig(clock="lockstep", strategy="open-loop") as first:
            first.inject("stuck", "GBX_SleevePosition", signal="SleevePosition")
            _engage(first)
            assert first.signal("TCU_SyncStatus.SyncState") == "SafeState"
            listed = first.diag.get_dtc_by_status_mask(d.CONFIRMED).service_data.dtcs
            assert [x.id for x in listed] == [d.BY_FAULT["SleevePositionStuck"].number]
            pid = _tcu_pid(first)
        with dctsim.Rig(clock="lockstep", strategy="sleeve-override", alignment=0.75) as second:
            assert _tcu_pid(second) == pid  # the same process, reset
            _engage(second)
            assert second.signal("TCU_SyncStatus.SyncState") == "Engaged"
            frames = second.raw_frames()
            assert second.diag.get_dtc_by_status_mask(d.CONFIRMED).service_data.dtcs == []
    assert frames == _fresh(strategy="sleeve-override", alignment=0.75)


@pytest.mark.slow
def test_a_rig_closed_before_its_first_tick_hands_on_a_tcu_the_next_rig_resets_all_the_same():
    """The TCU then still waits for its first tick; a Reset there builds it afresh too (it ran the closed
    rig's strategy)."""
    with dctsim.kept_processes():
        dctsim.Rig(clock="lockstep", strategy="sleeve-override").close()
        with dctsim.Rig(clock="lockstep", strategy="excitation-trigger") as rig:
            rig.step(20)
            assert rig.signal("TCU_SyncStatus.Strategy") == "ExcitationTrigger"


@pytest.mark.slow
def test_a_kept_tcu_that_died_is_replaced_and_a_rig_with_an_nvm_file_keeps_its_own(tmp_path):
    with dctsim.kept_processes():
        with dctsim.Rig(clock="lockstep") as first:
            _engage(first, 10)
            tcu = first.engine.supervisor.procs["TCU"]
            pid = tcu.pid
        os.kill(pid, signal.SIGKILL)  # between tests: a kept process that is gone is not handed on
        tcu.wait(10)
        with dctsim.Rig(clock="lockstep") as second:
            assert _tcu_pid(second) != pid
            _engage(second)
            assert second.signal("TCU_SyncStatus.SyncState") == "Engaged"
            pid = _tcu_pid(second)
        with dctsim.Rig(clock="lockstep", nvm=tmp_path / "nvm.json") as own:
            assert _tcu_pid(own) != pid  # its fault memory is a file: a TCU of its own, stopped at close
            _engage(own, 10)
            own_pid = _tcu_pid(own)
        with pytest.raises(ProcessLookupError):
            os.kill(own_pid, 0)
        processes = [s.supervisor.procs["TCU"] for sessions in kept._KEPT.values() for s in sessions]
        assert [p.pid for p in processes] == [pid]
    assert processes[0].poll() is not None  # leaving the session stops what it kept
