"""The plant's internal trace as a file beside a run's bus log."""

from __future__ import annotations

import csv
import io
from pathlib import Path

from dctsim.plant.state import TRACE_COLUMNS
from dctsim.scenarios.format.files import write_atomic


def write_trace_csv(trace: dict, path: Path) -> None:
    """The plant's internal trace (columns of plant.state.TRACE_COLUMNS, SI units) as CSV, atomically."""
    buf = io.StringIO()
    writer = csv.writer(buf)
    writer.writerow(TRACE_COLUMNS)
    columns = [trace[c] for c in TRACE_COLUMNS]
    for i in range(len(columns[0])):
        writer.writerow([f"{col[i]:.9g}" for col in columns])
    write_atomic(Path(path), buf.getvalue())
