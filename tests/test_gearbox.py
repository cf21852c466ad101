"""The whole gearbox's plant: four double-sided synchronisers on two input shafts, each side the paper's
synchroniser. The paper's 4th-gear engagement inside it is the single synchroniser's to the last digit; the
other gears engage from their shafts' speeds; the shift gate never lets two gears onto one shaft; rails at
rest cost nothing."""

from __future__ import annotations

import math

import pytest

from dctsim.dbc.layout import RAILS, SHAFT_OF_GEAR
from dctsim.plant import Plant, load_params
from dctsim.plant import state as st
from dctsim.plant.gearbox.gears import gear_params, ratio
from dctsim.plant.gearbox.model import Gearbox
from dctsim.plant.params import CLUTCH_FILES

RPM = 2 * math.pi / 60


def run(box: Gearbox, until_ms: int, start_ms: int, **commands) -> None:
    """Step ``box`` 1 ms at a time to ``until_ms``, the rail commands held from ``start_ms`` on."""
    first = round(box.time * 1e3) + 1
    for k in range(first, until_ms + 1):
        if k == start_ms + 1:
            for rail, (minus, plus) in commands.items():
                box.command(rail.replace("_", "/"), minus, plus)
        box.advance_to(k * 1e-3)


@pytest.mark.parametrize("clutch", ["wet", "dry"])
@pytest.mark.parametrize("shift", ["up", "down"])
def test_the_4th_gear_preselection_is_the_single_synchroniser_to_the_last_digit(clutch, shift):
    single = Plant(load_params(CLUTCH_FILES[clutch]), shift, alignment=0.25, trace=False)
    box = Gearbox(clutch, shift, alignment=0.25)
    for k in range(1, 301):
        single.command(active=k > 10)
        single.advance_to(k * 1e-3)
    run(box, 300, 10, **{"2_4": (False, True)})
    inside = box.rails["2/4"].plants["4"]
    assert inside.events() == single.events() and single.events()["engaged"] is not None
    assert (inside.S == single.S).all()
    assert box.engaged_gears() == {"odd": None, "even": "4"}
    assert box.position_mm("2/4") == pytest.approx(single.sensors().sleeve_position_mm, abs=0)


def test_each_gear_is_derived_from_the_4th_gear_set_as_documented():
    """As production boxes are built: the radii stay the 4th-gear set's (no 1st-gear sleeve larger than its
    gear), the low gears get triple cones, a flatter blocker and a larger engaging chamber."""
    p4 = load_params(CLUTCH_FILES["wet"])
    for gear in ("1", "2", "3", "5", "6", "7", "R"):
        p = gear_params("wet", gear)
        assert p.target_ratio == ratio(p4, gear)
        assert p.gear_inertia == pytest.approx(p4.gear_inertia * (p.target_ratio / p4.target_ratio) ** 2)
        assert (p.chamfer_radius, p.cone_radius, p.chamfer_count) == (
            p4.chamfer_radius,
            p4.cone_radius,
            p4.chamfer_count,
        )
        assert p.drag_gear_group == pytest.approx(p4.drag_gear_group * p.target_ratio / p4.target_ratio)
        low = gear in ("1", "2", "3", "R")
        assert p.cone_count == (3 if low else 1)
        assert (p.chamfer_angle < p4.chamfer_angle) == low and (p.bore > p4.bore) == low
    assert gear_params("wet", "4") == p4
    assert [ratio(p4, g) for g in "1234567"] == sorted((ratio(p4, g) for g in "1234567"), reverse=True)


@pytest.mark.parametrize("clutch", ["wet", "dry"])
def test_2nd_engages_at_minus_travel_of_its_rail_from_the_floating_shafts_speed(clutch):
    box = Gearbox(clutch, "up")
    out = 1000 * RPM
    box.set_drive(out, ratio(box.params["4"], "1") * out, "odd")  # pulling away in 1st
    run(box, 300, 300)  # the even shaft dragged towards the new drum speed
    run(box, 700, 300, **{"2_4": (True, False)})
    assert box.engaged_gears() == {"odd": None, "even": "2"}
    assert box.position_mm("2/4") < -8.5
    # engaged: the even shaft turns with the output through 2nd
    assert box.shaft_speed("even") == pytest.approx(out * ratio(box.params["4"], "2"), rel=1e-6)


def test_a_change_of_mind_goes_through_neutral_to_the_other_side_of_the_rail():
    box = Gearbox("wet", "up")
    out = 1200 * RPM
    box.set_drive(out, ratio(box.params["4"], "3") * out, "odd")  # 3rd at 1200 rpm output
    run(box, 300, 300)
    run(box, 330, 300, **{"2_4": (False, True)})  # on its way to 4th ...
    assert 0.5 < box.position_mm("2/4") < 8.0 and box.engaged_gears()["even"] is None
    run(box, 900, 330, **{"2_4": (True, False)})  # ... the driver kicks down: 2nd instead
    assert box.engaged_gears()["even"] == "2" and box.position_mm("2/4") < -8.5
    assert set(box.rails["2/4"].plants) == {"2", "4"}


def test_the_shift_gate_refuses_a_second_gear_on_a_shaft_and_idle_rails_cost_nothing():
    box = Gearbox("wet", "up")
    run(box, 300, 10, **{"2_4": (False, True)})
    assert box.engaged_gears()["even"] == "4"
    run(box, 400, 300, **{"2_4": (False, False), "6_R": (True, False)})  # 6th on the same shaft
    assert box.rails["6/R"].refused > 0 and box.position_mm("6/R") == 0.0
    assert box.engaged_gears() == {"odd": None, "even": "4"}
    assert box.rails["1/3"].steps == box.rails["5/7"].steps == box.rails["6/R"].steps == 0
    rested = box.rails["2/4"].steps
    run(box, 500, 400, **{"6_R": (False, False)})
    assert not box.rails["2/4"].moving and box.rails["2/4"].steps == rested  # engaged, at rest: frozen


def test_layout():
    assert {SHAFT_OF_GEAR[g] for g in "1357"} == {"odd"} and {SHAFT_OF_GEAR[g] for g in "246R"} == {"even"}
    assert sorted(g for pair in RAILS.values() for g in pair) == sorted("1234567R")


def test_a_gearbox_can_start_in_gear_and_disengage_it():
    box = Gearbox("dry", engaged=("1",))
    out = 300 * RPM
    box.set_drive(out, ratio(box.params["4"], "1") * out, "odd")
    assert box.engaged_gears() == {"odd": "1", "even": None} and box.position_mm("1/3") < -8.5
    assert box.shaft_speed("odd") == pytest.approx(out * 3.58)
    run(box, 50, 0, **{"1_3": (False, True)})  # behind the closed clutch: refused
    assert box.rails["1/3"].steps == 0 and box.rails["1/3"].refused == 50
    box.set_drive(out, ratio(box.params["4"], "1") * out, None)  # both clutches open
    run(box, 400, 50, **{"1_3": (False, True)})  # the idle chamber pushes it out of 1st, on towards 3rd
    assert box.engaged_gears()["odd"] == "3"
    with pytest.raises(ValueError, match="at most one"):
        Gearbox("dry", engaged=("1", "3"))


def test_a_rail_in_neutral_rests_while_another_carries_its_shaft_and_takes_the_shafts_speed_back():
    box = Gearbox("wet", "up", engaged=("6",))  # 6th pre-selected on the floating even shaft
    k = 0

    def until(condition) -> None:
        nonlocal k
        while not condition():
            k += 1
            box.advance_to(k * 1e-3)
            assert k < 2000

    box.command("6/R", False, True)  # out of 6th, released on the way so the detent takes it to neutral
    until(lambda: box.position_mm("6/R") > -5.0)
    box.command("6/R")
    run(box, k + 60, k)
    k = round(box.time * 1e3)
    assert box.rails["6/R"].in_neutral and box.carrier["even"] == "6/R"
    run(box, k + 300, k, **{"2_4": (False, True)})  # 4th now carries the shaft
    k = round(box.time * 1e3)
    assert box.engaged_gears()["even"] == "4" and box.carrier["even"] == "2/4"
    assert not box.rails["6/R"].moving  # in neutral, not carrying: frozen, its slip no longer integrated
    frozen = box.rails["6/R"].steps
    box.command("2/4", True, False)  # back out of 4th to neutral
    until(lambda: box.position_mm("2/4") < 5.0)
    box.command("2/4")
    run(box, k + 100, k)
    k = round(box.time * 1e3)
    assert box.rails["2/4"].in_neutral and box.rails["6/R"].steps == frozen
    shaft = box.shaft_speed("even")
    run(box, k + 1, k, **{"6_R": (True, False)})  # 6th again: its gear turns with the shaft 2/4 carried
    sixth = box.rails["6/R"].plants["6"]
    assert box.carrier["even"] == "6/R"
    assert (sixth.hub_speed + sixth.S[st.SLIP]) * sixth.params.target_ratio == pytest.approx(shaft, rel=5e-3)
    run(box, k + 300, k + 1, **{"6_R": (True, False)})
    assert box.engaged_gears()["even"] == "6"


def _engage_reverse(output_rpm: float) -> tuple[float, list[float]]:
    """Reverse engaged from neutral with both clutches open, the engine idling at 800 rpm and the car rolling
    at ``output_rpm``: (the engagement's duration in ms, the even shaft's speed every ms, rpm)."""
    box = Gearbox("wet", "up")
    box.set_drive(output_rpm * RPM, 800 * RPM, None)
    speeds = []
    for k in range(1, 1001):
        if k == 1:
            box.command("6/R", False, True)
        box.advance_to(k * 1e-3)
        speeds.append(box.shaft_speed("even") / RPM)
        if box.engaged_gears()["even"] == "R":
            return float(k), speeds
    raise AssertionError(f"reverse did not engage at {output_rpm} rpm")


def test_reverse_turns_its_gear_against_its_shaft_so_it_synchronises_the_shaft_against_the_output():
    """Reverse's idler: the gear turns at −ω_shaft/γ_R. Engaging it synchronises the shaft to −γ_R·ω_out —
    continuous through the interlock — and is harder while the car rolls forward (the shaft must turn
    against the engine) than at rest or rolling back (the shaft stays with the engine's direction)."""
    g = ratio(load_params(CLUTCH_FILES["wet"]), "R")
    times = {}
    for output_rpm in (50.0, 0.0, -100.0):  # at +100 rpm it hangs at the ring (docs/physics.md)
        times[output_rpm], speeds = _engage_reverse(output_rpm)
        engaged = speeds[-1]
        assert engaged == pytest.approx(-g * output_rpm, abs=1e-6)  # −γ_R·ω_out once in
        # synchronised on the way: the shaft passes through its engaged speed (within a millisecond's
        # change) before the splines interlock; what the drag adds after unblocking is the interlock's
        # small clash, not a jump between two directions
        assert min(abs(v - engaged) for v in speeds[:-1]) < 30.0
        assert abs(speeds[-2] - engaged) < 200.0
    assert times[-100.0] < times[0.0] < times[50.0]


def _floating_shaft_after(clutch: str, rail: str, toward_plus: bool) -> tuple[str | None, float]:
    """The even shaft floating (the odd clutch closed in 3rd at the paper's drive): ``rail`` nudged out of
    neutral for 3 ms — its plant then carries the shaft — and left alone for 3 s: (the gear whose plant
    carries the shaft, the shaft's speed, rpm). The cones' oil film is made negligible: each free cone's
    film drag is its own synchroniser's (docs/physics.md), the drag groups are the shaft's."""
    box = Gearbox(clutch, "up", overrides={"oil.viscosity_Pa_s": 1e-4})
    box.command(rail, not toward_plus, toward_plus)
    box.advance_to(0.003)
    box.command(rail)
    for k in range(4, 3001):
        box.advance_to(k * 1e-3)
    carrier = box.rails[box.carrier["even"]] if box.carrier["even"] else None
    return (carrier.side if carrier else None), box.shaft_speed("even") / RPM


@pytest.mark.parametrize("clutch", ["wet", "dry"])
def test_a_floating_shaft_drifts_alike_whichever_gear_carries_it(clutch):
    """The gear-side drag is the shaft's gear set's, reflected to each gear as the shaft group is: the even
    shaft floats alike carried by 4th, 2nd or reverse (it spun down behind the dry clutch when 4th carried
    it and stayed at the drum's speed when 2nd did)."""
    drifts = {}
    for rail, plus, gear in (("2/4", True, "4"), ("2/4", False, "2"), ("6/R", True, "R")):
        carried_by, drifts[gear] = _floating_shaft_after(clutch, rail, plus)
        assert carried_by == gear
    assert drifts["2"] == pytest.approx(drifts["4"], abs=20.0)
    assert drifts["R"] == pytest.approx(drifts["4"], abs=20.0)
    if clutch == "dry":  # windage and bearings outweigh the dry clutch's shaft-side drag: it spins down
        assert drifts["4"] < 4000.0
