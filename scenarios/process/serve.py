"""One node as a process: ``dctsim plant``, ``dctsim ecu``, ``dctsim veh`` — open the bus, run the node's
clock until Stop (or SIGINT/SIGTERM), write its summary (JSON) and trace, report clock figures.
"""

from __future__ import annotations

import gc
import json
import os
import signal
import sys
import threading
from collections.abc import Callable
from pathlib import Path

from dctsim.dbc import Codec
from dctsim.dbc.lockstep import Node
from dctsim.ground.errors import NodeError, PlantDiverged
from dctsim.ground.files import write_atomic
from dctsim.ground.lifetime import orphaned
from dctsim.scenarios.process.clock import ClockStats, NodeRunner, stop_on_signals
from dctsim.scenarios.process.control import NodeControl
from dctsim.scenarios.results.summaries import ClockFigures, lateness_text
from dctsim.scenarios.results.trace import TRACE_LIMIT_BYTES, TraceStream
from dctsim.scenarios.transport.bus import open_bus

#: how long a node kept by a rig waits, at a Reset, for the line naming its next scenario, s
RESET_LINE_S = 10.0


def _rebuilt(controls: NodeControl, rebuild: Callable[[str], Node]) -> Node:
    """The node a Reset makes: built from the scenario its control line names."""
    path = controls.reset_scenario(RESET_LINE_S)
    if path is None:
        raise NodeError(f"SIM_Control Reset without its scenario line within {RESET_LINE_S:g} s")
    node = rebuild(path)
    node.warm_up()
    return node


def serve(
    node: Node,
    codec: Codec,
    *,
    bus_spec: str,
    clock: str,
    wait_start: bool,
    period_s: float,
    summary_path: str | None,
    trace_path: str | None = None,
    idle_timeout_s: float = 60.0,
    phase_offset_s: float = 0.5e-3,
    duration_s: float | None = None,
    end_when_done: bool = False,
    trace_limit_bytes: int = TRACE_LIMIT_BYTES,
    control: bool = False,
    chain_after: tuple[str, ...] = (),
    rebuild: Callable[[str], Node] | None = None,
) -> int:
    """Run ``node`` on the bus until stopped: by Stop, SIGINT/SIGTERM, ``duration_s`` of its own time, or
    (real time, ``end_when_done``) once it has nothing left to do. Exit status 0 on a clean stop, 1 if the
    bus or clock failed or the plant left its physical range. The plant's trace streams to ``trace_path``."""

    def warn(text: str) -> None:
        print(f"dctsim {node.name}: warning: {text}", file=sys.stderr, flush=True)

    stop = threading.Event()
    stop_on_signals(stop)
    node.warm_up()
    gc.collect()
    gc.freeze()  # start-up objects (DBC, compiled code) out of the collector's way: shorter GC pauses
    plant = getattr(node, "plant", None)
    stream = None
    if trace_path and plant is not None and plant.traced:
        stream = TraceStream(trace_path, trace_limit_bytes, warn)

    def stream_trace() -> None:  # every tick: its 20 rows, so no tick waits for a second's worth
        if stream is not None and plant is not None:
            stream.add(plant.take_trace())

    bus = open_bus(bus_spec)
    controls = NodeControl(node) if control else None
    rc = 0
    error = None
    stats: ClockStats | None = None
    runner = NodeRunner(
        node,
        bus,
        codec,
        period_s=period_s,
        idle_timeout_s=idle_timeout_s,
        stop_event=stop,
        duration_s=duration_s,
        end_when_done=end_when_done,
        each_tick=stream_trace if stream is not None else None,
        warn=warn,
        control=controls,
        chain_after=chain_after,
        reset=(lambda: _rebuilt(controls, rebuild)) if controls is not None and rebuild is not None else None,
    )
    try:
        stats = runner.run(clock, wait_start, phase_offset_s)
    except (NodeError, PlantDiverged) as exc:
        error, rc = str(exc), 1
    except OSError as exc:  # the streamed trace: a full disk, a file size limit
        error, rc = f"cannot write {exc.filename or 'the trace'}: {exc.strerror or exc}", 1
    finally:
        if orphaned():  # the run was killed: end now, not after files nobody collects and a bus drain
            print(f"dctsim {node.name}: the run that started this node is gone; stopped", file=sys.stderr)
            sys.stderr.flush()
            os.kill(os.getpid(), signal.SIGKILL)  # no clean-up left that anyone waits for
        bus.shutdown()
    summary = dict(runner.node.summary())  # the node since the last Reset, if a rig reset it
    figures: ClockFigures = stats.to_json() if stats else {"clock": clock, "error": error}
    summary["clock"] = figures
    try:  # a full disk or a file size limit: one line, exit 1, whatever could be written is whole
        if summary_path:
            write_atomic(Path(summary_path), json.dumps(summary, indent=2))
        if stream is not None and plant is not None:
            stream.add(plant.take_trace())
            stream.close()
            if stream.error is not None and not error:
                error, rc = stream.error, 1  # a trace cut short: the run has no whole result
    except OSError as exc:
        error, rc = f"cannot write {exc.filename or 'its output'}: {exc.strerror or exc}", 1
    if error:
        print(f"dctsim {node.name}: error: {error}", file=sys.stderr)
    elif stats:
        late = f", lateness {lateness_text(figures)}, {stats.overruns} overruns" if stats.lateness else ""
        why = f"{runner.ended}; " if runner.ended else ""
        print(f"dctsim {node.name}: {why}stopped after {stats.ticks} ticks ({clock}){late}", file=sys.stderr)
    return rc
