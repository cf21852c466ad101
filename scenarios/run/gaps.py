"""Real time: the runner watches the cyclic frames the rig's timeouts depend on, and says at once when one
falls silent for longer than its receiver waits — the host falling behind real time, not the ECU under test.

A gap longer than the receiver's timeout (the TCU's ``input_timeout_cycles`` for the sleeve and pressure
frames, the gearbox's own 5 cycles for the command) is warned about at most once a second while it happens,
kept (the last ``KEEP``) and afterwards set against the TCU's timeout faults: a timeout that followed such
a gap, with no fault injected on that message, is the rig's own lateness.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Iterable, Mapping

from dctsim.dbc import Codec
from dctsim.scenarios.format.scenario import Scenario
from dctsim.scenarios.nodes.assembly import command_message, command_timeout_cycles, scenario_calibration
from dctsim.scenarios.results.summaries import ClockFigures

KEEP = 100  # gaps remembered, the latest
WARN_EVERY_S = 1.0
#: TCU timeout fault → the message whose silence causes it
TIMEOUT_FAULTS = {"SleeveSignalTimeout": "GBX_SleevePosition", "PressureSignalTimeout": "GBX_Pressures"}
#: the vehicle's messages a TCU times out on (a rig plays them)
VEHICLE_TIMED = ("VEH_ShiftRequest", "VEH_GearboxDrive")


def lateness_note(figures: Mapping[str, ClockFigures]) -> str:
    """The real-time nodes' own lateness and overruns, for a verdict: ``GBX late up to 41.2 ms, 37
    overruns; TCU …`` (empty without figures)."""
    parts = [
        f"{name} late up to {fig['lateness_max_ms']:.1f} ms, {fig.get('overruns', 0)} overruns"
        for name, fig in sorted(figures.items())
        if "lateness_max_ms" in fig
    ]
    return "; ".join(parts)


def timeout_limits(scenario: Scenario, codec: Codec, played: Iterable[str] = ()) -> dict[str, float]:
    """The longest silence each receiver accepts of the frames its timeouts watch, s: the TCU's inputs from
    the gearbox, the gearbox's command, and of ``played`` (what a rig sends) the vehicle's the TCU times
    out on."""
    cal = scenario_calibration(scenario)
    inputs: tuple[str, ...] = (
        ("GBX_RailPositions",) if scenario.gearbox else ("GBX_SleevePosition", "GBX_Pressures")
    )
    inputs += tuple(name for name in played if name in VEHICLE_TIMED)
    limits = {name: cal.input_timeout_cycles * codec.period_s(name) for name in inputs}
    command = command_message(scenario)
    limits[command] = command_timeout_cycles(scenario) * codec.period_s(command)
    return limits


class GapMonitor:
    """``limits``: message → the longest silence its receiver accepts, s. Times are wall-clock s."""

    def __init__(self, codec: Codec, limits: Mapping[str, float], warn: Callable[[str], None]):
        self.limits = {codec.frame_id(name): (name, limit) for name, limit in limits.items()}
        self.limit_of = dict(limits)  # message → the longest silence its receiver accepts, s
        #: a receiver counting N missed cycles times out on a silence of more than N + 1 periods
        self.periods = {name: codec.period_s(name) for name in limits}
        self.warn = warn
        self.last: dict[int, float] = {}
        self.gaps: deque[tuple[float, str, float]] = deque(maxlen=KEEP)  # (end wall s, message, gap s)
        #: every silence beyond a receiver's timeout plus a cycle, per message: how many, the longest (s)
        self.beyond: dict[str, tuple[int, float]] = {}
        #: the nodes that receive each watched message (a node late by more than it waits: its timeouts too)
        self.receivers = {name: set(codec.message(name).receivers) for name in limits}
        self.count = 0
        self._warned_at = -WARN_EVERY_S
        self.start_wall: float | None = None

    def see(self, frame_id: int, wall_s: float) -> None:
        watched = self.limits.get(frame_id)
        if watched is None:
            return
        previous = self.last.get(frame_id)
        self.last[frame_id] = wall_s
        if previous is None:
            return
        name, limit = watched
        gap = wall_s - previous
        if gap <= limit:
            return
        self.count += 1
        self.gaps.append((wall_s, name, gap))
        if gap > limit + self.periods[name] + 1e-4:
            count, longest = self.beyond.get(name, (0, 0.0))
            self.beyond[name] = (count + 1, max(longest, gap))
        if wall_s - self._warned_at >= WARN_EVERY_S:
            self._warned_at = wall_s
            at = f" at t = {wall_s - self.start_wall:.3f} s" if self.start_wall is not None else ""
            self.warn(
                f"real time: {name} silent for {gap * 1e3:.1f} ms{at} (its receiver waits "
                f"{limit * 1e3:.0f} ms): the host is falling behind; a timeout now is the rig's, "
                f"not the ECU's"
            )

    def invalid(self, excused: set[str]) -> str | None:
        """Why the run cannot be judged, or None: the frames its timeouts watch fell silent for longer than
        their receivers wait, on messages no fault of the scenario silences (``excused``) — the host did not
        keep real time, so whatever the ECU did then is not the ECU's."""
        late = {name: seen for name, seen in self.beyond.items() if name not in excused}
        if not late:
            return None
        name = max(late, key=lambda n: late[n][1])
        limit = self.limit_of[name]
        return (
            f"the host could not keep real time: {sum(c for c, _ in late.values())} silence(s) beyond a "
            f"receiver's timeout, the longest {late[name][1] * 1e3:.1f} ms of {name} (its receiver waits "
            f"{limit * 1e3:.0f} ms)"
        )

    def late_nodes(self, figures: Mapping[str, ClockFigures]) -> str | None:
        """Why the run cannot be judged because a node itself ran late, or None: a node whose ticks began
        later than the shortest timeout of what it receives, plus a cycle — its own clock then says its
        inputs fell silent whatever the bus did."""
        for node, fig in sorted(figures.items()):
            watched = [
                (self.limit_of[n] + self.periods[n], self.limit_of[n])
                for n, receivers in self.receivers.items()
                if node in receivers
            ]
            late_s = fig.get("lateness_max_ms", 0.0) * 1e-3
            if watched and late_s > min(watched)[0] + 1e-4:
                return (
                    f"the host could not keep real time: {node} ran up to {late_s * 1e3:.1f} ms late "
                    f"({fig.get('overruns', 0)} overruns), beyond its inputs' timeout of "
                    f"{min(watched)[1] * 1e3:.0f} ms"
                )
        return None

    def blame(self, faults: Iterable[tuple[float, str]], injected: set[str]) -> list[str]:
        """For each TCU timeout fault (wall s, FaultCode name) that followed a gap of its message (ending
        within the message's timeout after the fault, no fault injected on it): a note saying so."""
        notes = []
        for t, fault in faults:
            message = TIMEOUT_FAULTS.get(fault)
            if message is None or message in injected:
                continue
            hit = [
                gap
                for end, name, gap in self.gaps
                if name == message and end - gap <= t + 1e-3 and end >= t - 1e-3
            ]
            if hit:
                at = f" at t = {t - self.start_wall:.3f} s" if self.start_wall is not None else ""
                notes.append(
                    f"TCU fault {fault}{at} came with a {max(hit) * 1e3:.1f} ms gap in {message} on the bus: "
                    f"the rig fell behind real time, not the ECU under test"
                )
        return notes
