"""A bus log stays whole: a frame its format cannot hold is counted and skipped, never the reason a log is
cut short or a frame cut to 8 bytes."""

from __future__ import annotations

import can
import pytest

from dctsim.dbc import Codec
from dctsim.scenarios.run.buslog import BusLog

ODD = [
    can.Message(arbitration_id=0x10, data=bytes(300), is_extended_id=False, check=False),  # no CAN frame
    can.Message(arbitration_id=0x11, data=bytes(65), is_fd=True, is_extended_id=False, check=False),
    can.Message(arbitration_id=0x12, data=bytes(12), is_extended_id=False, check=False),  # 12 bytes, not FD
    can.Message(arbitration_id=0x13, data=bytes(64), is_fd=True, is_extended_id=False),
    can.Message(arbitration_id=0x14, is_remote_frame=True, dlc=4, is_extended_id=False),
    can.Message(arbitration_id=0x15, is_error_frame=True, is_extended_id=False),
]


@pytest.mark.parametrize("suffix", [".blf", ".mf4", ".asc", ".trc", ".csv", ".log"])
def test_a_frame_the_format_cannot_hold_is_counted_and_the_log_stays_whole(tmp_path, suffix):
    if suffix == ".mf4":
        pytest.importorskip("asammdf")
    path = tmp_path / f"bus{suffix}"
    log = BusLog(path, Codec())
    log.started = True
    good = [can.Message(arbitration_id=0x200 + k, data=bytes([k]), is_extended_id=False) for k in range(20)]
    for k, msg in enumerate(good):
        log.record(msg, sim_time=k * 1e-3)
        if k == 5:
            for odd in ODD:
                log.record(odd, sim_time=k * 1e-3)
        log.end_phase()
    log.close()
    back = list(can.LogReader(str(path)))
    held = 3 if suffix != ".trc" else 0  # the FD, remote and error frames, where the format holds them
    assert [m.arbitration_id for m in back if m.arbitration_id >= 0x200] == [m.arbitration_id for m in good]
    assert len(back) == len(good) + held
    assert all(len(m.data) <= 64 for m in back)
    not_logged = sum(log.not_logged.values())
    assert not_logged == len(ODD) - held
    assert log.frames_logged == len(good) + held
    (note,) = log.notes()
    assert note.startswith(f"{not_logged} frames not in the {suffix} log: ") and "3 no CAN frame" in note
