"""``dctsim sweep``: grids and Monte Carlo draws of batch engagements, on a process pool or a Dask cluster.

Rooms: :mod:`.spec` (the sweep file and its validation), :mod:`.rows` (one row = one engagement, and the
CSV table), :mod:`.stats` (summary and sensitivity), :mod:`.execute` (executors, resume, outputs). The
format of a sweep file is documented in :mod:`.spec`.
"""

from dctsim.ground.errors import SweepError
from dctsim.scenarios.studies.sweep.execute import (
    PARTIAL,
    SweepResult,
    make_executor,
    run_sweep,
    write_outputs,
)
from dctsim.scenarios.studies.sweep.rows import (
    OUTPUT_COLUMNS,
    columns,
    read_rows,
    row_inputs,
    run_chunk,
    run_row,
)
from dctsim.scenarios.studies.sweep.spec import CATEGORICAL, DRAG_SCALE, Spec, check_base, load_spec
from dctsim.scenarios.studies.sweep.stats import group_axes, sensitivity, summarise

__all__ = [
    "CATEGORICAL",
    "DRAG_SCALE",
    "OUTPUT_COLUMNS",
    "PARTIAL",
    "Spec",
    "SweepError",
    "SweepResult",
    "check_base",
    "columns",
    "group_axes",
    "load_spec",
    "make_executor",
    "read_rows",
    "row_inputs",
    "run_chunk",
    "run_row",
    "run_sweep",
    "sensitivity",
    "summarise",
    "write_outputs",
]
