"""The TCU's NVM file as a public input: the rules of every input file (a regular file of bounded size; a
FIFO, a device, a link or a folder is a one-line error at start, and is never written onto), and any content
— parseable or not — either loads whole with every field in range, or is reported, kept aside byte for byte
and the memory starts empty. A tester reading what was loaded (snapshots, extended data) gets answers."""

from __future__ import annotations

import json
import os
import stat
import subprocess
import sys

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from shared import fifo, link_onto_a_keeper

from dctsim.ecu.diag import dtc as d
from dctsim.ecu.diag.dtc import DtcMemory
from dctsim.ecu.diag.uds import UdsServer
from dctsim.ground.errors import NvmPathError

NUMBER = 0x171300  # P1713 SleeveSignalE2E
KEY = f"{NUMBER:06X}"
SNAPSHOT = {"time_s": 0.5, "sleeve_mm": 3.2, "cylinder1_bar": 12.0, "output_rpm": 2000.0, "state": 1.0}


def _answers(memory: DtcMemory) -> list[bytes | None]:
    """What a tester reads of every DTC: status by mask, each snapshot and extended data record."""
    uds = UdsServer(memory, {})
    out = [uds.handle(bytes([0x19, 0x02, 0xFF]), 0.0), uds.handle(bytes([0x19, 0x0A]), 0.0)]
    for number in memory.records:
        dtc = number.to_bytes(3, "big")
        out.append(uds.handle(bytes([0x19, 0x04]) + dtc + b"\xff", 0.0))
        out.append(uds.handle(bytes([0x19, 0x06]) + dtc + b"\xff", 0.0))
    return out


def _valid(**changes) -> dict:
    record = {
        "status": 0x2F,
        "occurrences": 2,
        "aging": 0,
        "failed_cycles": 1,
        "first": dict(SNAPSHOT),
        "latest": dict(SNAPSHOT),
        "passed_this_cycle": False,
    }
    record.update(changes)
    return {"version": 2, "dtcs": {KEY: record}, "calibration": {}}


CORRUPT = {
    "deep nesting": "[" * 100_000 + "]" * 100_000,
    "occurrences 300": json.dumps(_valid(occurrences=300)),
    "occurrences -1": json.dumps(_valid(occurrences=-1)),
    "negative aging": json.dumps(_valid(aging=-3)),
    "aging beyond the aging cycles": json.dumps(_valid(aging=10**6)),
    "status a string": json.dumps(_valid(status="0x2F")),
    "snapshot of strings": json.dumps(_valid(first={"time_s": "soon"})),
    "snapshot NaN": json.dumps(_valid(latest={"sleeve_mm": float("nan")})),
    "snapshot 1e308": json.dumps(_valid(latest={"sleeve_mm": 1e308})),
    "snapshot a list": json.dumps(_valid(first=[1, 2])),
    "an unknown field": json.dumps(_valid(colour="red")),
    "passed a number": json.dumps(_valid(passed_this_cycle=3)),
    "dtcs a list": json.dumps({"version": 2, "dtcs": [1]}),
    "a key of 30 digits": json.dumps({"version": 2, "dtcs": {"1" * 30: {}}}),
    "calibration NaN": json.dumps({**_valid(), "calibration": {"x": float("nan")}}),
    "not UTF-8": b'{"version": 2, "dtcs": {"\xff\xfe": 1}}',
}


@pytest.mark.parametrize("content", CORRUPT.values(), ids=CORRUPT.keys())
def test_a_corrupt_but_parseable_nvm_file_is_reported_kept_aside_and_the_memory_starts_empty(
    tmp_path, content
):
    nvm = tmp_path / "nvm.json"
    data = content.encode() if isinstance(content, str) else content
    nvm.write_bytes(data)
    memory = DtcMemory(nvm)
    assert memory.problem is not None and "unreadable DTC memory" in memory.problem
    assert "\n" not in memory.problem and len(memory.problem) < 400
    (aside,) = tmp_path.glob("nvm.json.unreadable-*")
    assert aside.read_bytes() == data  # kept as it was, for a look
    assert all(r == d.DtcRecord() for r in memory.records.values())
    assert DtcMemory(nvm).problem is None  # the empty memory was written in its place
    assert all(a is not None for a in _answers(memory))


def test_a_valid_nvm_file_loads_whole_and_its_snapshots_are_read_back(tmp_path):
    nvm = tmp_path / "nvm.json"
    nvm.write_text(json.dumps(_valid()))
    memory = DtcMemory(nvm)
    assert memory.problem is None
    assert memory.records[NUMBER].occurrences == 2 and memory.records[NUMBER].first == SNAPSHOT
    snapshot = UdsServer(memory, {}).handle(bytes([0x19, 0x04]) + NUMBER.to_bytes(3, "big") + b"\x01", 0.0)
    assert snapshot is not None and snapshot[:6] == bytes([0x59, 0x04]) + NUMBER.to_bytes(3, "big") + b"\x2f"


def _fifo(tmp_path):
    return fifo(tmp_path, "fifo")


def _link(tmp_path):
    return link_onto_a_keeper(tmp_path, "nvm-link.json", "precious.txt")


def _folder(tmp_path):
    path = tmp_path / "a-folder"
    path.mkdir()
    return path


def _big(tmp_path):
    path = tmp_path / "big.json"
    with open(path, "wb") as fh:
        fh.truncate(64 << 20)  # sparse: 64 MiB of zeros
    return path


@pytest.mark.parametrize(
    "make, needle",
    [
        (_fifo, "not a regular file"),
        (_link, "a symbolic link"),
        (_folder, "not a regular file"),
        (_big, "more than an NVM file can be"),
        (lambda tmp_path: "/dev/zero", "not a regular file"),
    ],
    ids=["fifo", "symlink", "folder", "64 MiB", "/dev/zero"],
)
def test_an_nvm_path_that_is_no_regular_file_is_one_line_and_is_left_as_it_was(tmp_path, make, needle):
    path = make(tmp_path)
    before = os.lstat(path)
    with pytest.raises(NvmPathError, match=needle):
        DtcMemory(type(tmp_path)(path))
    after = os.lstat(path)
    assert (stat.S_IFMT(after.st_mode), after.st_ino, after.st_size) == (
        stat.S_IFMT(before.st_mode),
        before.st_ino,
        before.st_size,
    )
    if os.path.islink(path):
        assert (tmp_path / "precious.txt").read_text() == "keep me"


def test_the_tcu_given_a_fifo_as_its_nvm_exits_2_in_one_line_at_once(tmp_path):
    fifo = _fifo(tmp_path)
    scenario = tmp_path / "s.toml"
    scenario.write_text('[plant]\nclutch = "wet"\n')
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "dctsim",
            "ecu",
            "--scenario",
            str(scenario),
            "--nvm",
            str(fifo),
            "--bus",
            "virtual",
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "not a regular file" in lines[0] and "Traceback" not in proc.stderr
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode)


@pytest.mark.skipif(os.geteuid() != 0, reason="making a device node needs root")
def test_a_device_given_as_the_nvm_is_never_replaced_by_a_file(tmp_path):
    device = tmp_path / "null"
    os.mknod(device, 0o666 | stat.S_IFCHR, os.makedev(1, 3))  # /dev/null's numbers, in the test's folder
    with pytest.raises(NvmPathError, match="not a regular file"):
        DtcMemory(device)
    assert stat.S_ISCHR(os.lstat(device).st_mode)


def test_an_nvm_file_that_becomes_a_link_while_the_tcu_runs_is_not_written_through(tmp_path):
    nvm = tmp_path / "nvm.json"
    memory = DtcMemory(nvm)
    assert memory.save()
    target = tmp_path / "precious.txt"
    target.write_text("keep me")
    nvm.unlink()
    nvm.symlink_to(target)
    memory.report("SleeveSignalE2E", True, SNAPSHOT)
    assert target.read_text() == "keep me" and nvm.is_symlink()
    assert "a symbolic link" in (memory.problem or "")


# -- any content: hypothesis -------------------------------------------------------------------------------
JSON = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(min_value=-(2**70), max_value=2**70)
    | st.floats(allow_nan=True, allow_infinity=True)
    | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=4),
    max_leaves=20,
)
FIELD_VALUES = JSON | st.integers(min_value=-5, max_value=300)
RECORDS = st.fixed_dictionaries(
    {},
    optional={
        name: FIELD_VALUES
        | (
            st.dictionaries(st.sampled_from(sorted(SNAPSHOT)), JSON, max_size=4)
            if name in ("first", "latest")
            else FIELD_VALUES
        )
        for name in (
            "status",
            "occurrences",
            "aging",
            "failed_cycles",
            "first",
            "latest",
            "passed_this_cycle",
        )
    },
)
DOCUMENTS = st.one_of(
    JSON,
    st.fixed_dictionaries(
        {
            "version": st.sampled_from([1, 2, 3, "2"]),
            "dtcs": st.dictionaries(st.sampled_from([KEY, "171100", "ZZ"]), RECORDS, max_size=3),
        },
        optional={"calibration": st.dictionaries(st.text(max_size=8), JSON, max_size=3)},
    ),
)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(document=DOCUMENTS)
def test_any_nvm_content_loads_whole_or_is_reported_and_kept_aside(tmp_path_factory, document):
    folder = tmp_path_factory.mktemp("nvm")
    nvm = folder / "nvm.json"
    data = json.dumps(document, allow_nan=True).encode()
    nvm.write_bytes(data)
    memory = DtcMemory(nvm)
    if memory.problem is None:
        for r in memory.records.values():  # every field in its range
            assert 0 <= r.status <= 0xFF and 0 <= r.occurrences <= 255 and 0 <= r.aging <= d.AGING_CYCLES
            for snap in (r.first, r.latest):
                assert snap is None or all(abs(v) <= d.MAX_SNAPSHOT_MAGNITUDE for v in snap.values())
    else:
        (aside,) = folder.glob("nvm.json.unreadable-*")
        assert aside.read_bytes() == data
        assert all(r == d.DtcRecord() for r in memory.records.values())
    assert all(a is not None for a in _answers(memory))
    memory.report("SleeveSignalE2E", True, SNAPSHOT)
    assert DtcMemory(nvm).problem is None  # what it writes, it reads back


def test_the_nvm_is_written_with_the_umask_and_its_rename_synced_to_the_folder(tmp_path, monkeypatch):
    synced = []
    real_fsync = os.fsync

    def fsync(fd):
        synced.append(stat.S_ISDIR(os.fstat(fd).st_mode))
        real_fsync(fd)

    monkeypatch.setattr(os, "fsync", fsync)
    nvm = tmp_path / "nvm.json"
    DtcMemory(nvm).save()
    assert synced == [False, True]  # the file, then its folder after the rename
    assert stat.S_IMODE(nvm.stat().st_mode) == 0o666 & ~_umask()


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask
