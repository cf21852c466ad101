"""A sweep on a Dask cluster that loses part of itself: a worker lost mid-sweep is told in the last line (its
rows ran on the others, the table whole); the scheduler lost is one line, exit 1, the finished rows kept
for the resume. The cluster is the docs' loopback-only one: ``dask scheduler --host 127.0.0.1
--no-dashboard`` and ``dask worker … --host 127.0.0.1 --no-dashboard``."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from dctsim.scenarios.studies.sweep import PARTIAL, read_rows

distributed = pytest.importorskip("dask.distributed")
pytestmark = pytest.mark.slow

DASK = str(Path(sys.executable).with_name("dask"))
SPEC = """
[sweep]
name = "lossy"
seed = 3
samples = 120
[base]
clutch = "wet"
shift = "up"
[grid]
strategy = ["open-loop"]
[random]
alignment = { uniform = [0.0, 1.0] }
"""


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Cluster:
    """A scheduler and two workers without nannies (a killed worker stays dead), all on loopback."""

    def __init__(self):
        self.address = f"tcp://127.0.0.1:{_free_port()}"
        port = self.address.rsplit(":", 1)[1]
        quiet = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL}
        self.scheduler = subprocess.Popen(
            [DASK, "scheduler", "--host", "127.0.0.1", "--port", port, "--no-dashboard"], **quiet
        )
        self.workers = [
            subprocess.Popen(
                [
                    DASK,
                    "worker",
                    self.address,
                    "--host",
                    "127.0.0.1",
                    "--no-dashboard",
                    "--no-nanny",
                    "--nthreads",
                    "1",
                ],
                **quiet,
            )
            for _ in range(2)
        ]
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            try:
                with distributed.Client(self.address, timeout=5) as client:
                    if len(client.scheduler_info()["workers"]) == 2:
                        return
            except OSError:
                pass
            time.sleep(0.2)
        self.close()
        raise AssertionError("the Dask cluster did not come up")

    def close(self):
        for p in [*self.workers, self.scheduler]:
            if p.poll() is None:
                p.kill()
            p.wait(10)


def _sweep(tmp_path, address):
    spec = tmp_path / "lossy.toml"
    spec.write_text(SPEC)
    out = tmp_path / "out"
    cmd = [
        sys.executable,
        "-m",
        "dctsim",
        "sweep",
        str(spec),
        "--out",
        str(out),
        "--scheduler",
        address,
        "--no-plots",
    ]
    return out, subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _when_rows(out, n, proc, timeout=120):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and proc.poll() is None:
        if (out / PARTIAL).exists() and len(read_rows(out / PARTIAL)) >= n:
            return True
        time.sleep(0.05)
    return False


def test_a_worker_lost_mid_sweep_is_told_and_the_table_is_whole(tmp_path):
    cluster = Cluster()
    try:
        out, proc = _sweep(tmp_path, cluster.address)
        assert _when_rows(out, 10, proc)
        os.kill(cluster.workers[0].pid, signal.SIGKILL)
        stdout, stderr = proc.communicate(timeout=300)
    finally:
        cluster.close()
    assert proc.returncode == 0, stderr
    assert "on 2 workers, 1 lost during the sweep" in stdout
    assert len(read_rows(out / "results.csv")) == 120


def test_the_scheduler_lost_mid_sweep_is_one_line_and_the_rows_are_kept(tmp_path):
    cluster = Cluster()
    try:
        out, proc = _sweep(tmp_path, cluster.address)
        assert _when_rows(out, 10, proc)
        os.kill(cluster.scheduler.pid, signal.SIGKILL)
        _, stderr = proc.communicate(timeout=300)
    finally:
        cluster.close()
    assert proc.returncode == 1, stderr
    lines = [ln for ln in stderr.splitlines() if ln.strip() and not ln.startswith("[sweep]")]
    lines = [ln for ln in lines if "engagements" not in ln or "lost" in ln]  # the progress bar's lines
    assert any("lost the Dask scheduler" in ln and "run the same command again" in ln for ln in lines), stderr
    assert "Traceback" not in stderr and "CancelledError\n" not in stderr
    assert len(read_rows(out / PARTIAL)) >= 10
