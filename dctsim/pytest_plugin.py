"""dctsim's pytest plugin (loaded by pytest through the ``pytest11`` entry point when dctsim is installed).

- the ``rig`` fixture: a factory, ``rig(clutch="wet", strategy="sleeve-override", …)`` gives a
  :class:`dctsim.Rig` (the keyword arguments are Rig's), closed when the test ends;
- ``--dctsim-keep DIR``: the bus log (``bus.asc``) and the plant trace (``trace.csv``) of every rig of a
  failing test are kept in ``DIR/<test name>/``;
- ``dctsim_max_s`` (ini option, default 60): each rig's time bound in simulated seconds, so a test that waits
  for something that never comes fails instead of running on;
- a failing test's report gets a section with the last frames of the messages its rigs saw last.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import pytest


def pytest_addoption(parser: pytest.Parser) -> None:
    group = parser.getgroup("dctsim")
    group.addoption(
        "--dctsim-keep",
        metavar="DIR",
        default=None,
        help="keep the bus log and plant trace of every dctsim rig of a failing test in DIR/<test>/",
    )
    parser.addini("dctsim_max_s", "a dctsim rig's time bound in simulated seconds (default 60)", default="60")


@pytest.fixture
def rig(request: pytest.FixtureRequest):
    """A factory of :class:`dctsim.Rig`: ``rig(**options)``; every rig made is closed after the test."""
    from dctsim import Rig

    made: list[Any] = []
    keep = request.config.getoption("--dctsim-keep")
    bound = float(request.config.getini("dctsim_max_s"))

    def make(scenario: Any = None, **options: Any) -> Any:
        options.setdefault("max_s", bound)
        ecu = options.get("ecu", "tcu")
        command = isinstance(ecu, str | list | tuple) and ecu != "tcu"
        in_process = options.get("clock") in (None, "inprocess") and not command
        options.setdefault("trace", keep is not None and in_process)  # the plant's trace is kept in process
        r = Rig(scenario, **options)
        made.append(r)
        return r

    request.node.dctsim_rigs = made
    yield make
    for r in made:
        r.__exit__(None, None, None)


@pytest.hookimpl(wrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo):
    report = yield
    rigs = getattr(item, "dctsim_rigs", None)
    if not rigs or report.when != "call" or not report.failed:
        return report
    lines = []
    for k, r in enumerate(rigs):
        for frame in r.last_frames(6):
            values = ", ".join(f"{name}={value!r}" for name, value in frame.signals.items())
            lines.append(f"rig {k} t = {frame.t * 1e3:8.1f} ms  {frame.name}: {values}")
    report.sections.append(("dctsim: the last frames", "\n".join(lines)))
    keep = item.config.getoption("--dctsim-keep")
    if keep:
        folder = Path(keep) / re.sub(r"[^\w.-]+", "_", item.nodeid)
        for k, r in enumerate(rigs):
            log = r.write_log(folder / f"rig{k}" / "bus.asc")
            if r.traced:
                from dctsim.scenarios.results.trace import write_trace

                write_trace(r.trace(), folder / f"rig{k}" / "trace.csv")
            report.sections.append(("dctsim: kept", str(log.parent)))
    return report
