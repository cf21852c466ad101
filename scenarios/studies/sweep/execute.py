"""Running a sweep: its rows on an executor — a local process pool or a Dask cluster's, one code path over
``concurrent.futures`` — appended to ``OUT/rows.partial.csv`` as chunks finish (an interrupted sweep keeps
them and the same call resumes), then the table and summary written."""

from __future__ import annotations

import contextlib
import json
import logging
import os
import time
from collections.abc import Callable
from concurrent.futures import (
    FIRST_COMPLETED,
    BrokenExecutor,
    CancelledError,
    Executor,
    ProcessPoolExecutor,
    wait,
)
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, cast
from urllib.parse import urlparse

from dctsim.ground.errors import SweepError, SweepLost
from dctsim.ground.files import atomic_file, write_atomic
from dctsim.ground.lifetime import worker_dies_with
from dctsim.scenarios.studies.sweep.rows import columns, normalise, read_rows, rows_csv, run_chunk
from dctsim.scenarios.studies.sweep.spec import Spec
from dctsim.scenarios.studies.sweep.stats import sensitivity, summarise
from dctsim.scenarios.transport.bus import is_loopback

PARTIAL = "rows.partial.csv"


def _chunks(indices: list[int], size: int) -> list[list[int]]:
    return [indices[i : i + size] for i in range(0, len(indices), size)]


def _quiet_dask() -> None:
    """Dask logs a traceback for each connection it loses (its own handler on ``distributed``, and levels on
    its modules' loggers): a lost scheduler is said by the sweep, in one line."""
    silent = logging.CRITICAL + 1
    for name in list(logging.root.manager.loggerDict):
        if name.split(".")[0] in ("distributed", "tornado", "asyncio"):
            logging.getLogger(name).setLevel(silent)
    for name in ("distributed", "tornado"):
        for handler in logging.getLogger(name).handlers:
            handler.setLevel(silent)


def _loopback_scheduler(address: str, allow_remote: bool) -> None:
    host = urlparse(address).hostname if "://" in address else address.rsplit(":", 1)[0]
    if not host:
        raise SweepError(f"--scheduler {address}: expected tcp://HOST:PORT")
    if not is_loopback(host) and not allow_remote:
        raise SweepError(
            f"--scheduler {address}: not a loopback address; dctsim talks to other hosts only with "
            f"--allow-remote"
        )


@dataclass
class SweepResult:
    spec: Spec
    rows: list[dict]
    summary: list[dict]
    sensitivity: list[dict]
    out: Path
    files: list[Path] = field(default_factory=list)
    resumed: int = 0
    wall_s: float = 0.0
    workers: int = 1
    workers_lost: int = 0  # of a Dask cluster's, during the sweep (their rows ran on the others)

    def to_json(self) -> dict[str, Any]:
        return {
            "name": self.spec.name,
            "rows": len(self.rows),
            "resumed_rows": self.resumed,
            "summary": self.summary,
            "sensitivity": self.sensitivity,
            "out": str(self.out),
            "files": [str(p) for p in self.files],
            "wall_s": round(self.wall_s, 3),
            "workers": self.workers,
            "workers_lost": self.workers_lost,
            "engagements_per_s": round(self.rate, 2) if self.wall_s else None,
        }

    @property
    def rate(self) -> float:
        """Engagements run per second of this run's wall time: the resumed rows were run before, not now."""
        return (len(self.rows) - self.resumed) / self.wall_s if self.wall_s else 0.0


CONNECT_TIMEOUT_S = 10.0
#: a local pool's workers at most, per core
MAX_WORKERS_PER_CORE = 4


def make_executor(
    workers: int | None,
    scheduler: str | None,
    allow_remote: bool = False,
    connect_timeout_s: float = CONNECT_TIMEOUT_S,
) -> tuple[Executor, Callable[[], None], int]:
    """(executor, close, worker count): a local process pool, or a Dask cluster's executor (given up
    after ``connect_timeout_s`` seconds). A Dask executor's ``live_workers()`` counts the cluster's workers
    now (a worker lost during the sweep is told)."""
    if scheduler:
        _loopback_scheduler(scheduler, allow_remote)
        try:
            from dask.distributed import Client
        except ImportError:
            raise SweepError("--scheduler needs Dask: pip install 'dctsim[dask]'") from None
        _quiet_dask()
        try:
            client = Client(scheduler, timeout=connect_timeout_s)
        except (OSError, TimeoutError) as exc:
            raise SweepError(f"--scheduler {scheduler}: cannot connect: {exc}") from None
        n = max(1, sum(w.get("nthreads", 1) for w in client.scheduler_info()["workers"].values()))
        executor = client.get_executor(pure=False)

        def live_workers() -> int:
            return sum(w.get("nthreads", 1) for w in client.scheduler_info()["workers"].values())

        executor.live_workers = live_workers
        return executor, client.close, n
    cores = os.cpu_count() or 1
    if workers is not None and not 1 <= workers <= MAX_WORKERS_PER_CORE * cores:
        raise SweepError(
            f"--workers {workers}: from 1 to {MAX_WORKERS_PER_CORE * cores} on this machine's {cores} cores "
            f"(more processes than that only wait for a core)"
        )
    n = workers or cores
    # each worker dies with this process (a SIGKILL of the sweep leaves none running)
    pool = ProcessPoolExecutor(max_workers=n, initializer=worker_dies_with, initargs=(os.getpid(),))
    return pool, lambda: pool.shutdown(wait=True, cancel_futures=True), n


def run_sweep(
    spec: Spec,
    out: str | Path,
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    allow_remote: bool = False,
    connect_timeout_s: float = CONNECT_TIMEOUT_S,
    executor: Executor | None = None,
    fresh: bool = False,
    chunk: int | None = None,
    on_start: Callable[[int], None] | None = None,
    on_progress: Callable[[int, int, int], None] | None = None,
) -> SweepResult:
    """Run every row not yet in ``OUT/rows.partial.csv`` (resume), then write the table and summary.
    Nothing is written before the executor is up (a scheduler that cannot be reached leaves no files);
    ``on_start(workers)`` is called then, ``on_progress(done, total, done_before)`` as rows finish
    (``done_before``: the rows resumed)."""
    out = Path(out)
    partial, meta = out / PARTIAL, out / "sweep.meta.json"
    fingerprint = spec.fingerprint()
    done: dict[int, dict] = {}
    resume = partial.exists() and not fresh
    if resume:
        old = json.loads(meta.read_text()) if meta.exists() else {}
        if old.get("fingerprint") != fingerprint:
            raise SweepError(
                f"{partial}: rows of a different sweep (the file changed); use --fresh to start over"
            )
        done = {r["index"]: r for r in read_rows(partial) if r["index"] < spec.rows}
    todo = [i for i in range(spec.rows) if i not in done]
    close = None
    n_workers = 1
    if executor is None and todo:
        executor, close, n_workers = make_executor(workers, scheduler, allow_remote, connect_timeout_s)
    if on_start is not None:
        on_start(n_workers)
    start = time.perf_counter()
    resumed = len(done)
    lost = 0  # of a Dask cluster's workers, during the sweep
    try:
        out.mkdir(parents=True, exist_ok=True)
        if not resume:
            write_atomic(meta, json.dumps({"name": spec.name, "fingerprint": fingerprint, "rows": spec.rows}))
            write_atomic(partial, rows_csv(spec, []))
        if todo:
            assert executor is not None
            size = chunk or max(1, min(64, len(todo) // (n_workers * 8) or 1))
            with open(partial, "a", encoding="utf-8") as sink:
                pending = {executor.submit(run_chunk, spec, c) for c in _chunks(todo, size)}
                while pending:
                    finished, pending = wait(pending, return_when=FIRST_COMPLETED)
                    for fut in finished:
                        rows = _result(fut, scheduler, len(done), partial)
                        sink.write(rows_csv(spec, rows, header=False))
                        sink.flush()
                        for r in rows:
                            done[r["index"]] = r
                        if on_progress is not None:
                            on_progress(len(done), spec.rows, resumed)
            live = getattr(executor, "live_workers", None)
            if live is not None:
                with contextlib.suppress(Exception):  # the cluster's own bookkeeping: a figure, not a row
                    lost = max(0, n_workers - live())
    finally:
        if close is not None:
            close()
    rows = [normalise(done[i]) for i in range(spec.rows)]
    result = SweepResult(
        spec,
        rows,
        summarise(spec, rows),
        sensitivity(spec, rows),
        out,
        resumed=spec.rows - len(todo),
        wall_s=time.perf_counter() - start,
        workers=n_workers,
        workers_lost=lost,
    )
    result.files = write_outputs(result)
    partial.unlink(missing_ok=True)
    meta.unlink(missing_ok=True)
    return result


def _result(fut: Any, scheduler: str | None, kept: int, partial: Path) -> list[dict]:
    """A chunk's rows; the executor lost (the Dask scheduler gone, the local pool broken) is one line that
    says what was kept."""
    try:
        return cast(list[dict], fut.result())
    except (CancelledError, BrokenExecutor, OSError, TimeoutError) as exc:
        what = f"the Dask scheduler {scheduler}" if scheduler else "the local worker pool"
        raise SweepLost(
            f"lost {what} ({type(exc).__name__}); {kept} finished engagements kept in {partial}; run the "
            f"same command again to resume"
        ) from None


def write_outputs(result: SweepResult) -> list[Path]:
    """``results.csv``, ``summary.json`` and (with pyarrow) ``results.parquet`` of a sweep; their paths."""
    out, spec = result.out, result.spec
    files = [out / "results.csv", out / "summary.json"]
    write_atomic(files[0], rows_csv(spec, result.rows))
    write_atomic(
        files[1],
        json.dumps(
            {
                "name": spec.name,
                "rows": len(result.rows),
                "summary": result.summary,
                "sensitivity": result.sensitivity,
            },
            indent=2,
        ),
    )
    try:
        import pyarrow  # noqa: F401
    except ImportError:
        pass
    else:
        files.append(_write_parquet(result, out / "results.parquet"))
    return files


def _write_parquet(result: SweepResult, path: Path) -> Path:
    import pyarrow as pa
    import pyarrow.parquet as pq

    cols = columns(result.spec)
    table = pa.table({c: [r.get(c) for r in result.rows] for c in cols})
    with atomic_file(path) as tmp:
        pq.write_table(table, tmp)
    return path
