"""Start-up over the bus: its waits scale with the host's load, and a wait that ends names what did not
come up, in one line."""

from __future__ import annotations

import os
import sys

import can
import pytest

from dctsim.dbc import Codec
from dctsim.ground.errors import RunError
from dctsim.scenarios.run.buslog import BusLog
from dctsim.scenarios.run.supervisor import LocalBusServer, Supervisor, startup_timeout
from dctsim.scenarios.run.timemaster import TimeMaster


@pytest.mark.parametrize("load, factor", [(0.5, 1.0), (2.0, 1.0), (8.0, 4.0), (100.0, 10.0)])
def test_a_start_up_wait_scales_with_the_load_per_core_from_1_to_10_times(monkeypatch, load, factor):
    monkeypatch.setattr(os, "getloadavg", lambda: (load, 0.0, 0.0))
    monkeypatch.setattr(os, "cpu_count", lambda: 2)
    assert startup_timeout(20.0) == pytest.approx(20.0 * factor)


def test_a_bus_server_that_never_answers_is_one_line_at_its_deadline(monkeypatch, tmp_path):
    """Its line is waited for until the deadline, not by a read that could wait for ever."""
    silent = tmp_path / "silent"
    silent.write_text("#!/bin/sh\nexec sleep 5\n")
    silent.chmod(0o755)
    monkeypatch.setattr(sys, "executable", str(silent))  # the server's command: a program that says nothing
    with pytest.raises(RunError, match=r"^the local bus server did not start: no answer within 0\.3 s$"):
        LocalBusServer(timeout_s=0.3)


def test_nodes_that_do_not_announce_themselves_are_named(tmp_path):
    codec = Codec()
    bus = can.Bus(interface="virtual", channel="startup-test", receive_own_messages=False)
    try:
        supervisor = Supervisor(tmp_path, ("GBX", "TCU"), set())
        master = TimeMaster(bus, codec, BusLog(None, codec), supervisor, clock="lockstep")
        with pytest.raises(RunError, match=r"^GBX, TCU did not announce itself \(Ready\) within 0\.6 s"):
            master.wait_ready(0.6)
    finally:
        bus.shutdown()
