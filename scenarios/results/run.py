"""The result of a run of either configuration, in batch or over a bus: what it did — per engagement, or per
rail of the whole gearbox — and per node, and what went wrong."""

from __future__ import annotations

import signal
from dataclasses import dataclass, field
from typing import Any

from dctsim.ecu.monitors import FaultLogEntry
from dctsim.scenarios.nodes.requester import RequestStep
from dctsim.scenarios.nodes.vehicle import Shift
from dctsim.scenarios.results.checks import Check
from dctsim.scenarios.results.engagement import EngagementResult
from dctsim.scenarios.results.gearbox import RailEngagement
from dctsim.scenarios.results.summaries import ClockFigures

#: the exit status of a real-time run that cannot be judged (the host fell behind beyond the timeouts)
INVALID_EXIT = 3

#: the outcomes that count as served: as asked, or (a replay that plays the TCU) as the recording has it
SERVED = ("engaged", "neutral", "done", "as recorded")


@dataclass
class RunResult:
    """What a run did: one result per Engage request, each node's clock figures, the requests with their
    outcomes, a fault scenario's checks, where the log and files are, and the errors that ended it."""

    scenario: str
    clock: str
    engagements: list[EngagementResult]
    nodes: dict[str, ClockFigures]
    log: str
    frames_logged: int
    out: str
    wall_s: float
    errors: list[str] = field(default_factory=list)
    requests: list[RequestStep] = field(default_factory=list)
    checks: list[Check] = field(default_factory=list)
    killed: list[str] = field(default_factory=list)  # nodes the scenario killed
    #: frames the runner's time master refused (message → reason → count): a malformed TickAck
    rejected: dict[str, dict[str, int]] = field(default_factory=dict)
    #: what the run noticed of itself: a TCU timeout that the rig's own lateness caused (real time)
    notes: list[str] = field(default_factory=list)
    configuration: str = "single"
    #: the whole gearbox: each rail's engage requests, the clutch swaps, every fault the TCU logged
    rails: dict[str, list[RailEngagement]] = field(default_factory=dict)
    shifts: list[Shift] = field(default_factory=list)
    faults: list[FaultLogEntry] = field(default_factory=list)
    #: the signal (``SIGINT``, ``SIGTERM``) that stopped the run before its end; what ran so far is kept
    interrupted: str | None = None
    #: real time: why the run cannot be judged (the host fell behind beyond the timeouts under test)
    invalid: str | None = None

    @property
    def exit_code(self) -> int:
        """0 if :attr:`ok`, 1 if not; a run a signal stopped exits 128 + the signal's number, as a shell
        reports it (130 for Ctrl-C); 3 if it cannot be judged (:attr:`invalid`: the host fell behind real
        time)."""
        if self.interrupted is not None:
            return 128 + int(getattr(signal.Signals, self.interrupted, signal.SIGINT))
        if self.invalid is not None:
            return INVALID_EXIT
        return 0 if self.ok else 1

    @property
    def ok(self) -> bool:
        """No error, and: a scenario's expectations all held; otherwise every request of the sequence served
        as asked (engaged, back in neutral, done) — the whole gearbox: no fault logged and no rail's
        engagement failed."""
        if self.errors or self.interrupted is not None or self.invalid is not None:
            return False
        if self.checks:
            return all(c.ok for c in self.checks)
        if self.configuration == "gearbox":
            return self._gearbox_failure() is None
        return (
            bool(self.engagements or self.requests)
            and all(e.engaged for e in self.engagements)
            and all(r.get("outcome") in SERVED for r in self.requests)
        )

    @property
    def verdict(self) -> str:
        """Why :attr:`ok` is what it is, in one line: the first thing that failed, or what passed."""
        if self.interrupted is not None:
            return f"INTERRUPTED by {self.interrupted}: stopped cleanly, what ran so far is above"
        if self.invalid is not None:
            return f"INVALID: {self.invalid}; what the ECU did is not judged (a loaded host, or --timing sil)"
        if self.errors:
            return f"FAIL: {self.errors[0]}"
        if self.checks:
            failed = [c for c in self.checks if not c.ok]
            if failed:
                return f"FAIL: expected {failed[0].what}, got {failed[0].detail}"
            return f"PASS: the {len(self.checks)} expectations of the scenario held"
        if self.configuration == "gearbox":
            failure = self._gearbox_failure()
            if failure is not None:
                return f"FAIL: {failure}"
            engaged = sum(e.engaged for rows in self.rails.values() for e in rows)
            return f"PASS: {len(self.shifts)} shifts, {engaged} engagements, no fault"
        if not self.engagements and not self.requests:
            return "FAIL: no engagement was requested or reported"
        for k, req in enumerate(self.requests, 1):
            outcome = req.get("outcome", "not served")
            if outcome not in SERVED:
                at = f"{req['requested_s'] * 1e3:.1f} ms"
                tcu = ""
                if self.engagements:
                    eng = self.engagements[min(k, len(self.engagements)) - 1]
                    tcu = f"; the TCU ended in {eng.sync_state}, fault {eng.fault_code}"
                return f"FAIL: request {k} ({req['request']} at {at}) {outcome}{tcu}"
        for k, eng in enumerate(self.engagements, 1):
            if not eng.engaged:
                return f"FAIL: engagement {k} not engaged (TCU {eng.sync_state}, fault {eng.fault_code})"
        return f"PASS: {'every request' if len(self.requests) > 1 else 'the request'} served as asked"

    def _gearbox_failure(self) -> str | None:
        """The first thing that went wrong in a gearbox run without expectations: a fault, a failed rail."""
        if self.faults:
            f = self.faults[0]
            return f"the TCU logged {f['fault']} ({f.get('where')}) at {f['t'] * 1e3:.1f} ms"
        for rail, rows in self.rails.items():
            for e in rows:
                if e.state in ("Failed", "SafeState"):
                    return (
                        f"rail {rail}: the engagement of {e.gear} at {e.requested_ms:.1f} ms ended {e.state}"
                    )
        return None

    def to_json(self) -> dict[str, Any]:
        gearbox = (
            {
                "rails": {rail: [e.to_json() for e in rows] for rail, rows in self.rails.items()},
                "shifts": self.shifts,
                "faults": self.faults,
            }
            if self.configuration == "gearbox"
            else {"engagements": [e.to_json() for e in self.engagements], "requests": self.requests}
        )
        return {
            "scenario": self.scenario,
            "configuration": self.configuration,
            "clock": self.clock,
            "ok": self.ok,
            "verdict": self.verdict,
            "exit_code": self.exit_code,
            "interrupted": self.interrupted,
            "invalid": self.invalid,
            **gearbox,
            "checks": [c.to_json() for c in self.checks],
            "killed": self.killed,
            "nodes": self.nodes,
            "rejected": self.rejected,
            "notes": self.notes,
            "log": self.log,
            "frames_logged": self.frames_logged,
            "out": self.out,
            "wall_s": round(self.wall_s, 3),
            "errors": self.errors,
        }
