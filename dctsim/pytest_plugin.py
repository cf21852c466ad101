"""dctsim's pytest plugin (loaded by pytest through the ``pytest11`` entry point when dctsim is installed).

- the ``rig`` fixture: a factory, ``rig(clutch="wet", strategy="sleeve-override", …)`` gives a
  :class:`dctsim.Rig` (the keyword arguments are Rig's), closed when the test ends;
- ``--dctsim-keep DIR``: the bus log (``bus.asc``) and the plant trace (``trace.csv``) of every rig of a
  failing test are kept in ``DIR/<test name>/``;
- ``dctsim_max_s`` (ini option, default 60): each rig's time bound in simulated seconds, so a test that waits
  for something that never comes fails instead of running on;
- the wiring of a whole run, for every rig a test makes without saying otherwise (a test's own ``clock=``,
  ``timing=`` or ``ecu=`` wins): ``--dctsim-clock inprocess|lockstep|realtime``, ``--dctsim-timing
  production|sil``, ``--dctsim-ecu "CMD {bus}"`` (a user's ECU, split as a shell would), each also an ini key
  (``dctsim_clock``, ``dctsim_timing``, ``dctsim_ecu``); ``dctsim_ecu_ready_s`` (ini, default 20): how long
  that ECU has to announce itself in lockstep. A test marked ``dctsim_own_tcu`` (it tests what dctsim's own
  TCU does) is skipped when the run's ECU is another, one marked ``dctsim_deterministic`` (an exact count, a
  margin of a millisecond) when the run's clock is real time;
- lockstep rigs with dctsim's TCU keep their processes for the session: a rig's TCU process and bus go on
  to the next test's rig, which resets them (nothing of the previous test remains,
  :mod:`dctsim.scenarios.rig.kept`) — a set-up of milliseconds instead of a second; ``--dctsim-fresh`` (ini
  ``dctsim_fresh = true``) starts every rig's own;
- a test whose real-time rig could not keep real time (:attr:`dctsim.Rig.invalid`) is reported INVALID —
  its own status (``I``, "invalid" in the summary line), counted as a failure for the exit status, its
  text saying why, whether its assertions held or not: what the ECU did then is not the ECU's;
- a failing test's report gets a section with the last frames of the messages its rigs saw last, in its
  failure text too (so JUnit XML, ``--junitxml``, carries them beside the failed wait's signal history);
  with pytest-html (``--html``), each rig's plot of the signals it waited on and its bus log are attached.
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
    for name, choices, what in (
        ("clock", "inprocess|lockstep|realtime", "the clock of every rig"),
        ("timing", "production|sil", "the TCU's and gearbox's timing profile of every rig"),
        ("ecu", "CMD", "a user's ECU for every rig: a command, {bus} the bus URL"),
    ):
        group.addoption(f"--dctsim-{name}", metavar=choices, help=f"{what} (ini: dctsim_{name})")
        parser.addini(f"dctsim_{name}", f"{what} ({choices})", default="")
    parser.addini("dctsim_ecu_ready_s", "how long a rig's ECU command may take to say Ready, s", default="20")
    group.addoption(
        "--dctsim-fresh",
        action="store_true",
        default=None,
        help="every lockstep rig starts its own processes (default: kept for the session and reset)",
    )
    parser.addini("dctsim_fresh", "every lockstep rig starts its own processes (true/false)", default="false")


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line(
        "markers", "dctsim_own_tcu: tests what dctsim's own TCU does; skipped when the run's ECU is another"
    )
    config.addinivalue_line(
        "markers",
        "dctsim_deterministic: asserts what only a deterministic clock gives (an exact count, a margin of a "
        "millisecond); skipped when the run's clock is real time",
    )
    fresh = config.getoption("--dctsim-fresh") or config.getini("dctsim_fresh").strip().lower() == "true"
    if not fresh:
        import contextlib

        from dctsim.scenarios.rig.kept import kept_processes

        stack = contextlib.ExitStack()
        stack.enter_context(kept_processes())
        config.add_cleanup(stack.close)  # every kept process stopped at the session's end


def _wiring(config: pytest.Config) -> dict[str, Any]:
    """The run's wiring from the command line (else the ini file): the Rig options it sets by default."""
    import shlex

    from dctsim.ground.errors import RigError

    out: dict[str, Any] = {}
    for name in ("clock", "timing", "ecu"):
        value = config.getoption(f"--dctsim-{name}") or config.getini(f"dctsim_{name}") or None
        if value is not None:
            out[name] = shlex.split(value) if name == "ecu" else value
    try:
        out["ecu_ready_s"] = float(config.getini("dctsim_ecu_ready_s"))
    except ValueError:
        raise RigError(f"dctsim_ecu_ready_s = {config.getini('dctsim_ecu_ready_s')!r}: a time in s") from None
    return out


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    wiring = _wiring(config)
    skips = []
    if "ecu" in wiring:
        skips.append(("dctsim_own_tcu", "tests dctsim's own TCU; this run's ECU is --dctsim-ecu's"))
    if wiring.get("clock") == "realtime":
        skips.append(
            ("dctsim_deterministic", "asserts what only a deterministic clock gives; this run is real time")
        )
    for item in items:
        for marker, reason in skips:
            if item.get_closest_marker(marker):
                item.add_marker(pytest.mark.skip(reason=reason))


@pytest.fixture
def rig(request: pytest.FixtureRequest):
    """A factory of :class:`dctsim.Rig`: ``rig(**options)``; every rig made is closed after the test."""
    from dctsim import Rig

    made: list[Any] = []
    keep = request.config.getoption("--dctsim-keep")
    bound = float(request.config.getini("dctsim_max_s"))
    wiring = _wiring(request.config)

    def make(scenario: Any = None, **options: Any) -> Any:
        options.setdefault("max_s", bound)
        for key, value in wiring.items():  # the run's wiring, unless the test says otherwise
            options.setdefault(key, value)
        ecu = options.get("ecu", "tcu")
        command = isinstance(ecu, str | list | tuple) and ecu != "tcu"
        in_process = options.get("clock") in (None, "inprocess") and not command
        options.setdefault("trace", keep is not None and in_process)  # the plant's trace is kept in process
        r = Rig(scenario, **options)
        made.append(r)
        return r

    request.node.dctsim_rigs = made
    yield make
    from dctsim.ground.errors import RigError

    for r in made:  # an invalid rig is the call's report (pytest_runtest_makereport), not an error here
        errors = r.close()
        if errors:
            raise RigError("; ".join(errors))


@pytest.hookimpl(wrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo):
    report = yield
    rigs = getattr(item, "dctsim_rigs", None)
    if not rigs or report.when != "call":
        return report
    invalid = [f"rig {k}: {r.invalid}" for k, r in enumerate(rigs) if r.invalid]
    if invalid:
        _invalid(report, invalid)
    if not report.failed:
        return report
    lines = []
    for k, r in enumerate(rigs):
        for frame in r.last_frames(6):
            values = ", ".join(f"{name}={value!r}" for name, value in frame.signals.items())
            lines.append(f"rig {k} t = {frame.t * 1e3:8.1f} ms  {frame.name}: {values}")
    report.sections.append(("dctsim: the last frames", "\n".join(lines)))
    # the failure's own text too, which JUnit XML carries (a report section it leaves out)
    if hasattr(report.longrepr, "addsection"):
        report.longrepr.addsection("dctsim: the last frames", "\n".join(lines))
    if item.config.pluginmanager.hasplugin("html") and item.config.getoption("htmlpath", None):
        _html_extras(report, rigs)  # pytest-html is writing a report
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


def _invalid(report: pytest.TestReport, reasons: list[str]) -> None:
    """Make ``report`` the INVALID outcome: failed for the exit status, the reasons first in its text."""
    text = "INVALID: the host could not keep real time, the test cannot be judged\n" + "\n".join(reasons)
    if report.failed and report.longrepr is not None:
        text += "\n\nthe test's own result (not the ECU's):\n" + str(report.longrepr)
    report.outcome = "failed"
    report.longrepr = text
    report.dctsim_invalid = reasons  # type: ignore[attr-defined]


def pytest_report_teststatus(report: pytest.TestReport, config: pytest.Config):
    if getattr(report, "dctsim_invalid", None) and report.when == "call":
        return "invalid", "I", ("INVALID", {"yellow": True})
    return None


#: the most frames of a rig's bus the HTML report embeds (its last ones, as an ASC log)
HTML_LOG_FRAMES = 5000


def _html_extras(report: pytest.TestReport, rigs: list[Any]) -> None:
    """pytest-html's extras for a failing test: each rig's plot of the signals it waited on and its bus log
    (the last HTML_LOG_FRAMES frames, ASC)."""
    import base64
    import tempfile

    from pytest_html import extras

    from dctsim.scenarios.reports.rig_plot import waited_signals_png

    added = list(getattr(report, "extras", []))
    for k, r in enumerate(rigs):
        png = waited_signals_png(r)
        if png is not None:
            picture = base64.b64encode(png).decode()
            added.append(extras.png(picture, name=f"rig {k}: the signals it waited on"))
        with tempfile.TemporaryDirectory() as folder:
            log = r.write_log(Path(folder) / "bus.asc")
            lines = log.read_text(encoding="utf-8").splitlines()
        head, body = lines[:4], lines[4:]
        added.append(extras.text("\n".join(head + body[-HTML_LOG_FRAMES:]), name=f"rig {k}: bus.asc"))
    report.extras = added  # type: ignore[attr-defined]  # pytest-html's attribute on the report
