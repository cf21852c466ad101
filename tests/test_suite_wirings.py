"""One suite, every wiring, chosen from the command line alone: ``tests/test_ecu_suite.py`` names no wiring,
and runs here over the bus in lockstep (``--dctsim-clock lockstep``), in real time with the SIL timing profile
(``--dctsim-clock realtime --dctsim-timing sil``; a run the host could not keep in real time is reported
invalid, not failed) and against a user's ECU written from the DBC alone (``--dctsim-ecu``), as a test
engineer runs it. In process it runs as any other test file."""

from __future__ import annotations

import shlex
import sys
from pathlib import Path

import pytest

pytest_plugins = ["pytester"]

HERE = Path(__file__).resolve().parent
SUITE = HERE / "test_ecu_suite.py"
USER_ECU = shlex.join([sys.executable, str(HERE / "clients" / "dbc_only_tcu.py"), "{bus}"])
#: the suite's tests that name their own wiring (real time, lockstep against in process) run once, in process
OWN_WIRING = "not keeps_its_own_time and not to_the_last_digit and not never_announces"


@pytest.mark.slow
@pytest.mark.parametrize(
    "options, skipped",
    [
        (["--dctsim-clock", "lockstep"], 0),
        (["--dctsim-clock", "realtime", "--dctsim-timing", "sil"], 1),  # an exact count of overrides
        (["--dctsim-ecu", USER_ECU], 4),  # the tests of our TCU's own strategies and frames
    ],
    ids=["lockstep-bus", "realtime-sil", "user-ecu"],
)
def test_the_ecu_suite_runs_in_a_wiring_chosen_on_the_command_line(pytester, options, skipped):
    result = pytester.runpytest_subprocess(str(SUITE), "-p", "no:cacheprovider", "-k", OWN_WIRING, *options)
    outcomes = result.parseoutcomes()
    assert outcomes.get("failed", 0) == 0 and outcomes.get("errors", 0) == 0, result.stdout.str()[-3000:]
    assert outcomes.get("skipped", 0) == skipped
    assert outcomes["passed"] >= 5
