"""The whole gearbox's three nodes — gearbox, TCU with the pre-selection layer, the drive-sequence vehicle —
exchanging encoded frames in the lockstep order (batch): the shipped drive sequences, and a log that is the
same byte for byte run to run."""

from __future__ import annotations

from pathlib import Path

import pytest

from dctsim.dbc import Codec
from dctsim.scenarios.nodes.vehicle import SEQUENCES
from dctsim.scenarios.run.batch import run_direct
from dctsim.scenarios.wirings.drive import build


def drive(name: str, clutch: str = "dry"):
    codec = Codec()
    seq = SEQUENCES[name]
    gbx, veh, tcu = (build(role, seq, clutch, codec) for role in ("GBX", "VEH", "TCU"))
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


def test_a_launch_in_lockstep_over_the_bus_is_byte_identical_run_to_run_and_to_batch(tmp_path):
    """The three nodes as processes on the local bus, the time master ticking: every pre-selection engaged
    with its phases reported per rail, the log the same byte for byte in a second run, and its node frames
    those of the batch run."""
    from dctsim.scenarios.wirings.drive import run_drive

    first = run_drive("launch", "dry", "lockstep", tmp_path / "a")
    second = run_drive("launch", "dry", "lockstep", tmp_path / "b")
    batch = run_drive("launch", "dry", "batch", tmp_path / "c")
    assert [s["gear"] for s in first.shifts] == ["2", "3", "4", "5", "6", "7"]
    assert first.log_path.read_bytes() == second.log_path.read_bytes()
    clock = {f" {i:03X}#" for i in range(1, 6)}  # SIM_Tick, SIM_Control, the acks: lockstep's own
    node_frames = [
        line for line in first.log_path.read_text().splitlines() if not any(c in line for c in clock)
    ]
    assert node_frames == batch.log_path.read_text().splitlines()
    engaged = [
        episode
        for body in first.summaries["GBX"]["rails"].values()
        for episodes in body["episodes"].values()
        for episode in episodes
        if episode["engaged"] is not None
    ]
    assert len(engaged) == 6  # 2nd … 7th, each with every phase
    assert all(None not in (e["cone_contact"], e["synchronised"], e["hub_contact"]) for e in engaged)


@pytest.mark.parametrize("clutch", ["wet", "dry"])
def test_the_paper_s_4th_gear_pre_selected_in_the_whole_gearbox_is_the_table3_engagement(clutch):
    """3rd carrying the engine at the parameter set's 3000 rpm output, the schedule pre-selects 4th at once:
    the engagement (phases and duration from the TCU's command) is Table 3's open-loop θ_H = δ/4 case of the
    single synchroniser within 0.1 ms — over the whole gearbox's own messages and TCU layer."""
    from dctsim.scenarios.format import load_scenario
    from dctsim.scenarios.nodes.vehicle import DriveSequence, DriveStep
    from dctsim.scenarios.run.batch import run_sequence

    here = Path(__file__).resolve().parents[1] / "scenarios" / "files" / "table3"
    (single,), _ = run_sequence(load_scenario(here / f"{clutch}_up_open_loop_a25.toml"))
    codec = Codec()
    seq = DriveSequence("paper-4th", "3", 3000.0, (DriveStep(0.0, 0.0, 0.3),), 0.4)
    gbx, veh, tcu = (build(role, seq, clutch, codec) for role in ("GBX", "VEH", "TCU"))
    run_direct((gbx, veh, tcu), codec, 1e-3, seq.duration_s)
    (request,) = [r for r in tcu.manager.rails["2/4"].controller.records if r["request"] == "engage"]
    (episode,) = gbx.box.rails["2/4"].plants["4"].episodes()
    for phase, at_ms in single.phases.items():
        assert (episode[phase] - request["requested_s"]) * 1e3 == pytest.approx(at_ms, abs=0.1), phase
    assert request["engagement_time_s"] * 1e3 == single.ecu_engagement_time_ms


def test_a_change_of_mind_in_real_time_ends_in_2nd(tmp_path):
    """The one real-time test of the whole gearbox (bounded: 0.8 s of sequence, the SIL timing profile's
    input timeouts): three processes on their own clocks, the change of mind done as in lockstep."""
    from dctsim.scenarios.wirings.drive import run_drive

    result = run_drive("change-of-mind", "wet", "realtime", tmp_path)
    rails = result.summaries["TCU"]["rails"]
    assert rails["2/4"]["side"] == "2" and rails["2/4"]["state"] == "ENGAGED", rails["2/4"]
    assert result.summaries["GBX"]["engaged"]["even"] == "2"
    assert all(result.summaries[r]["clock"]["ticks"] >= 800 for r in ("GBX", "TCU", "VEH"))


def _dtcs(tcu) -> dict[int, int]:
    """ReadDTCInformation 0x02 (mask 0xFF) of the TCU's UDS server, built and read with udsoncan."""
    from udsoncan import Request, Response
    from udsoncan.services import ReadDTCInformation

    request = Request(ReadDTCInformation, subfunction=0x02, data=bytes([0xFF]))
    response = Response.from_payload(tcu.diag.uds.handle(request.get_payload(), 1.0))
    ReadDTCInformation.interpret_response(response, subfunction=0x02)
    return {dtc.id: dtc.status.get_byte_as_int() for dtc in response.service_data.dtcs}


def _run_with(seq, prepare=None, clutch="dry"):
    codec = Codec()
    gbx, veh, tcu = (build(role, seq, clutch, codec) for role in ("GBX", "VEH", "TCU"))
    if prepare is not None:
        prepare(gbx)
    run_direct((gbx, veh, tcu), codec, 1e-3, seq.duration_s)
    return gbx, tcu


def test_each_interlock_leaves_its_fault_and_its_confirmed_dtc():
    from dctsim.ecu.diag.dtc import BY_FAULT, CONFIRMED
    from dctsim.scenarios.nodes.vehicle import DriveSequence, DriveStep

    driven = DriveSequence("driven", "3", 1200.0, (DriveStep(0.0, 0.0, 0.3, "5"),), 0.3)
    _, tcu = _run_with(driven)
    assert tcu.manager.faults[0][1:] == ("PRESELECT_ON_DRIVEN_SHAFT", "5")
    assert _dtcs(tcu)[BY_FAULT["PreselectOnDrivenShaft"].number] & CONFIRMED

    stuck = SEQUENCES["kick-down"]
    gbx, tcu = _run_with(stuck, lambda g: g.box.seize("6/R"))
    assert ("RAIL_NOT_IN_NEUTRAL", "6/R") in [f[1:] for f in tcu.manager.faults]
    assert _dtcs(tcu)[BY_FAULT["RailNotInNeutral"].number] & CONFIRMED
    assert gbx.box.engaged_gears() == {"odd": "7", "even": "6"}  # made safe: nothing else moved

    blind = DriveSequence("blind", "3", 1200.0, (DriveStep(0.0, 0.0, 0.3),), 0.3)
    gbx, tcu = _run_with(blind, lambda g: g.fail_sensor("1/3"))  # a rail of the driving shaft
    assert tcu.manager.rails["2/4"].controller.state.name == "ENGAGED"  # 4th pre-selected all the same
    dtcs = _dtcs(tcu)
    assert dtcs[BY_FAULT["Rail13Position"].number] & CONFIRMED
    assert not dtcs.get(BY_FAULT["Rail24Position"].number, 0) & CONFIRMED

    gbx, tcu = _run_with(blind, lambda g: g.fail_sensor("2/4", at_s=0.03))  # mid-engagement of 4th
    rail = tcu.manager.rails["2/4"].controller
    assert rail.state.name == "SAFE_STATE" and rail.fault.name == "SLEEVE_IMPLAUSIBLE"
    assert tcu.commands["2/4"] == (False, False)  # both solenoids off
    assert _dtcs(tcu)[BY_FAULT["Rail24Position"].number] & CONFIRMED
    assert gbx.box.engaged_gears()["odd"] == "3"  # the driving shaft goes on


def test_each_rail_runs_the_strategy_it_is_given():
    from dctsim.scenarios.wirings.drive import run_drive, strategies_of

    result = run_drive("kick-down", "wet", strategies=strategies_of(["2/4=sleeve-override"]))
    assert [s["gear"] for s in result.shifts] == ["4"]
    (engagement,) = result.engagements["2/4"]
    assert engagement["state"] == "ENGAGED"
    rails = result.summaries["TCU"]["rails"]
    assert {r: body["strategy"] for r, body in rails.items()} == {
        "1/3": "open-loop",
        "5/7": "open-loop",
        "2/4": "sleeve-override",
        "6/R": "open-loop",
    }
    from dctsim.ground.errors import UserError

    with pytest.raises(UserError, match="no rail '9/9'"):
        strategies_of(["9/9=open-loop"])
