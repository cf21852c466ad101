"""Physics checks that fail if the physics is wrong: closed forms, balances, signs, convergence."""

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dctsim.plant import Plant, load_params
from dctsim.plant import state as dyn
from dctsim.plant.physics.chamfer import blocking_torque
from dctsim.plant.physics.cone import cone_friction_torque, viscous_cone_torque
from dctsim.plant.physics.excitation import natural_frequency
from dctsim.plant.physics.hydraulics import steady_pressure


def _run(p, shift="up", alignment=0.25, t_max=0.3, active=True):
    plant = Plant(p, shift, alignment)
    plant.command(active=active)
    t = 0.0
    while not plant.engaged and t < t_max:
        t += 0.001
        plant.advance_to(t)
    return plant


@pytest.mark.parametrize("cones", [1, 2])
def test_synchronisation_time_matches_closed_form_under_constant_force(cones):
    """Cone contact → synchronised equals I·Δω/(T_C − T_D) for a constant axial force (eq. 1, line 2)."""
    force = 500.0
    p = load_params(
        clutch="dry",
        overrides={
            "actuator.ideal_force_N": force,
            "excitation.fitted": False,
            "cone.count": cones,
            "numerics.trace_interval_us": 5,
        },
    )
    plant = _run(p)
    ev = plant.events()
    tr = plant.trace()
    t = tr["time_s"]
    # start once the sleeve has stopped bouncing on the ring: from then on the axial force is the actuator's
    before_sync = t < ev["synchronised"] - 0.001
    unsettled = np.nonzero(before_sync & (np.abs(tr["ring_force_n"] - force) > 0.01 * force))[0]
    start = t[unsettled[-1] + 1]
    in_sync = (t >= start) & before_sync
    assert ev["synchronised"] - start > 0.5 * (ev["synchronised"] - ev["cone_contact"])  # most of the phase
    slip_at_start = np.interp(start, t, tr["slip_rad_s"])
    drag = float(np.mean(tr["drag_torque_nm"][in_sync]))  # dry drag: constant during the phase
    # eq. (1) line 2, written out here: T_C = n_c·μ_C·F_A·R_C / sin α (the cones are surfaces in parallel)
    cone = cones * p.cone_friction * force * p.cone_radius / math.sin(p.cone_angle)
    expected = p.gear_inertia * slip_at_start / (cone - drag)  # up-shift: s > 0, the cone opposes it
    measured = ev["synchronised"] - start
    assert measured == pytest.approx(expected, rel=0.01)


@pytest.mark.parametrize("cones", [1, 2, 3])
def test_cone_torques_scale_with_the_number_of_cones(cones):
    """Eq. (1) with the paper's cone (R_C 47.5 mm, α 7°, μ_C 0.12): 500 N gives 0.12·500·0.0475/sin 7° =
    23.386 N·m per cone; the viscous line 4π·μ·R_C³·b·θ̇/h per cone (0.017 Pa·s, b 4 mm, 20 µm, 10 rad/s)."""
    friction = cone_friction_torque(500.0, 0.12, 0.0475, math.radians(7.0), cones)
    assert friction == pytest.approx(cones * 23.3857, rel=1e-4)
    viscous = viscous_cone_torque(10.0, 20e-6, 0.017, 0.0475, 4e-3, cones)
    assert viscous == pytest.approx(cones * 4 * math.pi * 0.017 * 0.0475**3 * 4e-3 * 10.0 / 20e-6, rel=1e-12)


def test_steady_cylinder_pressure_is_the_orifice_leak_balance(dry):
    """While the ring blocks the sleeve, cylinder 1 settles where orifice inflow equals seal leakage."""
    plant = Plant(dry, "up", 0.25)
    plant.command(active=True)
    plant.advance_to(0.045)  # sleeve held at X₀ since ~11 ms, solenoid at 99.6 % of P_IN
    assert plant.phase == "synchronising"
    ps = plant.S[dyn.PS_ACTIVE]
    # eqs. (10)–(11) at rest, written out: C_D·A_o·√(P_S − P) = C_D·A_L·√(P − P_EX), A_L = π·D_S·C_RS
    orifice, leak = math.pi * dry.orifice_active**2 / 4, math.pi * dry.bore * dry.seal_clearance
    expected = dry.exhaust_pressure + (ps - dry.exhaust_pressure) * orifice**2 / (orifice**2 + leak**2)
    closed_form = steady_pressure(
        ps, dry.exhaust_pressure, dry.orifice_active_area, dry.bore, dry.seal_clearance
    )
    assert closed_form == pytest.approx(expected, rel=1e-12)
    assert plant.S[dyn.P_ACTIVE] == pytest.approx(expected, rel=0.002)
    assert expected < 0.99 * ps  # the leak costs a visible pressure drop, so the check is not vacuous


def test_solenoid_follows_eq9_on_and_off(dry):
    plant = Plant(dry, "up", 0.25)
    plant.command(active=True)
    tau, supply = dry.solenoid_tau, dry.supply_pressure
    plant.advance_to(0.004)
    assert plant.S[dyn.PS_ACTIVE] == pytest.approx(supply * (1 - math.exp(-0.004 / tau)), rel=1e-9)
    plant.command(active=False)
    p_off = plant.S[dyn.PS_ACTIVE]
    plant.advance_to(0.010)
    assert plant.S[dyn.PS_ACTIVE] == pytest.approx(p_off * math.exp(-0.006 / tau), rel=1e-9)


@pytest.mark.parametrize("release_ms", [3.0, 0.0])
def test_solenoid_release_time_constant(release_ms):
    """τ_off sets the release lag alone; 0 is eq. (9)'s idle line taken literally: P_S = P_EX at once."""
    p = load_params(clutch="dry", overrides={"hydraulics.solenoid_release_time_constant_ms": release_ms})
    plant = Plant(p, "up", 0.25)
    plant.command(active=True)
    plant.advance_to(0.004)
    assert plant.S[dyn.PS_ACTIVE] == pytest.approx(
        p.supply_pressure * (1 - math.exp(-0.004 / p.solenoid_tau)), rel=1e-9
    )
    plant.command(active=False)
    p_off = plant.S[dyn.PS_ACTIVE]
    plant.advance_to(0.005)
    expected = p_off * math.exp(-0.001 / p.solenoid_release_tau) if release_ms > 0 else p.exhaust_pressure
    assert plant.S[dyn.PS_ACTIVE] == pytest.approx(expected, rel=1e-9, abs=1e-9)
    assert p_off > 0.3 * p.supply_pressure  # the release is visible, so the check is not vacuous


@pytest.mark.parametrize("inputs", ["solenoid", "ideal-valve", "ideal-cylinder", "ideal-push-back"])
def test_override_inputs_idealise_only_an_override(inputs):
    """Idle solenoid energised before interlock (an override): eq. (9)'s lag is skipped (ideal-valve) or the
    cylinder pressures step too (ideal-cylinder); a disengagement from the engaged gear always lags."""
    p = load_params(clutch="wet", overrides={"hydraulics.override_inputs": inputs})
    plant = Plant(p, "up", 0.25)
    plant.command(active=True)
    plant.advance_to(0.030)  # the ring is blocking: an engagement under way
    assert plant.M[dyn.RING] == dyn.RING_BLOCKING
    p_active = plant.S[dyn.P_ACTIVE]
    plant.command(idle=True)
    plant.advance_to(0.030 + p.step)
    lag = 1.0 - math.exp(-p.step / p.solenoid_tau)
    if inputs == "solenoid":
        assert plant.S[dyn.PS_IDLE] == pytest.approx(p.supply_pressure * lag, rel=1e-9)
        assert plant.S[dyn.P_IDLE] < 0.01 * p.supply_pressure
    else:
        assert plant.S[dyn.PS_IDLE] == p.supply_pressure and plant.S[dyn.PS_ACTIVE] == p.exhaust_pressure
        if inputs in ("ideal-valve", "ideal-push-back"):  # the cylinders still fill through the orifices
            assert 0.0 < plant.S[dyn.P_IDLE] < 0.5 * p.supply_pressure
            assert 0.5 * p_active < plant.S[dyn.P_ACTIVE] < p_active
        else:
            assert plant.S[dyn.P_IDLE] == p.supply_pressure and plant.S[dyn.P_ACTIVE] == p.exhaust_pressure

    engaged = Plant(p, "up", 0.75)  # no override: engage, then disengage with the idle solenoid
    engaged.command(active=True)
    t = 0.0
    while not engaged.engaged:
        t += 1e-3
        engaged.advance_to(t)
        assert t < 0.2
    engaged.command(idle=True)
    engaged.advance_to(t + p.step)
    assert engaged.S[dyn.PS_IDLE] == pytest.approx(p.supply_pressure * lag, rel=1e-9)
    assert engaged.M[dyn.OVERRIDING] == 0


@pytest.mark.parametrize("inputs", ["ideal-valve", "ideal-push-back"])
def test_the_active_side_applied_again_after_a_push_back_steps_or_lags(inputs):
    """Fig. 9: after the ideal push-back, the re-application of the active side is ideal too (ideal-valve)
    or has eq. (9)'s lags again — P_S of the active valve rising with τ, the idle's falling with τ_off."""
    p = load_params(clutch="wet", overrides={"hydraulics.override_inputs": inputs})
    plant = Plant(p, "up", 0.25)
    plant.command(active=True)
    plant.advance_to(0.030)
    plant.command(idle=True)  # the push-back
    plant.advance_to(0.0305)
    assert plant.S[dyn.PS_IDLE] == p.supply_pressure and plant.S[dyn.PS_ACTIVE] == p.exhaust_pressure
    plant.command(active=True)  # the active side again
    plant.advance_to(0.0305 + p.step)
    assert plant.M[dyn.OVERRIDING] == 1  # still the same override
    if inputs == "ideal-valve":
        assert plant.S[dyn.PS_ACTIVE] == p.supply_pressure and plant.S[dyn.PS_IDLE] == p.exhaust_pressure
    else:
        rise = 1.0 - math.exp(-p.step / p.solenoid_tau)
        fall = math.exp(-p.step / p.solenoid_release_tau)
        assert plant.S[dyn.PS_ACTIVE] == pytest.approx(p.supply_pressure * rise, rel=1e-9)
        assert plant.S[dyn.PS_IDLE] == pytest.approx(p.supply_pressure * fall, rel=1e-9)


@pytest.mark.parametrize("continuity", ["velocity", "momentum", "gear"])
def test_excitation_step_continuity(continuity):
    """Eq. (13) step: θ̇_C continuous; ΔI joining at rest relative to the hub (I_C0·θ̇_C = I_C·θ̇_C⁺); or ΔI
    joining turning with the gear (I_C·θ̇_C⁺ = I_C0·θ̇_C + ΔI·θ̇_gear)."""
    p = load_params(
        clutch="dry", overrides={"excitation.step_continuity": continuity, "excitation.fitted": True}
    )
    plant = Plant(p, "up", 0.25)
    plant.advance_to(0.001)
    before = plant.S[dyn.TOOL_SPEED]
    assert abs(before) > 100.0  # the tool turns with the gear, 128 rad/s of slip
    plant.S[dyn.TOOL_SPEED] = before + 10.0  # and swings 10 rad/s faster than it
    gear = plant.S[dyn.SLIP]
    plant.command(excitation=True)
    plant.advance_to(0.001 + p.step)  # one plant step
    after = plant.S[dyn.TOOL_SPEED]
    i0, i1 = p.tool_inertia_initial, p.tool_inertia_final
    expected = {
        "velocity": before + 10.0,
        "momentum": (before + 10.0) * i0 / i1,
        "gear": (i0 * (before + 10.0) + (i1 - i0) * gear) / i1,
    }[continuity]
    # the spring acts for that one step too: K·θ·dt/I_C is below 0.1 % of the slip here
    assert after == pytest.approx(expected, rel=1e-3)
    if continuity == "gear":  # the swing relative to the gear is shared with ΔI: almost all of it is gone
        assert abs(after - gear) < 0.05 * 10.0


def _mechanism_energy(plant: Plant) -> float:
    """The gear's and the tool's energy in the hub's frame (the hub turns at constant speed), J: ½·I·s² of
    the gear with the tool's pinion, ½·I_C·θ̇_C² of the tool, ½·K_C·(θ_C − θ_gear)² of its spring."""
    p, S, M = plant.params, plant.S, plant.M
    gear_inertia = p.gear_inertia + p.tool_pinion_inertia / p.tool_ratio**2
    tool_inertia = p.tool_inertia_final if M[dyn.TOOL_STEPPED] else p.tool_inertia_initial
    return (
        0.5 * gear_inertia * S[dyn.SLIP] ** 2
        + 0.5 * tool_inertia * S[dyn.TOOL_SPEED] ** 2
        + 0.5 * p.tool_stiffness * S[dyn.TOOL_DEFLECTION] ** 2
    )


def _energy_made(clutch: str, continuity: str, shift: str, alignment: float, commands) -> float:
    """The most energy the gear and tool ever had beyond their start and the work put into them (by the
    drag, and by the sleeve through the cone and the chamfers: ∫(T_D + T_cone + T_index)·s dt), as a
    fraction of their energy at the start, over ``commands`` — (duration s, active, idle, tool) each held."""
    p = load_params(
        clutch=clutch, overrides={"excitation.step_continuity": continuity, "excitation.fitted": True}
    )
    plant = Plant(p, shift, alignment, trace=False)
    start = _mechanism_energy(plant)
    work, made, steps = 0.0, 0.0, 0
    for duration, active, idle, tool in commands:
        plant.command(active=active, idle=idle, excitation=tool)
        for _ in range(max(1, round(duration / p.step))):
            steps += 1
            slip_before = plant.S[dyn.SLIP]
            plant.advance_to(steps * p.step)
            S = plant.S
            torque = S[dyn.DRAG_TORQUE] + S[dyn.CONE_TORQUE] + S[dyn.INDEXING_TORQUE]
            work += p.step * torque * 0.5 * (slip_before + S[dyn.SLIP])
            made = max(made, _mechanism_energy(plant) - (start + work))
    return made / start


COMMANDS = st.lists(
    st.tuples(st.floats(1e-3, 0.03), st.booleans(), st.booleans(), st.booleans()), min_size=1, max_size=8
)


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    clutch=st.sampled_from(["wet", "dry"]),
    shift=st.sampled_from(["up", "down"]),
    alignment=st.floats(0.0, 1.0, exclude_max=True),
    commands=COMMANDS,
)
def test_the_shipped_tool_step_never_makes_energy_whatever_the_commands(clutch, shift, alignment, commands):
    """Any sequence of solenoid and tool commands: the gear and the tool never hold more energy in the hub's
    frame than they started with plus the work the drag and the sleeve (through cone and chamfers) put in —
    the shipped reading of eq. (13)'s step is passive (ΔI joins at rest relative to the hub)."""
    assert (
        load_params(clutch=clutch).tool_step_mode
        == load_params(clutch=clutch, overrides={"excitation.step_continuity": "momentum"}).tool_step_mode
    )
    # 1e-6: the work integral's trapezoid against the integrator's own update (≈ 3e-8 seen); a made
    # energy is of the order of the start's (the other readings: 0.8–6.6 times it)
    assert _energy_made(clutch, "momentum", shift, alignment, commands) <= 1e-6


@pytest.mark.parametrize("continuity", ["gear", "velocity"])
@pytest.mark.parametrize("clutch", ["wet", "dry"])
def test_the_other_readings_of_the_tool_step_make_energy(continuity, clutch):
    """ΔI joining turning with the gear, or θ̇_C kept through the step, adds ½·ΔI·s² in the hub's frame at the
    switch-in: both are named options, not the shipped reading (docs/physics.md)."""
    commands = [(0.01, False, False, False), (0.02, False, False, True)]  # the tool in while the gear slips
    assert _energy_made(clutch, continuity, "up", 0.25, commands) > 0.5


@pytest.mark.parametrize("continuity", ["velocity", "momentum", "gear"])
def test_a_chattering_excitation_command_is_refused_after_the_first_switch_in(continuity):
    """The plant's input takes one switch-in of the tool per engagement (the TCU latches it): switched in
    and out every other millisecond while it swings, the tool steps in once, every other switch-in is
    counted as refused, and the engagement completes with a bounded tool."""
    p = load_params(
        clutch="wet", overrides={"excitation.step_continuity": continuity, "excitation.fitted": True}
    )
    plant = Plant(p, "down", 0.75, trace=False)
    fastest, attempts = 0.0, 0
    for k in range(1, 300):
        in_zone = plant.sensors().sleeve_position_mm >= 5.9
        wanted = in_zone and k % 2 == 0 and not plant.engaged
        attempts += wanted
        plant.command(active=True, excitation=wanted)
        plant.advance_to(k * 1e-3)
        fastest = max(fastest, abs(plant.S[dyn.TOOL_SPEED]))
    assert attempts > 2 and plant.tool_switch_ins_refused == attempts - 1
    assert plant.engaged and fastest < 300.0  # rad/s: never far beyond the slip it met


def test_a_new_engagement_takes_the_tool_again():
    """Once the sleeve is back behind the cone the next engagement may switch the tool in once more."""
    p = load_params(clutch="wet", overrides={"excitation.fitted": True})
    plant = Plant(p, "up", 0.25, trace=False, later_alignments=(0.25,))
    t = 0.0

    def run(active, idle, until):
        nonlocal t
        switched_in = False
        while not until():  # latched from the trigger on, as the TCU does
            switched_in |= active and plant.sensors().sleeve_position_mm >= 5.7
            plant.command(active, idle, excitation=switched_in)
            assert plant.excitation == switched_in
            t += 1e-3
            plant.advance_to(t)
            assert t < 2.0
        return switched_in

    assert run(True, False, lambda: plant.engaged)
    assert not run(False, True, lambda: plant.sensors().sleeve_position_mm < 0.0)  # back through neutral
    assert run(True, False, lambda: plant.engaged)
    assert plant.tool_switch_ins_refused == 0 and len(plant.episodes()) == 2


def test_ring_always_blocks_while_slipping_with_the_papers_geometry():
    """T_C > T_B (eq. 4) for every force; the sleeve stays at X₀ until synchronised."""
    p = load_params(clutch="wet")
    margin = cone_friction_torque(1.0, p.cone_friction, p.cone_radius, p.cone_angle, 1) / blocking_torque(
        1.0, p.chamfer_radius, p.chamfer_friction, p.chamfer_angle
    )
    assert margin == pytest.approx(1.86, abs=0.01)
    for supply in (12, 18, 25):
        q = load_params(
            clutch="wet", overrides={"hydraulics.supply_bar": supply, "numerics.trace_interval_us": 5}
        )
        for shift in ("up", "down"):
            plant = _run(q, shift)
            ev = plant.events()
            tr = plant.trace()
            blocked = (tr["time_s"] > ev["cone_contact"] + 1e-4) & (tr["time_s"] < ev["synchronised"])
            assert blocked.sum() > 100
            assert tr["position_m"][blocked].max() < q.cone_contact + 0.1e-3
            assert ev["unblocked"] > ev["synchronised"]


def test_block_out_when_drag_exceeds_the_unblocking_torque():
    """SEED §1: block-out when drag exceeds the chamfer torque that would unblock the ring (eq. 5 fails).
    At 8 bar the wet up-shift's drag at synchronisation (≈ 9 N·m) exceeds T_B ≈ 6 N·m."""
    p = load_params(clutch="wet", overrides={"hydraulics.supply_bar": 8})
    plant = _run(p, "up", t_max=0.3)
    ev = plant.events()
    assert ev["synchronised"] is not None and ev["unblocked"] is None and not plant.engaged
    assert abs(plant.S[dyn.DRAG_TORQUE]) > blocking_torque(
        plant.S[dyn.RING_FORCE], p.chamfer_radius, p.chamfer_friction, p.chamfer_angle
    )


def test_ring_fails_to_block_when_cone_friction_is_too_low():
    """Negative control for eq. (4): μ_C = 0.05 < 0.065 ⇒ T_B > T_C, the sleeve passes before
    synchronisation."""
    p = load_params(clutch="wet", overrides={"cone.friction_dynamic": 0.05, "cone.friction_static": 0.06})
    plant = Plant(p, "up", 0.25)
    plant.command(active=True)
    plant.advance_to(0.05)
    ev = plant.events()
    assert ev["unblocked"] is not None and ev["synchronised"] is None


@pytest.mark.parametrize("clutch, final", [("wet", 0.02), ("dry", 0.06)])
def test_excitation_tool_natural_frequency(clutch, final):
    """Free vibration of eq. (12) with the final inertia: ω² = K_C(1/I_C + 1/I_FW) (semi-definite 2-DOF)."""
    p = load_params(
        clutch=clutch,
        overrides={
            "numerics.trace_interval_us": 5,
            "drag.gear_group_Nm": 0,
            "drag.shaft_group_Nm": 0,
            "drag.clutch_viscous_Nms_per_rad": 0,
            "excitation.fitted": True,
        },
    )
    plant = Plant(p, "up", 0.25)
    plant.S[dyn.TOOL_DEFLECTION] = 1e-3  # wind the spring, release
    plant.command(excitation=True)
    plant.advance_to(0.2)
    tr = plant.trace()
    q = tr["tool_deflection_rad"][1:]  # row 0 was recorded before the spring was wound
    q = q - q.mean()
    crossings = tr["time_s"][2:][np.diff(np.sign(q)) != 0]
    measured = (len(crossings) - 1) / (2 * (crossings[-1] - crossings[0]))
    expected = natural_frequency(p.tool_stiffness, final, p.gear_inertia)
    assert expected == pytest.approx({"wet": 57.8, "dry": 56.6}[clutch], abs=0.1)
    assert measured == pytest.approx(expected, rel=0.01)


def test_regenerated_slip_sign(wet, dry):
    """After unblocking, wet-clutch drag pulls the shaft back towards drum speed: + for up-, − for
    down-shifts;
    without the clutch pack the gear's own drag wins and both dry shifts regenerate − slip."""
    up = _run(wet, "up").events()["slip_at_hub_contact_rad_s"]
    down = _run(wet, "down").events()["slip_at_hub_contact_rad_s"]
    assert up > 2.0 and down < -2.0
    dry_up = _run(dry, "up").events()["slip_at_hub_contact_rad_s"]
    dry_down = _run(dry, "down").events()["slip_at_hub_contact_rad_s"]
    assert abs(dry_up) < 0.35 * abs(up)  # wet → dry: regenerated slip 'far less significant' (SEED §4.3)
    # dry: θ_H > δ/2 is the (minor) negative alignment in both shifts (SEED §4.3, T3: the override fires
    # there), so the gear-side drag outweighs the reflected shaft drag and both shifts regenerate − slip
    assert dry_up < 0 and dry_down < 0


def test_initial_conditions_follow_model_notes(wet):
    from dctsim.plant import initial_speeds

    hub, engine, gear = initial_speeds(wet, "up")
    assert hub == pytest.approx(3000 * math.pi / 30)
    assert gear - hub == pytest.approx(128.0, abs=0.1)
    assert wet.target_ratio * gear - engine == pytest.approx(0.0)
    hub, engine, gear = initial_speeds(wet, "down")
    assert gear - hub == pytest.approx(hub * (wet.downshift_ratio / wet.target_ratio - 1))
    assert gear < hub  # down-shift: the gear must be sped up


def test_plant_is_deterministic(wet):
    a = _run(wet, "up", 0.75)
    b = _run(wet, "up", 0.75)
    assert a.events() == b.events()
    assert np.array_equal(a.trace()["position_m"], b.trace()["position_m"])


def test_hub_indexing_can_push_the_sleeve_back(wet):
    """Detrimental flank with regenerated slip: the sleeve moves backwards during indexing (Hoshino/Lui)."""
    plant = _run(wet, "up", 0.25)
    tr = plant.trace()
    ev = plant.events()
    indexing = (tr["time_s"] > ev["hub_contact"]) & (tr["time_s"] < ev["interlocked"])
    assert tr["velocity_m_s"][indexing].min() < -0.05


@pytest.mark.parametrize("alignment", [0.1, 0.25, 0.4, 0.6])
def test_without_drag_an_engagement_and_its_mirror_image_take_the_same_time_to_the_bit(alignment):
    """The mechanism is symmetric under s → −s, ψ → −ψ: with no drag, an up-shift at θ_H/δ = F (s₀ = +128
    rad/s) and a down-shift whose drum gives s₀ = −128 rad/s at 1 − F engage at the same instant."""
    zero = {"drag.gear_group_Nm": 0, "drag.shaft_group_Nm": 0, "drag.clutch_viscous_Nms_per_rad": 0}
    up_p = load_params(clutch="wet", overrides=zero)
    mirror_ratio = up_p.target_ratio * (2 - up_p.upshift_ratio / up_p.target_ratio)  # s₀ down = −s₀ up
    down_p = load_params(clutch="wet", overrides={**zero, "speeds.downshift_engaged_ratio": mirror_ratio})

    def engaged_at(p, shift, a):
        plant = Plant(p, shift, a, trace=False)
        assert abs(plant.S[dyn.SLIP]) == pytest.approx(128.0, abs=1.0)
        plant.command(active=True)
        t = 0.0
        while not plant.engaged:
            t += 1e-3
            plant.advance_to(t)
            assert t < 0.3
        return plant.events()["engaged"]

    assert engaged_at(up_p, "up", alignment) == engaged_at(down_p, "down", 1.0 - alignment)


@pytest.mark.parametrize("clutch,shift,alignment", [("wet", "up", 0.25), ("dry", "down", 0.75)])
def test_the_clash_energy_is_the_relative_motion_the_interlock_stops(clutch, shift, alignment):
    """At the interlock the splines stop the gear against the hub at once: the plant reports ½·I·s² of the
    slip it zeroed (the dog clash), taken from the step before; the slip is 0 from then on."""
    p = load_params(clutch=clutch)
    plant = Plant(p, shift, alignment, trace=False)
    plant.command(active=True)
    steps, slip_before = 0, None
    while plant.M[dyn.LOCKED] == 0:
        slip_before = float(plant.S[dyn.SLIP])
        steps += 1
        plant.advance_to(steps * p.step)
        assert steps * p.step < 0.3
    assert slip_before is not None and abs(slip_before) > 0.1  # the indexing's own motion
    clash = plant.events()["clash_energy_J"]
    assert clash == pytest.approx(0.5 * p.gear_inertia * slip_before**2, rel=1e-12)
    assert plant.S[dyn.SLIP] == 0.0
