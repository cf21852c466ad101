"""The plant's blocks one at a time, against the paper's equations written out here (model-notes numbering):
each function of the plant step is called with chosen numbers and compared with the closed form, never with
another function of the plant. Units SI throughout (docs/physics.md)."""

import math
import re
from pathlib import Path

import numpy as np
import pytest

from dctsim.ground.errors import ParamError, PlantDiverged
from dctsim.plant import Plant, load_params
from dctsim.plant import state as st
from dctsim.plant.dynamics import _phase
from dctsim.plant.params import FIELDS, _coerce
from dctsim.plant.physics.chamfer import blocking_torque, chamfer_factor, hub_chamfer_surface, indexing_torque
from dctsim.plant.physics.cone import film_thickness, viscous_cone_torque
from dctsim.plant.physics.contacts import hub_chamfer, ring_and_cone
from dctsim.plant.physics.drag import drag_torque
from dctsim.plant.physics.excitation import tool_inertia, tool_spring_torque
from dctsim.plant.physics.hydraulics import orifice_flow, seal_leak_flow, signed_sqrt, signed_sqrt_slope
from dctsim.plant.physics.sleeve import contact_force, detent_force, end_stop_force

ROOT = Path(__file__).resolve().parents[1]
WET = load_params(clutch="wet")
RPM = 60.0 / (2.0 * math.pi)


# -- hydraulics, eqs. (10)–(11) -------------------------------------------------------------------------
def test_signed_sqrt_is_the_signed_root_away_from_zero_and_smooth_through_it():
    r = 1e3  # Pa
    for dp in (2e5, -2e5, 5e6):
        assert signed_sqrt(dp, r) == pytest.approx(math.copysign(math.sqrt(abs(dp)), dp), rel=1e-4)
    assert signed_sqrt(0.0, r) == 0.0
    assert signed_sqrt_slope(0.0, r) == pytest.approx(1.0 / math.sqrt(r))  # finite slope at 0
    for dp in (-3e3, 0.0, 50.0, 4e4):  # the slope the Newton iteration uses is the derivative
        h = 1e-3 * max(1.0, abs(dp))
        numeric = (signed_sqrt(dp + h, r) - signed_sqrt(dp - h, r)) / (2 * h)
        assert signed_sqrt_slope(dp, r) == pytest.approx(numeric, rel=1e-6)


def test_orifice_and_seal_flows_are_the_sharp_edged_orifice_law():
    """Q = C_D·A·√(2Δp/ρ); the seal leaks through an annulus A_L = π·D_S·C_RS (eqs. 10–11)."""
    cd, rho, r = 0.611, 850.0, 1.0
    area = math.pi * (2.329e-3) ** 2 / 4
    dp = 15e5
    q = cd * area * math.sqrt(2 * dp / rho)
    assert orifice_flow(dp, cd, area, rho, r) == pytest.approx(q, rel=1e-6)
    assert orifice_flow(-dp, cd, area, rho, r) == pytest.approx(-q, rel=1e-6)  # a venting cylinder
    bore, clearance = 20e-3, 10e-6
    leak = cd * math.pi * bore * clearance * math.sqrt(2 * dp / rho)
    assert seal_leak_flow(dp, cd, bore, clearance, rho, r) == pytest.approx(leak, rel=1e-6)
    assert orifice_flow(dp, cd, 2 * area, rho, r) == pytest.approx(2 * q, rel=1e-6)


# -- the sleeve's other forces ------------------------------------------------------------------------
def test_detent_force_is_a_sine_in_the_notch_and_friction_beyond():
    peak, width, friction, vw = 50.0, 2e-3, 2.0, 1e-3
    assert detent_force(0.5e-3, 0.0, peak, width, friction, vw) == pytest.approx(peak * math.sin(math.pi / 4))
    assert detent_force(1e-3, 0.3, peak, width, friction, vw) == pytest.approx(
        peak
    )  # peaks at half the width
    assert detent_force(-1e-3, 0.0, peak, width, friction, vw) == pytest.approx(-peak)
    assert detent_force(3e-3, 0.2, peak, width, friction, vw) == pytest.approx(friction * math.tanh(200.0))
    assert detent_force(3e-3, -0.5e-3, peak, width, friction, vw) == pytest.approx(friction * math.tanh(-0.5))


def test_end_stops_push_back_with_spring_and_damper_and_never_pull():
    travel, k, c = 8.993e-3, 1e8, 3000.0
    assert end_stop_force(travel - 1e-4, 0.4, travel, k, c) == 0.0  # inside the travel: free
    assert end_stop_force(travel + 1e-6, 0.2, travel, k, c) == pytest.approx(k * 1e-6 + c * 0.2)
    assert end_stop_force(-travel - 1e-6, -0.2, travel, k, c) == pytest.approx(-(k * 1e-6 + c * 0.2))
    assert end_stop_force(-travel - 1e-6, 0.01, travel, k, c) == pytest.approx(-(k * 1e-6 - c * 0.01))
    assert end_stop_force(travel + 1e-7, -0.5, travel, k, c) == 0.0  # leaving fast: no pull
    assert end_stop_force(-travel - 1e-7, 0.5, travel, k, c) == 0.0


def test_a_penalty_contact_pushes_only_while_it_penetrates():
    k, c = 2e7, 3000.0
    assert contact_force(-1e-6, 1.0, k, c) == 0.0
    assert contact_force(2e-6, 0.01, k, c) == pytest.approx(k * 2e-6 + c * 0.01)
    assert contact_force(2e-6, -1.0, k, c) == 0.0  # separating faster than it presses


# -- chamfers, eqs. (2)–(3) -----------------------------------------------------------------------------
def test_blocking_and_indexing_torques_are_eqs_2_and_3():
    f, radius, mu, beta = 1200.0, 60e-3, 0.04, math.radians(65)
    t = math.tan(beta)
    forward = (1 - mu * t) / (t + mu)  # σ = +1
    backward = (1 + mu * t) / (t - mu)  # σ = −1: friction helps the circumferential force
    assert chamfer_factor(1.0, mu, beta) == pytest.approx(forward)
    assert chamfer_factor(-1.0, mu, beta) == pytest.approx(backward)
    assert blocking_torque(f, radius, mu, beta) == pytest.approx(f * radius * forward)  # eq. (2)
    assert indexing_torque(1.0, f, radius, mu, beta, 1.0) == pytest.approx(f * radius * forward)
    assert indexing_torque(-1.0, f, radius, mu, beta, 1.0) == pytest.approx(-f * radius * forward)
    # the sign follows the flank λ, not the sliding direction (the corrected eq. 3)
    assert indexing_torque(1.0, f, radius, mu, beta, -1.0) == pytest.approx(f * radius * backward)


def test_the_hub_chamfer_surface_is_flat_on_the_tip_land_and_recedes_on_the_flank():
    x_c, radius, beta, tip = 5.993e-3, 60e-3, math.radians(65), 0.1e-3 / 60e-3
    for psi in (0.0, 0.5 * tip, -0.99 * tip):
        assert hub_chamfer_surface(psi, x_c, radius, beta, tip) == x_c
    for psi in (2 * tip, -3 * tip):
        expected = x_c + radius * (abs(psi) - tip) / math.tan(beta)
        assert hub_chamfer_surface(psi, x_c, radius, beta, tip) == pytest.approx(expected)


# -- cone, eq. (1) --------------------------------------------------------------------------------------
def test_the_film_closes_with_the_cone_and_the_open_cone_shears_it():
    x0, h_min, alpha = 2.5e-3, 20e-6, math.radians(7)
    assert film_thickness(1.0e-3, x0, h_min, alpha) == pytest.approx(h_min + 1.5e-3 * math.sin(alpha))
    assert film_thickness(2.6e-3, x0, h_min, alpha) == h_min  # pressed: the film at its minimum
    mu_oil, radius, b, slip, h = 0.017, 47.5e-3, 4e-3, -30.0, 100e-6
    one = 4 * math.pi * mu_oil * radius**3 * b * slip / h
    assert viscous_cone_torque(slip, h, mu_oil, radius, b, 1) == pytest.approx(one)
    assert viscous_cone_torque(slip, h, mu_oil, radius, b, 3) == pytest.approx(3 * one)


# -- drag, eqs. (7)–(8) ---------------------------------------------------------------------------------
@pytest.mark.parametrize("wet", [True, False])
def test_drag_is_eq_7_wet_and_eq_8_dry(wet):
    gear_speed, clutch_slip, ratio = 300.0, -25.0, 1.08  # rad/s, far beyond the sign smoothing
    gear_group, shaft_group, c_cl = 0.8, 0.5, 0.05
    shaft = shaft_group + (c_cl * abs(clutch_slip) if wet else 0.0)
    expected = -gear_group - ratio * (-1.0) * shaft  # −sgn(ω_G)·T_G − γ₄·sgn(Δω_CL)·(…)
    got = drag_torque(gear_speed, clutch_slip, ratio, gear_group, shaft_group, c_cl, wet, 0.05)
    assert got == pytest.approx(expected, rel=1e-9)


def test_the_tool_steps_its_inertia_and_its_spring_is_hookes():
    assert tool_inertia(False, 1e-4, 0.02) == 1e-4 and tool_inertia(True, 1e-4, 0.02) == 0.02  # eq. (13)
    assert tool_spring_torque(0.003, 825.0) == pytest.approx(2.475)  # eq. (12): +K_C·θ


# -- the contacts as modes ------------------------------------------------------------------------------
def _ring(
    p, ring, stuck, x, v, s, t_drag=0.0, t_spring=0.0, gear_angle=0.0, at_unblock=0.0, sign=1.0, load=0.0
):
    cot = 1.0 / math.tan(p.chamfer_angle)
    return ring_and_cone(p, ring, stuck, gear_angle, at_unblock, load, sign, x, v, s, t_drag, t_spring, cot)


def _cone_capacity(p, force, friction):
    return p.cone_count * friction * force * p.cone_radius / math.sin(p.cone_angle)  # eq. (1) lines 2, 4


def test_a_free_ring_drags_the_gear_only_through_the_oil_film():
    x = 1.0e-3
    f_ring, t_cone, *_rest, ring, _stuck, _, passed = _ring(WET, st.RING_FREE, 0, x, 0.3, 40.0)
    h = WET.film_min + (WET.cone_contact - x) * math.sin(WET.cone_angle)
    shear = 4 * math.pi * WET.oil_viscosity * WET.cone_radius**3 * WET.cone_band_semi_width * 40.0 / h
    assert f_ring == 0.0 and t_cone == pytest.approx(-WET.cone_count * shear)
    assert ring == st.RING_FREE and not passed


def test_a_pressed_slipping_cone_brakes_the_gear_with_its_friction_torque_and_the_ring_blocks():
    pen, v = 3e-6, 0.002
    f_ring, t_cone, _, hold, ring, stuck, _, _ = _ring(
        WET, st.RING_BLOCKING, 0, WET.cone_contact + pen, v, 40.0
    )
    force = WET.contact_stiffness * pen + WET.contact_damping * v
    assert f_ring == pytest.approx(force)
    assert t_cone == pytest.approx(-_cone_capacity(WET, force, WET.cone_friction))  # against the slip
    assert ring == st.RING_BLOCKING and not hold and stuck == 0  # eq. (4) holds with the paper's geometry


def test_a_ring_whose_chamfer_torque_beats_the_cone_lets_the_sleeve_through_even_at_a_light_touch():
    """Eq. (4) violated: T_B > T_C while slipping, whatever the force — here 0.5 N."""
    weak = WET._replace(cone_friction=0.01)
    pen = 0.5 / weak.contact_stiffness
    tb = 0.5 * weak.chamfer_radius * (1 - weak.chamfer_friction * math.tan(weak.chamfer_angle))
    tb /= math.tan(weak.chamfer_angle) + weak.chamfer_friction
    assert tb > _cone_capacity(weak, 0.5, weak.cone_friction)
    out = _ring(weak, st.RING_BLOCKING, 0, weak.cone_contact + pen, 0.0, 40.0, gear_angle=1.25)
    assert out[4] == st.RING_UNBLOCKING and out[6] == 1.25  # the angle at unblocking is kept


def test_a_stuck_cone_holds_what_its_static_friction_can_and_slips_beyond():
    pen = 5e-6
    force = WET.contact_stiffness * pen
    static = _cone_capacity(WET, force, WET.cone_friction_static)
    inside = _ring(WET, st.RING_BLOCKING, 1, WET.cone_contact + pen, 0.0, 0.0, t_drag=-0.3 * static)
    assert inside[3] and inside[5] == 1 and inside[1] == pytest.approx(0.3 * static)  # carries −(drag)
    beyond = _ring(WET, st.RING_BLOCKING, 1, WET.cone_contact + pen, 0.0, 0.0, t_drag=-1.2 * static)
    assert not beyond[3] and beyond[5] == 0
    assert beyond[1] == pytest.approx(_cone_capacity(WET, force, WET.cone_friction))  # dynamic, against it
    # eq. (5): stuck, the chamfer torque exceeds what the cone carries: the ring turns back
    tb = force * WET.chamfer_radius * (1 - WET.chamfer_friction * math.tan(WET.chamfer_angle))
    tb /= math.tan(WET.chamfer_angle) + WET.chamfer_friction
    small = _ring(WET, st.RING_BLOCKING, 1, WET.cone_contact + pen, 0.0, 0.0, t_drag=-0.5 * tb)
    assert small[4] == st.RING_UNBLOCKING and tb < static


def test_option_b_the_ring_turns_the_gear_back_through_the_cone_up_to_its_static_limit():
    b = WET._replace(unblocking_option=1.0)  # "B"
    pen, v = 4e-6, 0.0
    force = b.contact_stiffness * pen
    beta = b.chamfer_angle
    factor = (1 - 0.0 * b.chamfer_friction * math.tan(beta)) / (math.tan(beta) + 0.0)  # σ = tanh(0) = 0
    push = force * b.chamfer_radius * factor
    static = _cone_capacity(b, force, b.cone_friction_static)
    assert push < static
    out = _ring(b, st.RING_UNBLOCKING, 1, b.cone_contact + pen, v, 0.0, sign=1.0)
    assert out[0] == pytest.approx(force) and out[2] == pytest.approx(-push)
    slippery = b._replace(cone_friction_static=0.02, cone_friction=0.015)
    static = _cone_capacity(slippery, force, slippery.cone_friction_static)
    assert push > static
    out = _ring(slippery, st.RING_UNBLOCKING, 1, slippery.cone_contact + pen, v, 0.0, sign=-1.0)
    assert out[2] == pytest.approx(_cone_capacity(slippery, force, slippery.cone_friction))  # dynamic only
    turned = _ring(b, st.RING_UNBLOCKING, 1, b.cone_contact + 1e-3, v, 0.0, gear_angle=-b.ring_rotation)
    assert turned[4] == st.RING_PASSED and turned[7]  # turned back by Δθ_r: passed
    # once passed, the ring is out of the way: no axial force, no torque through the cone, passed only once
    after = _ring(b, st.RING_PASSED, 1, b.cone_contact + pen, v, 3.0, gear_angle=-2 * b.ring_rotation)
    assert (after[0], after[2], after[4], after[7]) == (0.0, 0.0, st.RING_PASSED, False)


def _hub(p, locked, offset_set, psi, x, v=0.0, s=0.0):
    return hub_chamfer(p, locked, offset_set, psi, x, v, s, 1.0 / math.tan(p.chamfer_angle))


def test_the_hub_chamfer_indexes_on_its_flank_and_only_bears_on_its_tip():
    p = WET
    psi = p.tip_half_angle + 0.3 * (p.hub_half_width - p.tip_half_angle)  # on the flank
    surface = p.hub_contact + p.chamfer_radius * (psi - p.tip_half_angle) / math.tan(p.chamfer_angle)
    pen = 2e-6
    f_hub, t_index, locked, interlocked = _hub(p, 0, 1, psi, surface + pen)
    assert f_hub == pytest.approx(p.contact_stiffness * pen)
    t = math.tan(p.chamfer_angle)
    assert t_index == pytest.approx(f_hub * p.chamfer_radius / (t + 0.0))  # λ = +1, at rest σ = 0
    assert locked == 0 and not interlocked
    tip = _hub(p, 0, 1, 0.5 * p.tip_half_angle, p.hub_contact + pen)
    assert tip[0] == pytest.approx(p.contact_stiffness * pen) and tip[1] == 0.0  # tip-on-tip: no torque
    # the tip land's friction, an option: against the gear's turning, μ·F·R_I
    rough = p._replace(tip_land_friction=0.04)
    for s in (2.0, -2.0):
        f, torque, _, _ = _hub(rough, 0, 1, 0.5 * p.tip_half_angle, p.hub_contact + pen, s=s)
        assert torque == pytest.approx(-math.copysign(0.04 * f * p.chamfer_radius, s), rel=1e-6)
    assert _hub(p, 0, 0, psi, surface + pen)[:2] == (0.0, 0.0)  # ψ not yet set: no hub contact


def test_the_hub_chamfers_friction_opposes_the_sliding_along_the_face_not_the_sleeves_axial_motion():
    """The sleeve stalled on the flank (v = 0) while the gear turns: the contact still slides along the face,
    at R_I·s·sin β, and friction acts against it — σ from the tangential relative velocity, so a stalled
    sleeve does not make the chamfer frictionless. A sleeve moving with the face agrees with its own v."""
    p = WET
    psi = p.tip_half_angle + 0.3 * (p.hub_half_width - p.tip_half_angle)
    surface = p.hub_contact + p.chamfer_radius * (psi - p.tip_half_angle) / math.tan(p.chamfer_angle)
    pen = 2e-6
    t, mu, force = math.tan(p.chamfer_angle), p.chamfer_friction, p.contact_stiffness * pen
    for s, sigma in ((2.0, 1.0), (-2.0, -1.0)):  # the gear turning away (deeper) or back
        # the face recedes at R_I·cot β·s: the sleeve kept on it (no penetration rate), v = 0 otherwise
        f_hub, t_index, _, _ = _hub(p, 0, 1, psi, surface + pen, v=0.0, s=s)
        factor = (1 - sigma * mu * t) / (t + sigma * mu)
        expected = f_hub * p.chamfer_radius * factor
        assert t_index == pytest.approx(expected, rel=1e-6), (s, t_index, expected)
    assert force > 0


def test_the_splines_interlock_past_the_chamfers_and_release_behind_the_hub():
    p = WET
    between = 0.5 * (p.hub_half_width + 0.5 * p.chamfer_pitch)  # between the chamfers: no tooth in the way
    short = _hub(p, 0, 1, between, p.hub_contact + 0.9 * p.hub_chamfer_length)
    assert short[2] == 0 and not short[3]
    past = _hub(p, 0, 1, between, p.hub_contact + p.hub_chamfer_length)
    assert past[2] == 1 and past[3] and past[:2] == (0.0, 0.0)
    assert _hub(p, 1, 1, 0.0, p.hub_contact + 1e-4)[2] == 1  # in the gear: stays
    assert _hub(p, 1, 1, 0.0, p.hub_contact - 1e-6)[2] == 0  # withdrawn behind X_C: released


def test_the_phase_named_follows_the_modes():
    nan, x_c = math.nan, 6e-3
    cases = {  # (locked, engaged at, ψ set, x, ring) → phase
        (1, 0.1, 1, 9e-3, st.RING_PASSED): st.ENGAGED,
        (1, nan, 1, 8e-3, st.RING_PASSED): st.FINAL_TRAVEL,
        (0, 0.1, 1, 3e-3, st.RING_PASSED): st.WITHDRAWING,
        (0, nan, 1, 6.5e-3, st.RING_PASSED): st.INDEXING,
        (0, nan, 0, 6.5e-3, st.RING_PASSED): st.SECONDARY,  # past X_C but ψ not yet taken
        (0, nan, 1, 5e-3, st.RING_BLOCKING): st.SYNCHRONISING,  # ψ set, back before X_C (override)
        (0, nan, 0, 3e-3, st.RING_UNBLOCKING): st.UNBLOCKING,
        (0, nan, 0, 1e-3, st.RING_FREE): st.PRESYNC,
    }
    got = {case: _phase(case[0], case[1], case[2], case[3], x_c, case[4]) for case in cases}
    assert {k: st.PHASE_NAMES[v] for k, v in got.items()} == {k: st.PHASE_NAMES[v] for k, v in cases.items()}


# -- the plant as a whole ---------------------------------------------------------------------------------
def test_the_speed_sensors_are_the_shafts_in_rpm():
    plant = Plant(WET, "up", 0.25)
    hub = WET.output_speed  # model-notes §1.9.7: the hub at the output speed …
    gear = WET.upshift_ratio * hub / WET.target_ratio  # … the gear dragged to the drum's speed / γ₄
    sensors = plant.sensors()
    assert sensors.output_shaft_rpm == pytest.approx(hub * RPM)
    assert sensors.target_gear_rpm == pytest.approx(gear * RPM)
    assert sensors.input_shaft_rpm == pytest.approx(WET.target_ratio * gear * RPM)


def test_the_trace_starts_with_the_state_at_t_0():
    plant = Plant(WET, "up", 0.25, trace=True, trace_capacity_s=0.01)
    plant.advance_to(1e-3)
    trace = plant.trace()
    hub, gear = WET.output_speed, WET.upshift_ratio * WET.output_speed / WET.target_ratio
    assert trace["time_s"][0] == 0.0 and trace["slip_rad_s"][0] == pytest.approx(gear - hub)
    assert np.all(np.diff(trace["time_s"]) > 0) and trace["time_s"][-1] == pytest.approx(1e-3)


def test_a_runaway_slip_is_caught_and_says_when():
    plant = Plant(WET._replace(tool_fitted=0.0), "up", 0.25)  # no tool: the slip alone runs away
    plant.advance_to(0.060)
    plant.S[st.SLIP] = 1e7  # rad/s: far beyond ten times the shaft speeds
    with pytest.raises(PlantDiverged, match=r"at t = 60\.5 ms: slip 9\.\d+e\+06 rad/s"):
        plant.advance_to(0.0605)


def test_an_impossible_travel_order_names_the_chamfer_lengths_in_mm(wet):
    with pytest.raises(ParamError) as info:
        load_params(overrides={"sleeve.hub_contact_mm": 8.9})
    lengths = re.findall(r"\(([\d.]+) mm\)", str(info.value))
    assert [float(v) for v in lengths] == pytest.approx(
        [wet.ring_chamfer_length * 1e3, wet.hub_chamfer_length * 1e3], abs=0.006
    )
    # the hub chamfer: R_I·(ψ_c − ψ_tip)·cot β, from the documented geometry
    delta = 2 * math.pi / 57
    expected = 60.0 * (0.45 * delta - 0.1 / 60.0) / math.tan(math.radians(65))  # mm
    assert float(lengths[1]) == pytest.approx(expected, abs=0.006)


# -- the ranges docs/parameters.md states ---------------------------------------------------------------
def _documented_parameters():
    """key → the "accepted" cell of the table (cells split on the unescaped bars)."""
    rows = {}
    for line in (ROOT / "docs" / "parameters.md").read_text().splitlines():
        cells = [c.strip() for c in re.split(r"(?<!\\)\|", line)[1:-1]]
        if len(cells) == 5 and cells[0].startswith("`"):
            rows[cells[0].strip("`")] = cells[3]
    return rows


DOCUMENTED = _documented_parameters()


def test_the_parameter_reference_lists_every_key():
    assert set(DOCUMENTED) == set(FIELDS)


@pytest.mark.parametrize("key", sorted(FIELDS))
def test_each_parameter_accepts_its_documented_range_and_nothing_beyond(key):
    field, accepted = FIELDS[key], DOCUMENTED[key]
    if " … " not in accepted:  # a choice or a bool: the words listed
        words = [w.strip() for w in accepted.replace("\\|", "|").split("|")]
        if field.kind in ("bool", "auto"):  # true / false are TOML booleans, "auto" a string
            values = [w == "true" if w in ("true", "false") else w for w in words]
        else:
            values = words
        for value in values:
            _coerce(field, value, "test")
        with pytest.raises(ParamError, match=re.escape(key)):
            _coerce(field, "sparkle" if field.kind == "choice" else 1, "test")
        return
    whole = accepted.endswith("(whole)")
    lo, hi = (float(v) for v in accepted.replace("(whole)", "").split(" … "))
    for edge in (lo, hi):
        assert _coerce(field, int(edge) if whole else edge, "test") == edge
    step = 1 if whole else 1e-6 * max(abs(lo), abs(hi), 1e-300)
    for beyond in (lo - step, hi + step):
        with pytest.raises(ParamError, match=re.escape(key)):
            _coerce(field, int(beyond) if whole else beyond, "test")
    if whole:
        with pytest.raises(ParamError, match="whole number"):
            _coerce(field, lo + 0.5, "test")


# -- more of the step's blocks ----------------------------------------------------------------------------
def test_sign_is_minus_one_zero_or_one():
    from dctsim.plant.physics.contacts import sign

    assert [sign(v) for v in (-3.0, -1e-300, 0.0, 1e-300, 0.5, 7.0)] == [-1.0, -1.0, 0.0, 1.0, 1.0, 1.0]


def test_drag_is_smoothed_through_zero_speed():
    """Inside the smoothing band the sign is tanh(ω/w): half the band gives tanh(0.5) of the gear group."""
    width = 0.05
    got = drag_torque(0.5 * width, 0.0, 1.08, 0.8, 0.0, 0.0, False, width)
    assert got == pytest.approx(-0.8 * math.tanh(0.5))


def test_an_ideal_actuator_pushes_with_its_force_either_way_and_not_at_all_when_off():
    from dctsim.plant.dynamics import _sleeve_forces

    ideal = WET._replace(ideal_force=400.0)
    away = 3e-3  # outside the detent notch, inside the travel: only the actuator and the detent friction
    friction = ideal.detent_friction * math.tanh(0.0)
    for (active, idle), force in {(True, False): 400.0, (False, True): -400.0, (False, False): 0.0}.items():
        f_hyd, f_detent, f_stop = _sleeve_forces(ideal, 0.0, 0.0, active, idle, away, 0.0)
        assert (f_hyd, f_detent, f_stop) == (pytest.approx(force), pytest.approx(friction), 0.0)
    f_hyd, *_ = _sleeve_forces(WET, 12e5, 2e5, True, False, away, 0.0)  # hydraulic: A_S·(P₁ − P₂)
    assert f_hyd == pytest.approx(math.pi * 0.02**2 / 4 * 10e5)


def test_option_a_passes_the_ring_once_the_sleeve_clears_the_ring_chamfer():
    from dctsim.plant.dynamics import _path_events

    p = WET  # option A
    clear = p.cone_contact + p.ring_chamfer_length
    S, M, E = st.new_state()
    M[st.RING] = st.RING_UNBLOCKING
    _path_events(S, M, E, p, clear - 2e-6, clear - 1e-6, 3.0, 0.02, 5e-6)  # not yet
    assert M[st.RING] == st.RING_UNBLOCKING and math.isnan(E[st.EV_UNBLOCKED])
    _path_events(S, M, E, p, clear - 1e-6, clear + 3e-6, 3.0, 0.02, 5e-6)
    assert M[st.RING] == st.RING_PASSED
    assert E[st.EV_UNBLOCKED] == pytest.approx(0.02 + 5e-6 * 0.25)  # interpolated: a quarter into the step


def test_option_a_takes_the_cones_load_off_as_the_ring_turns_not_at_its_start():
    """SEED §1.2 stage 3: "as unblocking completes load is removed from the cone clutch" — the load at
    unblocking, F, falls with the ring's turn (the sleeve over L_r): F·(1 − (x − X₀)/L_r)."""
    p = WET  # option A
    load = 400.0  # N
    x_quarter = p.cone_contact + 0.25 * p.ring_chamfer_length
    static_left = _cone_capacity(p, 0.75 * load, p.cone_friction_static)
    held = _ring(p, st.RING_UNBLOCKING, 1, x_quarter, 0.1, 0.0, t_drag=-0.9 * static_left, load=load)
    assert held[3] and held[5] == 1 and held[1] == pytest.approx(0.9 * static_left)  # carries −(drag)
    broke = _ring(p, st.RING_UNBLOCKING, 1, x_quarter, 0.1, 0.0, t_drag=-1.1 * static_left, load=load)
    assert not broke[3] and broke[5] == 0
    assert broke[1] == pytest.approx(_cone_capacity(p, 0.75 * load, p.cone_friction))  # s = 0: no shear
    # slipping at +3 rad/s, the dynamic torque at what is left of the load brakes it
    slipping = _ring(p, st.RING_UNBLOCKING, 0, x_quarter, 0.1, 3.0, load=load)
    shear = viscous_cone_torque(
        3.0, p.film_min, p.film_viscosity, p.cone_radius, p.cone_band_semi_width, p.cone_count
    )
    assert slipping[1] == pytest.approx(-_cone_capacity(p, 0.75 * load, p.cone_friction) - shear)
    # the ring back at neutral (the sleeve past L_r): nothing is left to hold even a small drag
    back = p.cone_contact + p.ring_chamfer_length
    done = _ring(p, st.RING_UNBLOCKING, 1, back, 0.1, 0.0, t_drag=-0.01, load=load)
    assert not done[3] and done[5] == 0


def test_option_a_the_cone_holds_the_synchronised_gear_into_the_unblocking_until_the_drag_beats_it():
    """The wet up-shift synchronises, the ring turns back: its cone, still loaded, keeps the slip at zero
    for the first of the ring's turn (it did not: the load went at the turn's start, the drag regenerating
    slip from its first step), and the slip at the ring's passing is what the drag made since it broke."""
    plant = Plant(WET, "up", 0.25, trace=False)
    plant.command(active=True)
    t = 0.0
    while plant.M[st.RING] != st.RING_UNBLOCKING:
        t += 1e-5
        plant.advance_to(t)
        assert t < 0.2
    x_start = plant.S[st.POSITION]
    held_for = 0
    while plant.S[st.SLIP] == 0.0 and plant.M[st.RING] == st.RING_UNBLOCKING:
        held_for += 1
        plant.advance_to(plant.time + WET.step)
    assert held_for >= 10  # at least 10 steps (50 µs) of the turn with the gear held
    turned = (plant.S[st.POSITION] - x_start) / WET.ring_chamfer_length
    assert 0.0 < turned < 1.0  # it broke away before the ring was back, once the load had fallen enough


def test_the_hub_chamfer_flank_recedes_with_the_slip_in_the_contact_damping():
    """On the flank the surface moves at R_I·cot β·sgn ψ·s (model-notes §1.9.5): the damping sees the sleeve
    velocity less that — checked in a whole plant step, which computes cot β itself."""
    plant = Plant(WET, "up", 0.25)
    p = WET
    psi = p.tip_half_angle + 0.5 * (p.hub_half_width - p.tip_half_angle)
    surface = p.hub_contact + p.chamfer_radius * (psi - p.tip_half_angle) / math.tan(p.chamfer_angle)
    pen, v, s = 1e-5, 0.2, 5.0
    S, M = plant.S, plant.M
    M[st.OFFSET_SET], M[st.LOCKED], M[st.RING] = 1, 0, st.RING_PASSED
    S[st.POSITION], S[st.VELOCITY], S[st.SLIP], S[st.OFFSET] = surface + pen, v, s, psi
    plant.advance_to(p.step)  # one step: the diagnostic force is the one the step began with
    rate = p.chamfer_radius / math.tan(p.chamfer_angle) * s
    assert S[st.HUB_FORCE] == pytest.approx(p.contact_stiffness * pen + p.contact_damping * (v - rate))


def test_the_plant_takes_whole_steps_to_each_time_it_is_given():
    """k ms at a 2 µs step is 500·k steps, also where k·1e-3 / 2e-6 falls a hair short (k = 11)."""
    plant = Plant(load_params(overrides={"numerics.step_us": 2}), "up", 0.25)
    for k in range(1, 41):
        plant.advance_to(k * 1e-3)
        assert plant.M[st.STEP_COUNT] == 500 * k and plant.time == pytest.approx(k * 1e-3, abs=1e-15), k


def test_a_parameter_file_missing_keys_names_the_first_and_counts_the_rest(tmp_path):
    text = (ROOT / "plant" / "params" / "wet_4th.toml").read_text()
    lines = [ln for ln in text.splitlines() if not ln.startswith(("mass_kg", "damping_Ns_per_m", "bore_mm"))]
    path = tmp_path / "short.toml"
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(ParamError, match=r"missing key '[a-z_.]+' \(and 2 more\)$"):
        load_params(path)


def test_the_tool_is_refused_exactly_where_its_fastest_swing_outruns_the_step():
    """ω = √(K_C·(1/I_C0 + 1/I_FW)) (eq. 12, initial inertia): accepted at ω·dt = 0.49, refused at 0.51."""
    i_c0, i_fw, dt = 1e-5, WET.gear_inertia, 5e-6

    def stiffness(omega_dt):
        return (omega_dt / dt) ** 2 / (1 / i_c0 + 1 / i_fw)

    base = {"excitation.inertia_initial_kg_m2": i_c0}
    load_params(overrides={**base, "excitation.stiffness_Nm_per_rad": stiffness(0.49)})
    k = stiffness(0.51)
    with pytest.raises(ParamError) as info:
        load_params(overrides={**base, "excitation.stiffness_Nm_per_rad": k})
    hz = math.sqrt(k * (1 / i_c0 + 1 / i_fw)) / (2 * math.pi)
    assert f"swings at {hz:.4g} Hz" in str(info.value) and "now 0.51" in str(info.value)


# -- the geometry, the mechanics and the solver ------------------------------------------------------------
def test_the_derived_geometry_is_the_tooth_geometrys():
    """From the documented set (R_I 60 mm, N_C 57, Δθ_r 0.25 δ, ψ_c 0.45 δ, tip land 0.1 mm, β 65°, D_S 20 mm,
    orifices 2.214 mm): δ = 2π/N_C, L_r = R_I·Δθ_r·cot β, L_c = R_I·(ψ_c − ψ_tip)·cot β, A = πD²/4."""
    delta, cot = 2 * math.pi / 57, 1 / math.tan(math.radians(65))
    expected = {
        "chamfer_pitch": delta,
        "ring_rotation": 0.25 * delta,
        "ring_chamfer_length": 60e-3 * 0.25 * delta * cot,
        "hub_half_width": 0.45 * delta,
        "tip_half_angle": 0.1 / 60,
        "hub_chamfer_length": 60e-3 * (0.45 * delta - 0.1 / 60) * cot,
        "piston_area": math.pi * 0.020**2 / 4,
        "orifice_active_area": math.pi * 2.214e-3**2 / 4,
        "orifice_idle_area": math.pi * 2.214e-3**2 / 4,
    }
    assert {k: getattr(WET, k) for k in expected} == pytest.approx(expected, rel=1e-12)


def test_the_mechanics_are_newtons_second_law_by_symplectic_euler():
    from dctsim.plant.dynamics import _integrate_mechanics

    heavy = WET._replace(sleeve_mass=2.5, tool_fitted=0.0)
    x, v, s, dt, force, torque = 3e-3, 0.2, 40.0, 5e-6, 150.0, -2.0
    x1, v1, s1, *_ = _integrate_mechanics(heavy, x, v, s, 0.0, dt, force, torque, False, False, 0.0, 0.0)
    assert v1 == pytest.approx(v + dt * force / 2.5)  # m·ẍ = F
    assert x1 == pytest.approx(x + dt * v1)  # positions with the new velocity
    assert s1 == pytest.approx(s + dt * torque / heavy.gear_inertia)  # I·ṡ = T
    held = _integrate_mechanics(heavy, x, v, s, 0.0, dt, force, torque, True, False, 0.0, 0.0)
    assert held[2] == 0.0  # interlocked or held by the stuck cone: no slip


def test_the_tools_natural_frequency_through_its_gear_pair():
    """ω² = K_C·(1/I_C + γ²/(γ²·I_FW + I_P)) (eq. 12 in gear coordinates), here with γ = 2 and a pinion."""
    from dctsim.plant.physics.excitation import natural_frequency

    k, i_c, i_fw, gamma, i_p = 825.0, 0.02, 0.0091, 2.0, 0.004
    omega = math.sqrt(k * (1 / i_c + gamma**2 / (gamma**2 * i_fw + i_p)))
    assert natural_frequency(k, i_c, i_fw, gamma, i_p) == pytest.approx(omega / (2 * math.pi))


def test_the_cylinder_step_solves_the_trapezoidal_rule_even_at_the_stiff_end():
    """One step of eqs. (10)/(11): P₁ − P₀ = ½·(Δt/V)·(β(P₀)·f(P₀) + β(P₁)·f(P₁)), f the net inflow, β the
    oil's with its entrained air — the returned P₁ satisfies it to 1 Pa, also a hair below the supply where
    the orifice is stiffest and near vacuum where the air is softest."""
    from dctsim.plant.physics.hydraulics import cylinder_pressure_step

    p = WET
    r = p.sqrt_regularisation
    area = p.orifice_active_area
    k_o = p.discharge_coefficient * area * math.sqrt(2 / p.oil_density)
    k_l = p.discharge_coefficient * math.pi * p.bore * p.seal_clearance * math.sqrt(2 / p.oil_density)

    def ssqrt(dp):
        return dp / (dp * dp + r * r) ** 0.25

    def inflow(pressure, supply, q_disp):
        return k_o * ssqrt(supply - pressure) - q_disp - k_l * ssqrt(pressure - p.exhaust_pressure)

    def beta(pressure):  # isothermal air of 0.5 % at 1 atm in the oil
        absolute = pressure + 1.01325e5
        a = p.air_fraction / (1 - p.air_fraction) * 1.01325e5 / absolute
        return p.bulk_modulus * (1 + a) / (1 + a * p.bulk_modulus / absolute)

    volume, dt = p.dead_volume + p.piston_area * p.full_travel, p.step
    cases = ((0.0, 17.79e5, 0.0), (17.7899e5, 17.79e5, 0.0), (10e5, 17.79e5, 2e-5), (-0.5e5, 0.0, -3e-4))
    for old, supply, q_disp in cases:
        new = cylinder_pressure_step(old, supply, q_disp, volume, area, dt, p)
        f_old, f_new = beta(old) * inflow(old, supply, q_disp), beta(new) * inflow(new, supply, q_disp)
        residual = new - old - 0.5 * dt / volume * (f_old + f_new)
        assert abs(residual) < 1.0, (old, new, residual)


def test_air_in_the_oil_softens_it_at_low_pressure():
    """β_eff = β·(1 + a)/(1 + a·β/p), a = α₀/(1 − α₀)·p₀/p: 0.9·β at 20 bar, 2 % of β at 1 atm."""
    from dctsim.plant.physics.hydraulics import effective_bulk_modulus

    assert effective_bulk_modulus(20e5, 1e9, 0.005)[0] == pytest.approx(0.8968e9, rel=1e-3)
    assert effective_bulk_modulus(0.0, 1e9, 0.005)[0] == pytest.approx(0.0199e9, rel=1e-2)
    assert effective_bulk_modulus(50e5, 1e9, 0.0) == (1e9, 0.0)  # no air: the seed's constant β


def test_a_cylinder_drawn_faster_than_it_fills_cavitates_and_refills_its_cavity_before_the_pressure_rises():
    """Volume balance, written out: a 4 cm³ chamber venting to exhaust whose piston draws 0.3 L/s for 10 ms
    (3 cm³) gets ≈ 0.41 cm³ through its orifice (0.95 bar across it) and ≈ 0.30 cm³ from its 0.5 % of air
    expanding isothermally to the vapour pressure; the rest is a vapour cavity. With the valve to the
    supply the cavity is refilled at the vapour pressure, and only then does the pressure rise."""
    from dctsim.plant.physics.hydraulics import VAPOUR_PRESSURE, cylinder_step

    p, volume, dt = WET, 4e-6, WET.step
    pressure, void = 0.0, 0.0
    for _ in range(round(0.01 / dt)):
        pressure, void = cylinder_step(pressure, void, 0.0, 3e-4, volume, p.orifice_active_area, dt, p)
    k_o = p.discharge_coefficient * p.orifice_active_area * math.sqrt(2 / p.oil_density)
    through_orifice = k_o * math.sqrt(0.95e5) * 0.01
    air = p.air_fraction / (1 - p.air_fraction) * volume * (1.01325e5 / (1.01325e5 + VAPOUR_PRESSURE) - 1)
    assert pressure == VAPOUR_PRESSURE
    assert void == pytest.approx(3e-6 - through_orifice - air, rel=0.1)
    steps = 0
    while void > 0.0:
        pressure, void = cylinder_step(pressure, void, 18e5, 0.0, volume, p.orifice_active_area, dt, p)
        assert pressure == VAPOUR_PRESSURE
        steps += 1
    fill = k_o * math.sqrt(18e5 - VAPOUR_PRESSURE)
    assert steps * dt == pytest.approx((3e-6 - through_orifice - air) / fill, rel=0.15)
    for _ in range(2000):  # 10 ms: the air, near vacuum a large volume, is compressed again first
        pressure, void = cylinder_step(pressure, void, 18e5, 0.0, volume, p.orifice_active_area, dt, p)
    assert pressure > 10e5 and void == 0.0


def test_the_divergence_bound_is_ten_times_the_shaft_speeds_plus_100():
    """bound = 10·(|ω_H| + |ω_e|/γ₄ + 100) rad/s: a slip 3 rad/s inside runs on, 3 beyond stops."""
    p = WET._replace(tool_fitted=0.0)
    hub = p.output_speed
    bound = 10 * (hub + p.upshift_ratio * hub / p.target_ratio + 100)
    inside = Plant(p, "up", 0.25)
    inside.S[st.SLIP] = bound - 3.0
    inside.advance_to(p.step)  # one step: drag moves the slip by far less than 3 rad/s
    outside = Plant(p, "up", 0.25)
    outside.S[st.SLIP] = bound + 3.0
    with pytest.raises(PlantDiverged, match=f"physical bound {bound:.0f} rad/s"):
        outside.advance_to(p.step)


#: the unit a key's name ends with → its SI factor, written out here (docs/parameters.md: "the unit is in the
#: key's name and converted to SI on load"); a key without one of these is dimensionless or SI already
UNIT_SUFFIX = {
    "_mm": 1e-3,
    "_um": 1e-6,
    "_cm3": 1e-6,
    "_deg": math.pi / 180,
    "_rpm": 2 * math.pi / 60,
    "_bar": 1e5,
    "_GPa": 1e9,
    "_pct": 1e-2,
    "_ms": 1e-3,
    "_us": 1e-6,
}


@pytest.mark.parametrize("clutch", ["wet", "dry"])
def test_every_number_of_a_parameter_file_reaches_the_model_in_si(clutch):
    import tomllib

    doc = tomllib.loads((ROOT / "plant" / "params" / f"{clutch}_4th.toml").read_text())
    params = load_params(clutch=clutch)
    checked = 0
    for key, field in FIELDS.items():
        if field.kind not in ("float", "int"):
            continue
        section, name = key.split(".")
        factor = next((f for suffix, f in UNIT_SUFFIX.items() if name.endswith(suffix)), 1.0)
        assert getattr(params, field.attr) == pytest.approx(doc[section][name] * factor, rel=1e-12), key
        checked += 1
    assert checked >= 50


def test_the_trace_has_a_row_every_trace_interval():
    params = load_params(clutch="wet")  # numerics.trace_interval_us = 50, step_us = 5
    plant = Plant(params, "up", 0.25, trace=True)
    plant.command(True, False, False)
    plant.advance_to(2e-3)
    t = plant.trace()["time_s"]
    assert np.diff(t) == pytest.approx(np.full(len(t) - 1, 50e-6))


@pytest.mark.parametrize(
    "old, new, expected_s",
    [(0.5, 1.5, 0.0105), (1.5, 0.5, 0.0105), (0.9, 1.0, 0.011), (1.0, 1.0, 0.011)],
    ids=["rising", "falling", "reached-at-the-end", "level"],
)
def test_an_event_is_timed_where_the_step_crosses_its_level(old, new, expected_s):
    """Linear interpolation in the step from t = 10 ms to 11 ms across the level 1.0; a value that does not
    move within the step is stamped at its end."""
    from dctsim.plant.dynamics import _crossing

    assert _crossing(old, new, 1.0, 0.010, 0.001) == pytest.approx(expected_s, abs=1e-12)


def test_the_gearbox_takes_a_drive_state_only_when_it_changes_beyond_the_signals_resolution():
    """VEH_DriveState repeats every 10 ms; the same speed again (or within half its 0.25 rpm resolution) is no
    change of the vehicle side: only real changes are applied and listed."""
    from dctsim.dbc import Codec
    from dctsim.plant.single.node import SynchroniserPlantNode

    codec = Codec()
    node = SynchroniserPlantNode(load_params(clutch="wet"), "up", 0.25, codec)  # hub at 3000 rpm, 3rd engaged

    def drive(rpm, t):
        data = codec.encode("VEH_DriveState", {"OutputShaftSpeed": rpm, "EngagedGear": 3})
        node.on_frame(codec.decode_message("VEH_DriveState", data), t)

    for k in range(5):
        drive(3000.0, k * 0.01)
    drive(3000.1, 0.05)  # rounds to 3000.0 on the bus
    drive(2990.0, 0.06)
    assert node.drive_changes == [(0.06, 2990.0, 3)]
