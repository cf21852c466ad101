"""The plant's internal trace as a file: CSV, Parquet or MF4 by the file's suffix, SI units stated, the phase
both as its code and by name. :func:`write_trace` writes a whole trace to a temporary file and renames it, so
a stop never leaves half a file; :class:`TraceStream` writes a node's trace as it grows (bounded memory, a
readable CSV after any stop)."""

from __future__ import annotations

import contextlib
import csv
import importlib.util
import os
from pathlib import Path

import numpy as np

from dctsim.ground.errors import TraceFormatError
from dctsim.ground.files import atomic_file, file_mode, write_atomic
from dctsim.plant.state import PHASE_NAMES, TRACE_COLUMNS

#: trace formats by suffix → the package each needs beyond dctsim's own (and the extra that brings it)
TRACE_FORMATS = {".csv": None, ".parquet": ("pyarrow", "parquet"), ".mf4": ("asammdf", "mf4")}
#: a column name's unit suffix → the unit (every column is SI; the name says which)
UNITS = (
    ("_m_s", "m/s"),
    ("_rad_s", "rad/s"),
    ("_rad", "rad"),
    ("_pa", "Pa"),
    ("_nm", "N·m"),
    ("_n", "N"),
    ("_m", "m"),
    ("_s", "s"),
)


def unit_of(column: str) -> str:
    return next((unit for suffix, unit in UNITS if column.endswith(suffix)), "")


def check_trace_path(path: Path | str, option: str = "--trace") -> None:
    """One-line error now, before a run, for a trace suffix not known or needing a missing package."""
    suffix = Path(path).suffix.lower()
    if suffix not in TRACE_FORMATS:
        raise TraceFormatError(f"{option} {path}: a trace is .csv, .parquet or .mf4")
    needs = TRACE_FORMATS[suffix]
    if needs and importlib.util.find_spec(needs[0]) is None:
        raise TraceFormatError(
            f"{option} {path}: {suffix} traces need {needs[0]}: pip install 'dctsim[{needs[1]}]'"
        )


def write_trace(trace: dict, path: Path) -> None:
    """The trace (columns of plant.state.TRACE_COLUMNS) as ``path``'s format says, atomically."""
    path = Path(path)
    check_trace_path(path)
    suffix = path.suffix.lower()
    if suffix == ".csv":
        write_trace_csv(trace, path)
        return
    with atomic_file(path) as tmp:
        (_write_parquet if suffix == ".parquet" else _write_mf4)(trace, tmp)


def _phase_names(trace: dict) -> list[str]:
    return [PHASE_NAMES[int(code)] for code in trace["phase"]]


#: the CSV header: the columns (each with its SI unit in the name) and the phase by name beside its code
CSV_HEADER = ",".join([*TRACE_COLUMNS, "phase_name"]) + "\n"


#: one CSV row: every column to 9 significant digits, then the phase's name (names need no CSV quoting)
_CSV_ROW = ",".join(["%.9g"] * len(TRACE_COLUMNS)) + ",%s\n"


def _csv_rows(trace: dict) -> str:
    # one C-level format per row (≈ 3× faster than formatting value by value): ≈ 6 µs a row, 20 rows a tick
    # streamed by the plant's node
    columns = [trace[c].tolist() for c in TRACE_COLUMNS]
    return "".join([_CSV_ROW % row for row in zip(*columns, _phase_names(trace), strict=True)])


def write_trace_csv(trace: dict, path: Path) -> None:
    """CSV: a header of column names (each with its SI unit in the name), ``phase_name`` beside the code."""
    write_atomic(path, CSV_HEADER + _csv_rows(trace))


def read_trace_csv(path: Path) -> dict[str, np.ndarray]:
    """A trace CSV as written here back into columns (a last line cut short by a kill is skipped)."""
    with open(path, encoding="utf-8", newline="") as f:
        lines = f.read().split("\n")
    width = len(TRACE_COLUMNS) + 1
    rows = [r for r in csv.reader(lines[1:]) if len(r) == width]
    data = np.array([[float(v) for v in r[:-1]] for r in rows]).reshape(-1, len(TRACE_COLUMNS))
    return {c: data[:, i] for i, c in enumerate(TRACE_COLUMNS)}


#: a streamed trace stops growing here (a 1 h real-time run's 50 µs rows would be ≈ 8 GB of CSV); the node
#: says so once and runs on (``--trace-limit-mb``)
TRACE_LIMIT_BYTES = 2_000_000_000


class TraceStream:
    """A node's plant trace written as it grows: :meth:`add` appends the rows taken from the plant and flushes
    them (the node takes them every tick), so memory holds one take and whatever stops the node — SIGKILL
    included — leaves a readable CSV, short of at most the rows since the last take. ``.parquet`` and
    ``.mf4`` rows are streamed to ``PATH.partial.csv`` and converted by :meth:`close` on a clean stop (after a
    kill that CSV is the trace). The file stops growing at ``limit_bytes``; ``warn`` says so once."""

    def __init__(self, path: Path | str, limit_bytes: int = TRACE_LIMIT_BYTES, warn=None):
        self.path = Path(path)
        check_trace_path(self.path)
        self.csv_path = (
            self.path
            if self.path.suffix.lower() == ".csv"
            else self.path.with_name(self.path.name + ".partial.csv")
        )
        self.limit = limit_bytes
        self.warn = warn or (lambda text: None)
        self.written = 0
        self.rows = 0
        self.full = False  # at its limit, or the disk refused it: no more rows
        #: why the disk refused the trace (None: it did not): the trace ends at its last whole row, and the
        #: node that wrote it fails (a trace cut short is not a result)
        self.error: str | None = None
        self.csv_path.parent.mkdir(parents=True, exist_ok=True)
        self._fd: int | None = os.open(self.csv_path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, file_mode())
        self._write(CSV_HEADER)

    def _write(self, text: str) -> bool:
        """Append ``text`` (whole rows), straight to the file; False if the disk will not take it all: the
        file is cut back to its last whole row, and the trace stops there (the plant runs on)."""
        data = text.encode("ascii")
        assert self._fd is not None
        done = 0
        try:
            while done < len(data):
                done += os.write(self._fd, data[done:])
        except OSError as exc:
            with contextlib.suppress(OSError):
                os.ftruncate(self._fd, self.written)  # no row cut in half
            self.full = True
            self.error = (
                f"cannot write {self.csv_path}: {exc.strerror or exc}; the trace stops after {self.rows} rows"
            )
            self.warn(self.error)
            return False
        self.written += len(data)
        return True

    def add(self, trace: dict) -> None:
        """Append the rows of ``trace`` (columns as Plant.take_trace gives them)."""
        n = len(trace["time_s"])
        if self.full or n == 0:
            return
        text = _csv_rows(trace)
        if self.written + len(text) > self.limit:
            self.full = True
            self.warn(
                f"the trace reached its limit of {self.limit / 1e6:g} MB at t = {trace['time_s'][0]:.3f} "
                f"s: {self.rows} rows in {self.csv_path}; no more are written (--trace-limit-mb)"
            )
            return
        if self._write(text):
            self.rows += n

    def close(self) -> None:
        """Close the CSV; for .parquet/.mf4 convert it into the file asked for and remove it."""
        if self._fd is not None:
            with contextlib.suppress(OSError):  # refused rows: said by _write, the CSV whole up to them
                os.close(self._fd)
            self._fd = None
        if self.csv_path != self.path and self.error is None:
            write_trace(read_trace_csv(self.csv_path), self.path)
            self.csv_path.unlink()


def _write_parquet(trace: dict, path: Path) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    fields = [
        pa.field(c, pa.int8() if c == "phase" else pa.float64(), metadata={"unit": unit_of(c)})
        for c in TRACE_COLUMNS
    ]
    arrays = [
        pa.array(np.asarray(trace[c], dtype=np.int8 if c == "phase" else np.float64)) for c in TRACE_COLUMNS
    ]
    table = pa.Table.from_arrays(
        [*arrays, pa.array(_phase_names(trace)).dictionary_encode()],
        schema=pa.schema([*fields, pa.field("phase_name", pa.dictionary(pa.int8(), pa.string()))]),
    )
    pq.write_table(table, str(path))


def _write_mf4(trace: dict, path: Path) -> None:
    from asammdf import MDF, Signal

    time = np.asarray(trace["time_s"], dtype=np.float64)
    phase_text: dict[str, object] = {f"val_{i}": i for i in range(len(PHASE_NAMES))}
    phase_text.update({f"text_{i}": name.encode() for i, name in enumerate(PHASE_NAMES)})
    signals = [
        Signal(
            np.asarray(trace[c], dtype=np.int8 if c == "phase" else np.float64),
            time,
            name=c,
            unit=unit_of(c),
            conversion=phase_text if c == "phase" else None,
        )
        for c in TRACE_COLUMNS
        if c != "time_s"
    ]
    with MDF(version="4.10") as mdf:
        mdf.append(signals, comment="dctsim plant trace (SI units)")
        mdf.save(str(path), overwrite=True)
