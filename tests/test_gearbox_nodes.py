"""The whole gearbox's three nodes — gearbox, TCU with the pre-selection layer, the drive-sequence vehicle —
exchanging encoded frames in the lockstep order (batch): the shipped drive sequences, and a log that is the
same byte for byte run to run."""

from __future__ import annotations

import pytest

from dctsim.dbc import Codec
from dctsim.ecu.calibration import load_calibration
from dctsim.ecu.gearbox_tcu import GearboxTcuNode
from dctsim.plant.gearbox_node import WholeGearboxNode
from dctsim.scenarios.nodes.drive import SEQUENCES, DriveVehicle
from dctsim.scenarios.wirings.batch import run_direct


def drive(name: str, clutch: str = "dry"):
    codec = Codec()
    seq = SEQUENCES[name]
    engaged = (seq.start_gear, *seq.preselected)
    gbx = WholeGearboxNode(codec, clutch, engaged)
    tcu = GearboxTcuNode(load_calibration(), codec, engaged=engaged)
    veh = DriveVehicle(codec, seq)
    log: list[tuple[float, int, bytes]] = []
    run_direct((gbx, veh, tcu), codec, 1e-3, seq.duration_s, sink=lambda t, i, d: log.append((t, i, d)))
    return gbx, tcu, veh, log


@pytest.mark.parametrize("clutch", ["dry", "wet"])
def test_a_launch_over_frames_pre_selects_every_gear_up_to_7th(clutch):
    gbx, tcu, veh, _ = drive("launch", clutch)
    assert [g for _, g in veh.shifts] == ["2", "3", "4", "5", "6", "7"]
    assert tcu.manager.faults == [] and gbx.box.engaged_gears()["odd"] == "7"
    for rail, summary in tcu.summary()["rails"].items():
        engagements = [r for r in summary["requests"] if r["request"] == "engage"]
        assert all(r["state"] == "ENGAGED" for r in engagements), rail


def test_the_drive_sequences_end_as_they_should():
    _, _, veh, _ = drive("kick-down")
    assert [g for _, g in veh.shifts] == ["4"]
    _, tcu, _, _ = drive("change-of-mind")
    assert tcu.manager.rails["2/4"].side == "2"
    _, _, veh, _ = drive("coast-down")
    assert [g for _, g in veh.shifts][:3] == ["6", "5", "4"]


def test_the_log_is_the_same_byte_for_byte_run_to_run():
    assert drive("launch")[3] == drive("launch")[3]
