"""``dctsim replay``: play some nodes from a recorded bus log, run the others live, compare back to back.

The frames of the log whose DBC sender is one of the driven nodes are put on the bus with their recorded
timing; the other nodes (GBX, TCU, VEH) run live as processes, configured from the recording's scenario.

- Lockstep: recorded times map onto simulated ticks (tick k holds the frames recorded in [k, k+1) ms after
  the recording's origin) and each is delivered in its sender's phase, so the replay is deterministic.
- Real time: the frames are sent from a second bus connection through python-can's ``MessageSync``
  against absolute deadlines from the log timestamps; send-time errors are measured.

The recording's origin is its ``SIM_Control`` Start frame (real-time recordings), else its first
``SIM_Tick`` (lockstep), else its first frame. Clock frames are never replayed. Counters and CRCs go out as
recorded. ``--compare`` matches every frame the live nodes send with the recorded frame of the same
message in the same slot (tick, or cycle-time slot in real time) and compares signal by signal.

Rooms: :mod:`.recording` (reading the log), :mod:`.selection` (what is played), :mod:`.source` (the frame
source a run plays them from), :mod:`.compare` (back to back); the run itself is the wirings' Runner.
"""

from __future__ import annotations

import statistics
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import can

from dctsim.dbc import Codec
from dctsim.dbc.lockstep import CLOCK_MESSAGES
from dctsim.ground.errors import ReplayError
from dctsim.scenarios.format.scenario import Scenario
from dctsim.scenarios.replay.compare import Comparison, compare, default_tolerances, parse_tolerances
from dctsim.scenarios.replay.recording import Recorded, Recording, read_recording
from dctsim.scenarios.replay.selection import NODES, Selection, parse_filter, requests_from_frames, select
from dctsim.scenarios.replay.source import RecordedSource
from dctsim.scenarios.run.runner import Runner, RunResult

__all__ = [
    "Comparison",
    "Recorded",
    "RecordedSource",
    "Recording",
    "ReplayError",
    "ReplayResult",
    "Selection",
    "compare",
    "parse_filter",
    "read_recording",
    "replay",
    "requests_from_frames",
    "select",
]


def _stats_ms(errors: list[float]) -> dict[str, float]:
    if not errors:
        return {}
    ordered = sorted(errors)
    return {
        "frames": len(ordered),
        "median_ms": statistics.median(ordered) * 1e3,
        "p99_ms": ordered[min(len(ordered) - 1, int(0.99 * len(ordered)))] * 1e3,
        "max_ms": max(abs(ordered[0]), abs(ordered[-1])) * 1e3,
        "drift_end_ms": errors[-1] * 1e3,
    }


@dataclass
class ReplayResult:
    """A replay: the run, the comparison (if asked for), the real-time send timing (ms), what was played."""

    run: RunResult
    comparison: Comparison | None
    send_timing: dict
    drive: tuple[str, ...]
    played: int

    @property
    def ok(self) -> bool:
        """The run's verdict held (every request served, or a fault scenario's checks) and, if compared, the
        live frames matched: what the exit code and the verdict line say."""
        if self.comparison is not None and self.comparison.diverged:
            return False
        run = self.run  # a window of the recording without requests asks nothing
        if run.interrupted is not None:
            return False
        return run.ok or not (run.errors or run.checks or run.requests or run.engagements)

    @property
    def exit_code(self) -> int:
        """0 if :attr:`ok`, 1 if not, 128 + the signal's number if one stopped the replay."""
        if self.run.interrupted is not None:
            return self.run.exit_code
        return 0 if self.ok else 1

    @property
    def verdict(self) -> str:
        """The replay's verdict in one line — the run's, and then the comparison's: a replay whose requests
        were all served but whose live frames diverged from the recording fails."""
        run = self.run
        if not run.ok and (run.interrupted or run.errors or run.checks or run.requests or run.engagements):
            return run.verdict
        diverged = self.comparison is not None and self.comparison.diverged
        if diverged:
            assert self.comparison is not None
            first = self.comparison.first()
            where = (
                f"first {first.signal} at {first.first_divergence_s * 1e3:.1f} ms"
                if first is not None and first.first_divergence_s is not None
                else "frames missing or extra"
            )
            return f"FAIL: the live frames diverged from the recording ({where})"
        asked = run.verdict if run.ok else "PASS: nothing was requested in the replayed window"
        return asked + ("; no divergence from the recording" if self.comparison is not None else "")

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "ok": self.ok,
            "verdict": self.verdict,
            "exit_code": self.exit_code,
            "drive": list(self.drive),
            "live": [n for n in NODES if n not in self.drive],
            "played_frames": self.played,
            "send_timing": self.send_timing,
            "run": self.run.to_json(),
        }
        if self.comparison is not None:
            out["comparison"] = self.comparison.to_json()
        return out


def replay(
    recording: Recording,
    scenario: Scenario,
    sel: Selection,
    *,
    clock: str = "lockstep",
    compare_live: bool = False,
    tolerances: Sequence[str] = (),
    codec: Codec | None = None,
    **runner_kwargs: Any,
) -> ReplayResult:
    """Replay ``recording``: the frames ``sel`` selects played, the other nodes of ``scenario`` live, on
    ``clock``; with ``compare_live``, every live frame compared with the recording (``tolerances``:
    ``SIGNAL=VALUE`` items over the defaults). ``runner_kwargs`` go to the :class:`Runner` (bus, out,
    log …)."""
    codec = codec or Codec()
    frames, reference, end_s = select(recording, sel, codec)
    live_names = sorted({f.name for f in reference})
    tol = parse_tolerances(tolerances, default_tolerances(codec, live_names)) if compare_live else {}
    if compare_live and not reference:
        raise ReplayError(
            f"{recording.path}: nothing to compare: the recording has no frames from the live nodes"
        )
    source = RecordedSource(frames, reference, end_s, sel.drive, codec)
    live_ids = {
        codec.frame_id(m.name)
        for m in codec.db.messages
        if m.senders
        and m.senders[0] in NODES
        and m.senders[0] not in sel.drive
        and m.name not in CLOCK_MESSAGES
    }
    live_frames: list[tuple[float, int, bytes]] = []

    def observe(msg: can.Message, t: float) -> None:
        if msg.arbitration_id in live_ids:
            live_frames.append((t, msg.arbitration_id, bytes(msg.data)))

    result = Runner(scenario, clock=clock, source=source, observer=observe, **runner_kwargs).run()
    comparison = None
    if compare_live:
        comparison = compare(
            reference,
            live_frames,
            codec,
            tol,
            lockstep=clock == "lockstep",
            end_s=min(end_s, reference[-1].t + 1e-3) if reference else end_s,
        )
    return ReplayResult(result, comparison, _stats_ms(source.send_errors), sel.drive, len(frames))
