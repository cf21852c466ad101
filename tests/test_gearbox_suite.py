"""A requirements suite for the whole gearbox's TCU, as an engineer writes it against the rig: each test a
line of its specification — pre-selection on the idle shaft, a change of mind, each interlock, a rail sensor
lost mid-engagement and its DTC, a lost command. It runs in process and in lockstep over a bus (the gearbox
in the test's process, our TCU a process on the bus); the test plays the vehicle (``VEH_GearboxDrive``)."""

from __future__ import annotations

import pytest

from dctsim.ecu import SIL_TIMING

OURS = {"in-process": {}, "lockstep-bus": {"clock": "lockstep"}}
EVEN_GEARS = ("Second", "Fourth", "Sixth", "Reverse")


def wirings(which: dict) -> pytest.MarkDecorator:
    return pytest.mark.parametrize("wiring", list(which.values()), ids=list(which))


def in_third(rig, wiring, **options):
    """Driving in 3rd at 1200 rpm of output speed, the even shaft free: the schedule wants 4th next."""
    return rig(configuration="gearbox", clutch="wet", start_gear="3", start_rpm=1200, **options, **wiring)


#: the one real-time test of the suite (bounded: 0.3 s; the SIL timing profile's input timeouts)
REAL_TIME = {"real-time": {"clock": "realtime", "cal": SIL_TIMING}}


@pytest.mark.parametrize(
    "wiring",
    [*OURS.values(), pytest.param(REAL_TIME["real-time"], marks=pytest.mark.slow)],
    ids=[*OURS, "real-time"],
)
def test_the_schedule_pre_selects_the_next_gear_on_the_idle_shaft_within_200_ms(rig, wiring):
    r = in_third(rig, wiring)
    r.wait_for("TCU_GearboxStatus.TargetGear", "Fourth", within_ms=20)
    done = r.wait_for("TCU_GearboxStatus.EvenGear", "Fourth", within_ms=200)
    assert r.signal("TCU_GearboxStatus.OddGear") == "Third" and r.signal("TCU_GearboxStatus.Fault") == "None"
    assert r.signal("TCU_GearboxStatus.Rail24State") == "Engaged" and done.t > 0.05
    r.step(2)
    assert r.plant.engaged == {"odd": "3", "even": "4"} and r.plant.rails_mm["2/4"] > 8.5


@wirings(OURS)
def test_a_change_of_mind_takes_the_rail_through_neutral_to_its_other_gear(rig, wiring):
    r = in_third(rig, wiring)
    r.wait_for("TCU_GearboxStatus.Rail24State", "Engaging", within_ms=20)
    r.send("VEH_GearboxDrive", GearRequest="Second")
    r.wait_for("TCU_GearboxStatus.TargetGear", "Second", within_ms=20)
    r.wait_for("TCU_GearboxStatus.EvenGear", "Second", within_ms=600)
    r.step(2)
    assert r.plant.engaged["even"] == "2" and r.plant.rails_mm["2/4"] < -8.5  # 2nd at −travel of 2/4
    assert r.signal("TCU_GearboxStatus.Fault") == "None"


@wirings(OURS)
def test_a_pre_selection_on_the_driven_shaft_is_refused(rig, wiring):
    r = in_third(rig, wiring)
    r.wait_for("TCU_GearboxStatus.EvenGear", "Fourth", within_ms=200)
    r.send("VEH_GearboxDrive", GearRequest="Fifth")  # 5th is on the odd shaft, which carries the engine
    r.wait_for("TCU_GearboxStatus.Fault", "PreselectOnDrivenShaft", within_ms=30)
    r.step(50)
    assert r.signal("TCU_GearboxStatus.TargetGear") == "Fourth"  # what was pre-selected stays
    assert r.plant.engaged == {"odd": "3", "even": "4"}


@wirings(OURS)
def test_a_rail_that_does_not_reach_neutral_blocks_its_shaft(rig, wiring):
    """Cruising in 7th with 6th pre-selected, the 6/R fork seized: a kick-down wants 4th, which needs 6/R in
    neutral first; it stays in 6th, and nothing else moves on the even shaft."""
    r = rig(
        configuration="gearbox", clutch="wet", start_gear="7", start_rpm=4000, preselected=["6"], **wiring
    )
    r.step(20)
    r.inject("seize", rail="6/R")
    r.send("VEH_GearboxDrive", Pedal=100)
    r.wait_for("TCU_GearboxStatus.Fault", "RailNotInNeutral", within_ms=500)
    r.step(20)
    assert r.plant.engaged == {"odd": "7", "even": "6"} and abs(r.plant.rails_mm["2/4"]) < 0.5


@wirings(OURS)
def test_two_rails_of_one_shaft_out_of_neutral_release_the_shaft(rig, wiring):
    """6/R's position reads 5 mm (a sensor fault) while 4th engages on 2/4: both rails of the even shaft
    look out of neutral, and the TCU releases them."""
    r = in_third(rig, wiring)
    r.wait_for("GBX_RailPositions.Rail24Position", predicate=lambda mm: mm > 1.0, within_ms=100)
    r.inject("out_of_range", "GBX_RailPositions", signal="Rail6RPosition", value=5.0)
    r.wait_for("TCU_GearboxStatus.Fault", "TwoGearsOnShaft", within_ms=10)
    cmd = r.frames("TCU_RailCmd")[-1].signals
    assert (cmd["Rail24Gear2"], cmd["Rail24Gear4"]) != (0, 1)  # no longer pushed towards 4th


@wirings(OURS)
def test_a_rail_sensor_lost_mid_engagement_is_that_rail_s_safe_state_and_its_dtc(rig, wiring):
    r = in_third(rig, wiring)
    r.wait_for("GBX_RailPositions.Rail24Position", predicate=lambda mm: mm > 3.0, within_ms=100)
    r.inject("out_of_range", "GBX_RailPositions", signal="Rail24Position", value=-10.24)  # its "invalid"
    r.wait_for("TCU_GearboxStatus.Rail24State", "SafeState", within_ms=5)
    cmd = r.frames("TCU_RailCmd")[-1].signals
    assert (cmd["Rail24Gear2"], cmd["Rail24Gear4"]) == (0, 0)  # both solenoids off
    assert r.signal("TCU_GearboxStatus.OddGear") == "Third"  # the driving shaft goes on
    confirmed = r.diag.get_dtc_by_status_mask(0x08).service_data.dtcs
    assert 0x172500 in [d.id for d in confirmed]  # P1725: rail 2/4 position signal


@wirings(OURS)
def test_the_gearbox_vents_every_rail_when_the_command_frames_stop(rig, wiring):
    r = in_third(rig, wiring)
    r.wait_for("TCU_GearboxStatus.Rail24State", "Engaging", within_ms=20)
    lost = r.now
    r.inject("drop", "TCU_RailCmd")
    vented = r.wait_for("GBX_Status.Vented", 1, within_ms=20)
    assert vented.t - lost <= 10e-3 + 1e-9  # 5 missed 1 ms frames, seen at the next 10 ms status
    assert r.signal("GBX_Status.CommandStatus") == "Timeout"


@wirings(OURS)
def test_without_an_ecu_the_test_drives_the_rails_itself(rig, wiring):
    """``ecu=None``: the test plays the TCU too — its own TCU_RailCmd (E2E counters and CRCs filled in) moves
    the 2/4 rail to 4th; the gearbox's shift gate still refuses 1/3, on the shaft that drives."""
    r = in_third(rig, wiring, ecu=None)
    r.step(5)
    r.send("TCU_RailCmd", Rail24Gear4=1, Rail13Gear1=1)
    r.wait_for("GBX_RailPositions.Rail24Position", predicate=lambda mm: mm > 8.5, within_ms=300)
    r.step(5)
    assert r.plant.engaged == {"odd": "3", "even": "4"} and abs(r.plant.rails_mm["1/3"] - 8.8) < 0.1
    assert r.signal("GBX_Status.CommandStatus") == "Ok"
