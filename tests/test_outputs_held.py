"""Every file a run writes is its own while it writes: inside its locked output folder or locked itself (the
bus log wherever ``--log`` puts it, an export), never written through a link, onto a FIFO or a device,
and never reported as holding more frames than it does."""

from __future__ import annotations

import os
import sqlite3
import stat
import subprocess
from pathlib import Path

import can
import pytest
from shared import DCTSIM, fifo, link_onto_a_keeper, one_line_exit_2

from dctsim.dbc import Codec
from dctsim.ground.errors import OutputError, OutputInUse
from dctsim.ground.files import FileLock, OutputLock
from dctsim.scenarios.format import load_scenario
from dctsim.scenarios.run.runner import Runner

SCENARIO = '[plant]\nclutch = "wet"\nalignment = 0.25\n[ecu]\nstrategy = "open-loop"\n[run]\nmax_ms = 150\n'


@pytest.fixture
def scenario(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text(SCENARIO)
    return path


def test_a_run_holds_its_bus_log_while_it_runs(tmp_path, scenario):
    """While run A runs, its log is locked: what a second run writing it would take is refused."""
    seen = []

    def on_progress(text):
        if text.startswith("bus ") and not seen:
            try:
                FileLock(tmp_path / "a" / "bus.log")
                seen.append("taken")
            except OutputInUse as exc:
                seen.append(str(exc))

    result = Runner(load_scenario(scenario), clock="lockstep", out=tmp_path / "a", progress=on_progress).run()
    assert result.errors == []
    assert seen and "being written by another run" in seen[0]
    FileLock(tmp_path / "a" / "bus.log").release()  # free once the run has ended


@pytest.mark.parametrize("clock", ["lockstep", "batch"])
def test_a_second_run_logging_into_a_running_runs_log_is_refused_and_the_log_untouched(
    tmp_path, scenario, clock
):
    (tmp_path / "a").mkdir()
    log = tmp_path / "a" / "bus.log"
    log.write_text("run A's frames\n")
    held = FileLock(log)  # as run A holds it while it runs
    try:
        args = ["run", str(scenario), "--clock", clock, "--out", str(tmp_path / "b"), "--log", str(log)]
        one_line_exit_2(args, tmp_path, "being written by another run")
    finally:
        held.release()
    assert log.read_text() == "run A's frames\n"


def test_a_lock_file_planted_as_a_link_is_refused_and_its_target_never_truncated(tmp_path, scenario):
    out = tmp_path / "out"
    out.mkdir()
    precious = tmp_path / "precious.txt"
    precious.write_text("keep me")
    (out / OutputLock.NAME).symlink_to(precious)
    with pytest.raises(OutputError, match="a symbolic link"):
        OutputLock(out)
    one_line_exit_2(["run", str(scenario), "--clock", "batch", "--out", str(out)], tmp_path, "symbolic link")
    assert precious.read_text() == "keep me"


def test_an_output_folder_that_is_a_link_is_refused(tmp_path, scenario):
    real = tmp_path / "real"
    real.mkdir()
    (tmp_path / "out").symlink_to(real)
    one_line_exit_2(
        ["run", str(scenario), "--clock", "batch", "--out", str(tmp_path / "out")], tmp_path, "not a folder"
    )
    assert list(real.iterdir()) == []


def _fifo(tmp_path):
    return fifo(tmp_path, "pipe.log")


def _link(tmp_path):
    return link_onto_a_keeper(tmp_path, "link.log", "precious.log")


@pytest.mark.parametrize(
    "where, needle",
    [
        (lambda tmp_path: "/proc/x.log", "cannot write there"),
        (_fifo, "not a regular file"),
        (_link, "a symbolic link"),
    ],
    ids=["proc", "fifo", "link"],
)
@pytest.mark.parametrize("clock", ["lockstep", "batch"])
def test_a_log_that_cannot_be_a_regular_file_of_the_run_is_one_line(tmp_path, scenario, where, needle, clock):
    log = where(tmp_path)
    before = os.lstat(log) if os.path.lexists(log) else None
    args = ["run", str(scenario), "--clock", clock, "--out", str(tmp_path / "out"), "--log", str(log)]
    one_line_exit_2(args, tmp_path, needle)
    if before is not None:
        after = os.lstat(log)
        assert (stat.S_IFMT(after.st_mode), after.st_ino) == (stat.S_IFMT(before.st_mode), before.st_ino)
    if (tmp_path / "precious.log").exists():
        assert (tmp_path / "precious.log").read_text() == "keep me"


def test_a_drive_on_a_folder_another_run_holds_is_refused(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    held = OutputLock(out)
    try:
        one_line_exit_2(["drive", "kick-down", "--out", str(out)], tmp_path, "in use by another run")
    finally:
        held.release()
    assert sorted(p.name for p in out.iterdir()) == [OutputLock.NAME]


def _capture(path, n):
    codec = Codec()
    with can.BLFWriter(str(path)) as writer:
        for k in range(n):
            writer.on_message_received(
                can.Message(
                    arbitration_id=codec.frame_id("VEH_ShiftRequest"),
                    data=codec.encode("VEH_ShiftRequest", {"SyncRequest": 1, "TargetGear": 4}),
                    is_extended_id=False,
                    timestamp=10.0 + k * 1e-3,
                )
            )


def test_an_sqlite_export_holds_every_frame_it_reports(tmp_path):
    """python-can's SQLite writer drops what is queued beyond a batch of 500 when it stops: the export
    waits for it, and the count it prints is the table's."""
    source = tmp_path / "capture.blf"
    _capture(source, 3000)
    target = tmp_path / "veh.db"
    args = ["replay", str(source), "--export", str(target), "--drive", "VEH"]
    proc = subprocess.run(DCTSIM + args, capture_output=True, text=True, cwd=tmp_path, timeout=180)
    assert proc.returncode == 0, proc.stderr
    reported = int(proc.stdout.split()[1])
    with sqlite3.connect(target) as db:
        rows = db.execute("SELECT COUNT(*) FROM messages").fetchone()[0]
    assert rows == reported == 3000


def test_an_export_onto_a_fifo_is_one_line_and_leaves_it(tmp_path):
    source = tmp_path / "capture.blf"
    _capture(source, 10)
    fifo = _fifo(tmp_path)
    one_line_exit_2(
        ["replay", str(source), "--export", str(fifo), "--drive", "VEH"], tmp_path, "not a regular file"
    )
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode)


def test_a_run_logging_to_sqlite_keeps_every_frame(tmp_path, scenario):
    log = tmp_path / "bus.db"
    result = Runner(load_scenario(scenario), clock="lockstep", out=tmp_path / "out", log=log).run()
    assert result.errors == [] and result.frames_logged > 500
    with sqlite3.connect(log) as db:
        assert db.execute("SELECT COUNT(*) FROM messages").fetchone()[0] == result.frames_logged


def test_a_trace_the_disk_cuts_short_ends_at_a_whole_row_and_fails_the_run(tmp_path):
    """A file size limit (as `ulimit -f`) the bus log fits in and the trace does not: the trace ends at its
    last whole row and the run exits 1 (no PASS on a result cut short)."""
    import resource
    import signal

    def limit():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a write past the limit fails with EFBIG instead
        resource.setrlimit(resource.RLIMIT_FSIZE, (200_000, 200_000))

    path = Path(__file__).resolve().parents[1] / "scenarios/files/table3/wet_up_open_loop_a25.toml"
    proc = subprocess.run(
        [*DCTSIM, "run", str(path), "--clock", "lockstep", "--out", str(tmp_path / "o"), "--quiet"],
        preexec_fn=limit,
        capture_output=True,
        text=True,
        timeout=180,
    )
    assert proc.returncode == 1, proc.stderr
    assert "the trace stops after" in proc.stderr and "Traceback" not in proc.stderr
    text = (tmp_path / "o" / "trace.csv").read_text()
    assert text.endswith("\n")
    width = len(text.splitlines()[0].split(","))
    assert all(len(line.split(",")) == width for line in text.splitlines())
