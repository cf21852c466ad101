"""The whole gearbox's three nodes — gearbox, TCU with the pre-selection layer, the drive's vehicle —
exchanging encoded frames in the lockstep order (batch): the shipped drives, and a log that is the same byte
for byte run to run, and a run over the bus that is batch's."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from dctsim.dbc import Codec
from dctsim.scenarios.format import Drive, DriveStep, Scenario, load_scenario
from dctsim.scenarios.nodes.assembly import build_nodes
from dctsim.scenarios.run import Runner, batch
from dctsim.scenarios.run.batch import run_direct

ROOT = Path(__file__).resolve().parents[1]
DRIVES = ROOT / "scenarios" / "files" / "drive"


def shipped(name: str, clutch: str = "dry") -> Scenario:
    return load_scenario(DRIVES / f"{name}.toml").with_(clutch=clutch)


def drive(name: str, clutch: str = "dry"):
    codec = Codec()
    sc = shipped(name, clutch)
    nodes = build_nodes(sc, codec)
    log: list[tuple[float, int, bytes]] = []
    run_direct(nodes, codec, nodes.period_s, sc.max_s, sink=lambda t, i, d: log.append((t, i, d)))
    return nodes.gearbox, nodes.ecu, nodes.requester, log


@pytest.mark.parametrize("clutch", ["dry", "wet"])
def test_a_launch_over_frames_pre_selects_every_gear_up_to_7th(clutch):
    gbx, tcu, veh, _ = drive("launch", clutch)
    assert [g for _, g in veh.shifts] == ["2", "3", "4", "5", "6", "7"]
    assert tcu.manager.faults == [] and gbx.box.engaged_gears()["odd"] == "7"
    for rail, summary in tcu.summary()["rails"].items():
        engagements = [r for r in summary["requests"] if r["request"] == "engage"]
        assert all(r["state"] == "Engaged" for r in engagements), rail


def test_the_drive_sequences_end_as_they_should():
    _, _, veh, _ = drive("kick-down")
    assert [g for _, g in veh.shifts] == ["4"]
    _, tcu, _, _ = drive("change-of-mind")
    assert tcu.manager.rails["2/4"].side == "2"
    _, _, veh, _ = drive("coast-down")
    assert [g for _, g in veh.shifts][:3] == ["6", "5", "4"]


def test_the_log_is_the_same_byte_for_byte_run_to_run():
    assert drive("launch")[3] == drive("launch")[3]


def _node_lines(log: Path) -> list[str]:
    clock = {f" {i:03X}#" for i in range(1, 6)}  # SIM_Tick, SIM_Control, the acks: lockstep's own
    return [line for line in log.read_text().splitlines() if not any(c in line for c in clock)]


def test_a_launch_in_lockstep_over_the_bus_is_byte_identical_run_to_run_and_to_batch(tmp_path):
    """The three nodes as processes on the local bus, the time master ticking: every pre-selection engaged
    with its phases reported per rail, the log the same byte for byte in a second run, and its node frames
    those of the batch run."""
    sc = shipped("launch")
    first = Runner(sc, clock="lockstep", out=tmp_path / "a").run()
    second = Runner(sc, clock="lockstep", out=tmp_path / "b").run()
    in_batch = batch.run(sc, out=tmp_path / "c")
    assert first.ok and [s["gear"] for s in first.shifts] == ["2", "3", "4", "5", "6", "7"]
    assert Path(first.log).read_bytes() == Path(second.log).read_bytes()
    assert _node_lines(Path(first.log)) == Path(in_batch.log).read_text().splitlines()
    assert first.shifts == in_batch.shifts and first.to_json()["rails"] == in_batch.to_json()["rails"]
    gbx = json.loads((tmp_path / "a" / "GBX.json").read_text())
    engaged = [
        episode
        for body in gbx["rails"].values()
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
    from dctsim.scenarios.run.batch import run_sequence

    (single,), _ = run_sequence(
        load_scenario(ROOT / "scenarios" / "files" / "table3" / f"{clutch}_up_open_loop_a25.toml")
    )
    sc = Scenario(
        name="paper-4th",
        clutch=clutch,
        max_s=0.4,
        configuration="gearbox",
        drive=Drive("3", 3000.0, (DriveStep(0.0, 0.0, 0.3),)),
    )
    result = batch.run(sc)
    (engagement,) = [e for e in result.rails["2/4"] if e.gear == "4"]
    for phase, at_ms in single.phases.items():
        assert engagement.phases[phase] == pytest.approx(at_ms, abs=0.1), phase
    assert engagement.engagement_time_ms == single.ecu_engagement_time_ms


@pytest.mark.slow
def test_a_change_of_mind_in_real_time_ends_in_2nd(tmp_path):
    """The one real-time test of the whole gearbox (bounded: 0.8 s of drive, the SIL timing profile's
    input timeouts): three processes on their own clocks, the change of mind done as in lockstep."""
    result = Runner(
        shipped("change-of-mind", "wet").with_(timing="sil"), clock="realtime", out=tmp_path
    ).run()
    rails = json.loads((tmp_path / "TCU.json").read_text())["rails"]
    assert rails["2/4"]["side"] == "2" and rails["2/4"]["state"] == "Engaged", rails["2/4"]
    assert json.loads((tmp_path / "GBX.json").read_text())["engaged"]["even"] == "2"
    assert result.nodes["VEH"]["ticks"] >= 800  # the drive ran to its end on the vehicle's own clock
    assert all(result.nodes[r]["ticks"] > 0 for r in ("GBX", "TCU"))


def _dtcs(tcu) -> dict[int, int]:
    """ReadDTCInformation 0x02 (mask 0xFF) of the TCU's UDS server, built and read with udsoncan."""
    from udsoncan import Request, Response
    from udsoncan.services import ReadDTCInformation

    request = Request(ReadDTCInformation, subfunction=0x02, data=bytes([0xFF]))
    response = Response.from_payload(tcu.diag.uds.handle(request.get_payload(), 1.0))
    ReadDTCInformation.interpret_response(response, subfunction=0x02)
    return {dtc.id: dtc.status.get_byte_as_int() for dtc in response.service_data.dtcs}


def _run_with(sc: Scenario, prepare=None):
    codec = Codec()
    nodes = build_nodes(sc, codec)
    if prepare is not None:
        prepare(nodes.gearbox)
    run_direct(nodes, codec, nodes.period_s, sc.max_s)
    return nodes.gearbox, nodes.ecu


def _drive(gear: str, rpm: float, request: str | None = None, max_ms: float = 300.0) -> Scenario:
    return Scenario(
        name="drive",
        clutch="dry",
        max_s=max_ms * 1e-3,
        configuration="gearbox",
        drive=Drive(gear, rpm, (DriveStep(0.0, 0.0, 0.3, request),)),
    )


def test_each_interlock_leaves_its_fault_and_its_confirmed_dtc():
    from dctsim.ecu.diag.dtc import BY_FAULT, CONFIRMED

    _, tcu = _run_with(_drive("3", 1200.0, "5"))
    assert tcu.manager.faults[0][1:] == ("PRESELECT_ON_DRIVEN_SHAFT", "5")
    assert _dtcs(tcu)[BY_FAULT["PreselectOnDrivenShaft"].number] & CONFIRMED

    gbx, tcu = _run_with(shipped("kick-down"), lambda g: g.box.seize("6/R"))
    assert ("RAIL_NOT_IN_NEUTRAL", "6/R") in [f[1:] for f in tcu.manager.faults]
    assert _dtcs(tcu)[BY_FAULT["RailNotInNeutral"].number] & CONFIRMED
    assert gbx.box.engaged_gears() == {"odd": "7", "even": "6"}  # made safe: nothing else moved

    blind = _drive("3", 1200.0)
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
    from dataclasses import replace

    sc = shipped("kick-down", "wet")
    assert sc.drive is not None
    result = batch.run(sc.with_(drive=replace(sc.drive, strategies={"2/4": "sleeve-override"})))
    assert [s["gear"] for s in result.shifts] == ["4"]
    (engagement,) = result.rails["2/4"]
    assert engagement.state == "Engaged" and engagement.gear == "4"
    codec = Codec()
    nodes = build_nodes(sc.with_(drive=replace(sc.drive, strategies={"2/4": "sleeve-override"})), codec)
    rails = nodes.ecu.summary()["rails"]
    assert {r: body["strategy"] for r, body in rails.items()} == {
        "1/3": "open-loop",
        "5/7": "open-loop",
        "2/4": "sleeve-override",
        "6/R": "open-loop",
    }
