"""Batch: a scenario's three nodes — either configuration — in one process on the in-process lockstep loop
(:mod:`.stepper`), no bus. The run ends after the tick in which the vehicle reports done (or at ``max_ms``).

:func:`run` is ``dctsim run --clock batch``: the same :class:`~dctsim.scenarios.results.RunResult` a run over
the bus gives, the same summaries and (with a log) the node frames a lockstep log holds. The others serve the
single synchroniser's engagements as the API and the studies want them.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Iterable
from pathlib import Path

import can

from dctsim.dbc import Codec
from dctsim.dbc.lockstep import Node
from dctsim.ecu import Calibration
from dctsim.ground.errors import OutputError, ScenarioError
from dctsim.ground.files import FileLock, OutputLock, write_atomic
from dctsim.plant import PlantParams
from dctsim.plant.params import clutch_name
from dctsim.scenarios.format.dump import dump_scenario
from dctsim.scenarios.format.scenario import Scenario
from dctsim.scenarios.nodes.assembly import RigNodes, build_nodes
from dctsim.scenarios.results.checks import Check
from dctsim.scenarios.results.engagement import EngagementResult, RequestFrames, engagement_results
from dctsim.scenarios.results.outcome import outcome
from dctsim.scenarios.results.run import RunResult
from dctsim.scenarios.results.summaries import ClockFigures, NodeSummaries
from dctsim.scenarios.results.trace import write_trace
from dctsim.scenarios.run.buslog import finish_writer, open_writer
from dctsim.scenarios.run.stepper import Stepper

#: a batch run keeps the plant's trace (the single synchroniser's) up to this long (50 µs rows, in memory)
TRACE_MAX_S = 30.0


def summaries_of(nodes: RigNodes) -> NodeSummaries:
    """The batch nodes' summaries, as the node processes would have written them."""
    s = {n.name: n.summary() for n in nodes}
    return NodeSummaries(gbx=s["GBX"], tcu=s["TCU"], veh=s["VEH"])  # type: ignore[arg-type]


def scenario_checks(scenario: Scenario, nodes: RigNodes, codec: Codec) -> list[Check]:
    """The scenario's [expect] checked against the nodes' summaries (batch)."""
    return outcome(scenario, summaries_of(nodes), codec).checks


def run_direct(
    nodes: Iterable[Node],
    codec: Codec,
    period_s: float,
    max_s: float,
    sink: Callable[[float, int, bytes], None] | None = None,
    per_request: RequestFrames | None = None,
    sent: dict[str, dict[str, int]] | None = None,
) -> int:
    """Step ``nodes`` in the lockstep order without a bus until one is done or ``max_s``; returns the number
    of frames exchanged. ``sink(t, frame_id, data)``, if given, sees every frame (e.g. to write a log);
    ``per_request`` counts them per served request; ``sent`` counts them by sender and message."""
    return run_ticks(Stepper(nodes, codec), period_s, max_s, sink, per_request, sent)[0]


def run_ticks(
    stepper: Stepper,
    period_s: float,
    max_s: float,
    sink: Callable[[float, int, bytes], None] | None = None,
    per_request: RequestFrames | None = None,
    sent: dict[str, dict[str, int]] | None = None,
) -> tuple[int, int]:
    """:func:`run_direct` on ``stepper``: (frames exchanged, ticks run)."""
    frames = 0
    k = 0
    counts: dict[tuple[str | None, str], int] = {}
    for k in range(math.ceil(max_s / period_s) + 2):
        t = round(k * period_s * 1e6) * 1e-6  # as the lockstep nodes read it from SIM_Tick.SimTime (µs)
        on_bus = stepper.tick(t)
        frames += len(on_bus)
        if sink is not None or per_request is not None:
            for _, _, frame_id, data, _ in on_bus:
                if sink is not None:
                    sink(t, frame_id, data)
                if per_request is not None:
                    per_request.add(frame_id, data, t)
        if sent is not None:
            for sender, name, _, _, _ in on_bus:
                key = (sender, name)
                counts[key] = counts.get(key, 0) + 1
        if stepper.done:
            break
    if sent is not None:
        for (sender, name), n in counts.items():
            if sender is not None:
                sent.setdefault(sender, {})[name] = n
    return frames, k + 1


def run_sequence(
    scenario: Scenario,
    codec: Codec | None = None,
    *,
    params: PlantParams | None = None,
    cal: Calibration | None = None,
    trace: bool = False,
) -> tuple[list[EngagementResult], RigNodes]:
    """Run a single synchroniser's scenario in batch: (one EngagementResult per Engage request, the three
    nodes)."""
    if scenario.gearbox:
        raise ScenarioError(
            f"scenario {scenario.name}: a whole-gearbox drive has no single engagement (run it)"
        )
    codec = codec or Codec()
    nodes = build_nodes(scenario, codec, params=params, cal=cal, trace=trace)
    frames = RequestFrames(codec)
    run_direct(nodes, codec, nodes.period_s, scenario.max_s, per_request=frames)
    s = summaries_of(nodes)
    assert s.gbx is not None and s.tcu is not None and s.veh is not None
    results = engagement_results(s.gbx, s.tcu, s.veh, frames.counts)  # type: ignore[arg-type]
    if trace and results:
        results[0].trace = nodes.gearbox.plant.trace()  # type: ignore[union-attr]
        results[0].commands = nodes.gearbox.commands  # type: ignore[union-attr]
    return results, nodes


def run_scenario(
    scenario: Scenario,
    codec: Codec | None = None,
    *,
    params: PlantParams | None = None,
    cal: Calibration | None = None,
    trace: bool = False,
) -> tuple[EngagementResult, RigNodes]:
    """Run a scenario in batch: returns (the first engagement's EngagementResult, the three nodes)."""
    results, nodes = run_sequence(scenario, codec, params=params, cal=cal, trace=trace)
    if not results:
        raise ScenarioError(f"scenario {scenario.name}: no engage step")
    return results[0], nodes


def run_engagement(
    params: PlantParams,
    shift: str,
    alignment: float,
    strategy: str,
    cal: Calibration | None = None,
    codec: Codec | None = None,
    *,
    max_time_s: float = 0.4,
    settle_s: float = 0.01,
    trace: bool = False,
) -> EngagementResult:
    """One Engage request at t = 0, run until the TCU reports Engaged (+``settle_s``), Failed, or
    ``max_time_s``."""
    scenario = Scenario(
        name="simulate",
        clutch=clutch_name(params),
        shift=shift,
        alignment=alignment,
        strategy=strategy,
        max_s=max_time_s,
        settle_s=settle_s,
    )
    result, _ = run_scenario(scenario, codec, params=params, cal=cal, trace=trace)
    return result


def run(
    scenario: Scenario,
    *,
    log: str | Path | None = None,
    out: str | Path | None = None,
    codec: Codec | None = None,
) -> RunResult:
    """``dctsim run --clock batch``: ``scenario`` in this process; with ``out`` (a folder it holds while it
    runs) or ``log``, what a run over the bus leaves — ``scenario.toml``, each node's ``NAME.json``, the bus
    log (candump unless ``log`` names another format; simulated time stamps), the single synchroniser's
    ``trace.csv``."""
    start = time.perf_counter()
    codec = codec or Codec()
    folder = Path(out) if out is not None else None
    log_path = Path(log) if log is not None else (folder / "bus.log" if folder is not None else None)
    locks: list[OutputLock | FileLock] = []
    try:  # the folder and the log are this run's alone while it runs
        if folder is not None:
            folder.mkdir(parents=True, exist_ok=True)
            locks.append(OutputLock(folder))
        if log_path is not None:
            log_path.parent.mkdir(parents=True, exist_ok=True)
            locks.append(FileLock(log_path))
    except (OutputError, OSError) as exc:
        for held in reversed(locks):
            held.release()
        if isinstance(exc, OutputError):
            raise
        raise OutputError(
            f"{folder or log_path}: cannot write the run's output there: {exc.strerror or exc}"
        ) from None
    try:
        traced = folder is not None and not scenario.gearbox and scenario.max_s <= TRACE_MAX_S
        nodes = build_nodes(scenario, codec, trace=traced)
        frames: list[tuple[float, int, bytes]] = []
        per_request = RequestFrames(codec)  # the single synchroniser's frames per served request
        sent: dict[str, dict[str, int]] = {}
        sink = (lambda t, i, d: frames.append((t, i, d))) if log_path is not None else None
        counted = None if scenario.gearbox else per_request
        tally = sent if folder is not None else None  # what each node sent: for its summary file
        _, ticks = run_ticks(Stepper(nodes, codec), nodes.period_s, scenario.max_s, sink, counted, tally)
        summaries = summaries_of(nodes)
        figures: dict[str, ClockFigures] = {n.name: {"clock": "batch", "ticks": ticks} for n in nodes}
        for name, counts in sent.items():
            figures[name]["frames_sent"] = counts
        if log_path is not None:
            writer = open_writer(log_path)
            for t, frame_id, data in frames:
                writer.on_message_received(
                    can.Message(timestamp=t, arbitration_id=frame_id, data=data, is_extended_id=False)
                )
            written = finish_writer(writer)
            if written is not None and written < len(frames):
                raise OutputError(f"{log_path}: only {written} of {len(frames)} frames written")
        if folder is not None:
            write_atomic(folder / "scenario.toml", dump_scenario(scenario.with_(clock="lockstep")))
            for name, summary in summaries.present().items():
                write_atomic(
                    folder / f"{name}.json", json.dumps({**summary, "clock": figures[name]}, indent=2)
                )
            if traced:
                write_trace(nodes.gearbox.plant.trace(), folder / "trace.csv")  # type: ignore[union-attr]
        result = outcome(scenario, summaries, codec, per_request.counts)
    finally:
        for held in reversed(locks):
            held.release()
    killed = sorted(n.name for n in nodes if getattr(n, "killed_s", None) is not None)
    return RunResult(
        scenario.name,
        "batch",
        result.engagements,
        figures,
        str(log_path) if log_path is not None else "",
        len(frames),
        str(folder) if folder is not None else "",
        time.perf_counter() - start,
        requests=result.requests,
        checks=result.checks,
        killed=killed,
        notes=summaries.notes(),
        configuration=scenario.configuration,
        rails=result.rails,
        shifts=result.shifts,
        faults=result.faults,
    )
