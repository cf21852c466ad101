"""The TCU's pre-selection layer driving the whole gearbox's plant, in process: a launch through every gear
with each pre-selection engaged on the idle shaft before the clutches swap; a kick-down and a change of
mind through neutral; and the interlocks — a request on the driven shaft refused, a rail stuck out of
neutral, a rail's sensor lost mid-engagement."""

from __future__ import annotations

import math

import pytest

from dctsim.dbc.layout import RAILS, SHAFT_OF_GEAR
from dctsim.ecu.calibration import load_calibration
from dctsim.ecu.gearbox.preselect import Drive, PreselectionManager
from dctsim.ecu.states import SyncState
from dctsim.plant.gearbox.model import Gearbox

CAL = load_calibration()
RATIOS = {g: CAL.ratio(g) for g in "1234567"}

RPM = 2 * math.pi / 60


class Vehicle:
    """A vehicle that accelerates at ``rate`` rpm of output speed a second and swaps clutches when the
    schedule wants the gear pre-selected on the idle shaft and it is engaged there."""

    def __init__(self, gear: str, output_rpm: float, pedal: float, rate: float):
        self.gear, self.output_rpm, self.pedal, self.rate = gear, output_rpm, pedal, rate
        self.shifts: list[tuple[float, str]] = []
        self.request: str | None = None

    def drive(self) -> Drive:
        return Drive(self.output_rpm, self.gear, self.pedal, self.request)

    def tick(self, t: float, box: Gearbox, manager: PreselectionManager) -> None:
        self.output_rpm = max(0.0, self.output_rpm + self.rate * 1e-3)
        wanted = manager.schedule.gear(self.gear, self.output_rpm, self.pedal)
        target = manager.target
        idle = "even" if SHAFT_OF_GEAR[self.gear] == "odd" else "odd"
        if wanted != self.gear and target == wanted and box.engaged_gears()[idle] == target:
            self.gear = target
            self.shifts.append((t, target))
        out = self.output_rpm * RPM
        box.set_drive(out, RATIOS[self.gear] * out, SHAFT_OF_GEAR[self.gear])


def run(box, manager, vehicle, until_s, t0=0.0, each=None):
    """Step vehicle, TCU layer and gearbox 1 ms at a time from ``t0`` to ``until_s``."""
    for k in range(round(t0 * 1e3) + 1, round(until_s * 1e3) + 1):
        t = k * 1e-3
        vehicle.tick(t, box, manager)
        positions = {r: box.position_mm(r) for r in RAILS}
        if each is not None:
            positions = each(t, positions)
        for rail, (minus, plus) in manager.step(t, positions, vehicle.drive()).items():
            box.command(rail, minus, plus)
        box.advance_to(t)


def rig(clutch="dry", gear="1", output_rpm=400.0, pedal=0.3, rate=1500.0):
    box = Gearbox(clutch, engaged=(gear,))
    manager = PreselectionManager(load_calibration())
    manager.start_in(gear)
    vehicle = Vehicle(gear, output_rpm, pedal, rate)
    out = output_rpm * RPM
    box.set_drive(out, RATIOS[gear] * out, SHAFT_OF_GEAR[gear])
    return box, manager, vehicle


def test_a_launch_pre_selects_and_engages_every_gear_up_to_7th():
    box, manager, vehicle = rig()
    run(box, manager, vehicle, 4.0)
    assert [g for _, g in vehicle.shifts] == ["2", "3", "4", "5", "6", "7"], vehicle.shifts
    assert manager.faults == [] and all(r.refused == 0 for r in box.rails.values())
    assert box.engaged_gears()["odd"] == "7"


def test_a_kick_down_from_7th_pre_selects_4th_through_neutral_of_6_r():
    box = Gearbox("dry", engaged=("7", "6"))
    manager = PreselectionManager(load_calibration())
    manager.start_in("7")
    manager.start_in("6")
    vehicle = Vehicle("7", 4000.0, 0.3, 0.0)  # cruising in 7th, 6th pre-selected
    run(box, manager, vehicle, 0.3)
    assert manager.target == "6" and box.engaged_gears() == {"odd": "7", "even": "6"}
    vehicle.pedal = 1.0  # kick-down
    run(box, manager, vehicle, 1.0, t0=0.3)
    assert [g for _, g in vehicle.shifts] == ["4"]
    six = manager.rails["6/R"].controller.records[-1]
    four = manager.rails["2/4"].controller.records[-1]
    assert six["request"] == "disengage" and six["state"] == "IDLE"
    assert (
        four["request"] == "engage"
        and four["state"] == "ENGAGED"
        and four["requested_s"] >= six["completed_s"]
    )
    assert manager.faults == []


def test_a_change_of_mind_cancels_4th_for_2nd_on_the_same_rail_through_neutral():
    box, manager, vehicle = rig(gear="3", output_rpm=1200.0, rate=0.0)
    run(box, manager, vehicle, 0.03)  # 4th on its way
    assert manager.target == "4" and manager.rails["2/4"].controller.state in (
        SyncState.ENGAGING,
        SyncState.HUB_ZONE,
    )
    vehicle.request = "2"
    run(box, manager, vehicle, 0.8, t0=0.03)
    records = manager.rails["2/4"].controller.records
    assert [(r["request"], r["state"]) for r in records] == [
        ("engage", "Superseded"),
        ("disengage", "IDLE"),
        ("engage", "ENGAGED"),
    ]
    assert box.engaged_gears()["even"] == "2" and manager.faults == []


def test_a_rail_out_of_neutral_again_after_its_disengagement_is_disengaged_afresh():
    """The change of mind's disengagement has ended (IDLE) but the rail is seen at the 2nd gear's ring, where
    a sleeve that carried on past neutral would be (in real time a late position frame can make a moving
    sleeve look still): the layer disengages it again instead of waiting for a neutral that never comes."""
    box, manager, vehicle = rig(gear="3", output_rpm=1200.0, rate=0.0)
    run(box, manager, vehicle, 0.03)
    vehicle.request = "2"
    ctl = manager.rails["2/4"].controller
    seen: dict[str, float] = {}

    def carried_on(t, positions):
        if not seen and ctl.state == SyncState.IDLE and len(ctl.records) == 2:
            seen["idle_s"] = t
        if seen and t < seen["idle_s"] + 0.02:
            return {**positions, "2/4": -2.5}  # at 2nd's ring, in the rail's own sign
        return positions

    run(box, manager, vehicle, 0.8, t0=0.03, each=carried_on)
    assert seen, "the disengagement never ended"
    assert [(r["request"], r["state"]) for r in ctl.records] == [
        ("engage", "Superseded"),
        ("disengage", "IDLE"),
        ("disengage", "IDLE"),  # the fresh one
        ("engage", "ENGAGED"),
    ]
    assert box.engaged_gears()["even"] == "2"


def test_a_request_on_the_driven_shaft_is_refused_with_a_fault():
    box, manager, vehicle = rig(gear="3", output_rpm=1200.0, rate=0.0)
    vehicle.request = "5"  # on the odd shaft, which carries the engine
    run(box, manager, vehicle, 0.3)
    assert manager.faults[0][1:] == ("PRESELECT_ON_DRIVEN_SHAFT", "5")
    assert box.position_mm("5/7") == 0.0 and box.rails["5/7"].refused == 0  # never even commanded
    assert box.engaged_gears()["odd"] == "3"


def test_a_rail_stuck_out_of_neutral_blocks_its_shaft_and_sets_a_fault():
    box = Gearbox("dry", engaged=("7", "6"))
    manager = PreselectionManager(load_calibration())
    manager.start_in("7")
    manager.start_in("6")
    vehicle = Vehicle("7", 4000.0, 1.0, 0.0)  # kick-down at once: 6th must come out, 4th go in
    box.seize("6/R")
    run(box, manager, vehicle, 1.0)
    assert ("RAIL_NOT_IN_NEUTRAL", "6/R") in [f[1:] for f in manager.faults]
    assert manager.rails["2/4"].controller.records == [] and box.position_mm("2/4") == 0.0
    assert box.engaged_gears() == {"odd": "7", "even": "6"} and vehicle.shifts == []


def test_a_rail_sensor_lost_mid_engagement_takes_that_rail_to_safe_state_and_the_other_shaft_goes_on():
    from dctsim.ecu.states import FaultCode

    box, manager, vehicle = rig(gear="3", output_rpm=1200.0, rate=0.0)
    lost = {"2/4": FaultCode.SLEEVE_SIGNAL_TIMEOUT}

    def blind(t, positions):
        return {**positions, "2/4": None} if t > 0.03 else positions

    for k in range(1, 301):
        t = k * 1e-3
        vehicle.tick(t, box, manager)
        positions = blind(t, {r: box.position_mm(r) for r in RAILS})
        commands = manager.step(t, positions, vehicle.drive(), lost if t > 0.03 else None)
        for rail, (minus, plus) in commands.items():
            box.command(rail, minus, plus)
        box.advance_to(t)
    ctl = manager.rails["2/4"].controller
    assert ctl.state == SyncState.SAFE_STATE and ctl.fault == FaultCode.SLEEVE_SIGNAL_TIMEOUT
    assert commands["2/4"] == (False, False)  # both solenoids off
    assert box.engaged_gears()["odd"] == "3"  # the driving shaft is untouched


def test_both_rails_of_a_shaft_seen_out_of_neutral_release_the_shaft():
    box, manager, vehicle = rig(gear="3", output_rpm=1200.0, rate=0.0)
    run(box, manager, vehicle, 0.2)
    assert box.engaged_gears()["even"] == "4"

    def ghost(t, positions):  # the 6/R sensor reads engaged too
        return {**positions, "6/R": -8.8}

    run(box, manager, vehicle, 0.25, t0=0.2, each=ghost)
    assert ("TWO_GEARS_ON_SHAFT", "even") in [f[1:] for f in manager.faults]
    assert manager.rails["2/4"].request.name == "DISENGAGE"


def test_a_request_refused_at_the_start_keeps_the_gear_pre_selected_from_the_start():
    """Driving in 3rd with 4th engaged on the idle shaft from the start, the driver at once asks for 5th
    (the driven shaft's): refused — and 4th, what was pre-selected, stays engaged (it was taken out)."""
    from dctsim.ecu.gearbox.preselect import Drive as Asked

    box = Gearbox("wet", engaged=("3", "4"))
    manager = PreselectionManager(load_calibration())
    manager.start_in("3")
    manager.start_in("4", preselected=True)
    out = 1200.0 / RPM
    box.set_drive(out, RATIOS["3"] * out, "odd")
    for k in range(300):
        t = k * 1e-3
        box.advance_to(t)
        positions = {r: box.position_mm(r) for r in RAILS}
        for rail, (minus, plus) in manager.step(t, positions, Asked(1200.0, "3", 0.3, "5")).items():
            box.command(rail, minus, plus)
    assert manager.target == "4" and manager.faults[0][1:] == ("PRESELECT_ON_DRIVEN_SHAFT", "5")
    assert box.engaged_gears() == {"odd": "3", "even": "4"}


def test_a_gear_above_its_slip_limit_is_not_preselected_until_the_slip_comes_down():
    """The open clutch's drag after synchronisation reaches gear g ×γ_g: the TCU refuses to pre-select a gear
    whose clutch would slip more, once synchronised, than 4th's limit × γ₄/γ_g — a fault, and no command —
    and engages it once that slip has come down."""
    from dctsim.ecu.calibration import load_calibration
    from dctsim.ecu.gearbox.preselect import Drive, PreselectionManager

    cal = load_calibration()
    limit = cal.sync_slip_limit_rpm("2")
    assert limit == pytest.approx(cal.max_sync_slip_rpm * cal.ratio("4") / cal.ratio("2"))
    m = PreselectionManager(cal)
    neutral = dict.fromkeys(("1/3", "5/7", "2/4", "6/R"), 0.0)
    out = 1800.0  # rpm, 3rd driving: the engine at 2736, 2nd turns the even shaft at 4212 rpm
    fast = Drive(out, "3", 0.3, "2", 1.52 * out)
    assert m.sync_slip_rpm("2", fast) == pytest.approx(0.82 * out) and 0.82 * out > limit
    for k in range(20):
        cmds = m.step(k * 1e-3, neutral, fast)
        assert cmds["2/4"] == (False, False)
    assert [f[1:] for f in m.faults] == [("PRESELECT_SLIP_TOO_HIGH", "2")]
    slower = Drive(1200.0, "3", 0.3, "2", 1.52 * 1200.0)  # 984 rpm: within 2nd's limit
    cmds = m.step(0.02, neutral, slower)
    assert cmds["2/4"] == (True, False)  # towards 2nd, at −travel of its rail
    reverse = Drive(100.0, None, 0.0, "R", 800.0)  # rolling forward, the engine idling
    assert m.sync_slip_rpm("R", reverse) == pytest.approx(800.0 + cal.ratio("R") * 100.0)
    assert m.sync_slip_rpm("2", Drive(out, "3", 0.3, "2")) is None  # the engine not known: no refusal
