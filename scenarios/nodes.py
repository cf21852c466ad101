"""One node as a process: ``dctsim plant``, ``dctsim ecu``, ``dctsim veh`` — open the bus, run the node's
clock until Stop (or SIGINT/SIGTERM), write its summary (JSON) and trace, report clock figures.
"""

from __future__ import annotations

import csv
import gc
import io
import json
import sys
import threading
from pathlib import Path

from dbc import Codec
from dbc.bus import open_bus
from dbc.node import NodeError, NodeRunner, stop_on_signals
from scenarios.files_io import write_atomic


def write_trace_csv(trace: dict, path: Path) -> None:
    """The plant's internal trace (columns of plant.dynamics.TRACE_COLUMNS, SI units) as CSV, atomically."""
    from plant.dynamics import TRACE_COLUMNS

    buf = io.StringIO()
    writer = csv.writer(buf)
    writer.writerow(TRACE_COLUMNS)
    columns = [trace[c] for c in TRACE_COLUMNS]
    for i in range(len(columns[0])):
        writer.writerow([f"{col[i]:.9g}" for col in columns])
    write_atomic(Path(path), buf.getvalue())


def serve(node, codec: Codec, *, bus_spec: str, clock: str, wait_start: bool, period_s: float,
          summary_path: str | None, trace_path: str | None = None, idle_timeout_s: float = 60.0,
          phase_offset_s: float = 0.5e-3) -> int:
    """Run ``node`` on the bus until stopped. Exit status 0 on a clean stop, 1 if the bus or clock failed."""
    stop = threading.Event()
    stop_on_signals(stop)
    if hasattr(node, "warm_up"):
        node.warm_up()
    gc.collect()
    gc.freeze()  # start-up objects (DBC, compiled code) out of the collector's way: shorter GC pauses
    bus = open_bus(bus_spec)
    rc = 0
    error = None
    runner = NodeRunner(node, bus, codec, period_s=period_s, idle_timeout_s=idle_timeout_s, stop_event=stop)
    try:
        stats = runner.run(clock, wait_start, phase_offset_s)
    except NodeError as exc:
        error, rc = str(exc), 1
        stats = None
    except RuntimeError as exc:  # the plant's state left its physical range (plant.PlantDiverged)
        if type(exc).__name__ != "PlantDiverged":
            raise
        error, rc, stats = str(exc), 1, None
    finally:
        bus.shutdown()
    summary = node.summary()
    summary["clock"] = stats.to_json() if stats else {"clock": clock, "error": error}
    if summary_path:
        write_atomic(Path(summary_path), json.dumps(summary, indent=2))
    if trace_path and getattr(node, "plant", None) is not None and node.plant._trace_every:
        write_trace_csv(node.plant.trace(), Path(trace_path))
    if error:
        print(f"dctsim {node.name}: error: {error}", file=sys.stderr)
    elif stats:
        figures = stats.to_json()
        late = (f", lateness p50 {figures['lateness_p50_ms']:.3f} / p99 {figures['lateness_p99_ms']:.3f} / max "
                f"{figures['lateness_max_ms']:.3f} ms, {stats.overruns} overruns") if stats.lateness else ""
        print(f"dctsim {node.name}: stopped after {stats.ticks} ticks ({clock}){late}", file=sys.stderr)
    return rc
