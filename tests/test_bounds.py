"""Inputs that would cost without end are bounded and said in one line: a sweep's grid, its workers, a
replay's loop count, a run's length; and a sweep's workers die with it (SIGKILL included)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import psutil
import pytest

from dctsim.ground.errors import SweepError

DCTSIM = [sys.executable, "-m", "dctsim"]
SWEEP = """
[sweep]
name = "bounds"
seed = 1
samples = {samples}
[base]
clutch = "wet"
shift = "up"
[grid]
{grid}
[random]
alignment = {{ uniform = [0.0, 1.0] }}
"""


def _one_line(args, cwd, needle, code=2):
    proc = subprocess.run(DCTSIM + args, capture_output=True, text=True, cwd=cwd, timeout=120)
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert proc.returncode == code, (args, proc.returncode, proc.stderr)
    assert needle in proc.stderr and "Traceback" not in proc.stderr, proc.stderr
    assert len(lines) == 1, proc.stderr
    return proc


@pytest.mark.parametrize(
    "grid, samples, needle",
    [
        (
            'strategy = ["open-loop"]\n'
            '"plant.hydraulics.supply_bar" = { from = 10, to = 20, steps = 1000000000 }',
            1,
            "steps: must be a whole number from 1 to 100000",
        ),
        (
            '"plant.hydraulics.supply_bar" = { from = 10, to = 20, steps = 1000 }\n'
            '"plant.cone.friction_dynamic" = { from = 0.1, to = 0.14, steps = 1000 }',
            1,
            "1000000 rows",
        ),
        ('strategy = ["open-loop"]', 10**9, "1000000000 rows"),
    ],
    ids=["a billion steps", "a million grid points", "a billion samples"],
)
def test_a_sweep_too_big_to_run_is_one_line_before_it_holds_any_memory(tmp_path, grid, samples, needle):
    from dctsim.scenarios.studies.sweep import load_spec

    path = tmp_path / "big.toml"
    path.write_text(SWEEP.format(samples=samples, grid=grid))
    start = psutil.Process().memory_info().rss
    with pytest.raises(SweepError, match=needle):
        load_spec(path)
    assert psutil.Process().memory_info().rss - start < 200 << 20


def test_more_workers_than_the_machine_can_use_is_one_line_and_forks_nothing(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text(SWEEP.format(samples=2, grid='strategy = ["open-loop"]'))
    _one_line(
        ["sweep", str(path), "--out", str(tmp_path / "o"), "--workers", "100000"],
        tmp_path,
        "--workers 100000: from 1 to",
    )
    assert not (tmp_path / "o").exists()


def test_a_replay_looped_beyond_what_it_can_hold_is_one_line(tmp_path):
    import can

    from dctsim.dbc import Codec

    codec = Codec()
    source = tmp_path / "capture.blf"
    with can.BLFWriter(str(source)) as writer:
        for k in range(100):
            writer.on_message_received(
                can.Message(
                    arbitration_id=codec.frame_id("VEH_ShiftRequest"),
                    data=codec.encode("VEH_ShiftRequest", {"SyncRequest": 0, "TargetGear": 4}),
                    is_extended_id=False,
                    timestamp=k * 1e-3,
                )
            )
    _one_line(
        [
            "replay",
            str(source),
            "--drive",
            "VEH",
            "--loop",
            "1000000000",
            "--export",
            str(tmp_path / "x.asc"),
        ],
        tmp_path,
        "more than a replay plays",
    )


def test_a_sweep_killed_leaves_none_of_its_workers_running(tmp_path):
    """SIGKILL of ``dctsim sweep`` (no handler runs): its pool's workers die with it."""
    path = tmp_path / "s.toml"
    path.write_text(SWEEP.format(samples=400, grid='strategy = ["open-loop"]'))
    proc = subprocess.Popen(
        [
            *DCTSIM,
            "sweep",
            str(path),
            "--out",
            str(tmp_path / "o"),
            "--workers",
            "2",
            "--no-plots",
            "--quiet",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    try:
        me = psutil.Process(proc.pid)
        deadline = time.monotonic() + 60
        workers: list[psutil.Process] = []
        while time.monotonic() < deadline and len(workers) < 2:
            workers = me.children(recursive=True)
            time.sleep(0.05)
        assert len(workers) >= 2, "the sweep's workers never started"
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(10)
        _gone, alive = psutil.wait_procs(workers, timeout=10)
        assert alive == [], [p.pid for p in alive]
    finally:
        if proc.poll() is None:
            proc.kill()
        for p in psutil.Process().children(recursive=True):
            p.kill()


@pytest.mark.parametrize(
    "max_ms, clock, needle",
    [
        ("inf", "batch", "run.max_ms: must be > 0 and finite"),
        ("nan", "batch", "run.max_ms: must be > 0 and finite"),
        ("1e12", "batch", "must be at most"),
        ("4300000", "lockstep", "a lockstep run lasts at most 4290000 ms"),
    ],
)
def test_a_run_longer_than_its_clock_can_count_is_refused_up_front(tmp_path, max_ms, clock, needle):
    path = tmp_path / "long.toml"
    path.write_text(f'[plant]\nclutch = "wet"\n[run]\nmax_ms = {max_ms}\n')
    _one_line(["run", str(path), "--clock", clock, "--out", str(tmp_path / "o")], tmp_path, needle)
    assert not (tmp_path / "o").exists()


def test_a_rig_bound_that_is_no_time_is_refused():
    import dctsim
    from dctsim.ground.errors import RigError

    for bad in (float("inf"), float("nan"), -1.0, 0.0):
        with pytest.raises(RigError, match="a time bound in s"):
            dctsim.Rig(max_s=bad)
    with pytest.raises(RigError, match="over a bus a rig runs at most 3600 s"):
        dctsim.Rig(clock="lockstep", max_s=10_000)


@pytest.mark.parametrize("port", ["70000", "-5"])
def test_a_bus_port_that_is_no_port_is_one_line(tmp_path, port):
    _one_line(["bus", "--port", port], tmp_path, "a TCP port is 0 (a free one) to 65535")
