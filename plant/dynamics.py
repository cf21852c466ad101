"""The synchroniser's equations of motion and the integrator that steps them.

One fixed-step, semi-implicit scheme for the whole plant (model-notes §1.9.12):
- mechanics (sleeve, target gear, excitation tool) by symplectic Euler — energy-stable for the
  contact and hydraulic oscillations (≈ 0.7–1 kHz, ω·Δt ≈ 0.03 at Δt = 5 µs);
- cylinder pressures by the implicit trapezoidal rule (plant.hydraulics), because the orifices are stiff
  near Δp = 0;
- solenoid pressures exactly (first-order lag);
- the discontinuities — cone contact, stick/slip, unblocking, hub contact, interlock, end of travel —
  as modes, with event times interpolated inside the step.

One step is a sequence of compiled blocks: drag (eqs. 7–8), the sleeve's forces, the ring and cone (eqs. 1,
2, 4, 5) and hub chamfers (eq. 3) of :mod:`plant.contacts`, the mechanics, the tool (eqs. 12–13), the
hydraulics (eqs. 9–11), the events on the sleeve's path; state layout :mod:`plant.state`, SI units.
"""

import math

from dctsim.plant import state as st
from dctsim.plant.jit import block, jit
from dctsim.plant.physics.contacts import VELOCITY_WIDTH, hub_chamfer, ring_and_cone, sign
from dctsim.plant.physics.drag import drag_torque
from dctsim.plant.physics.excitation import tool_spring_torque, tool_step
from dctsim.plant.physics.hydraulics import cylinder_step, solenoid_pressure
from dctsim.plant.physics.sleeve import detent_force, end_stop_force
from dctsim.plant.schema import (
    OVERRIDE_IDEAL_CYLINDER,
    OVERRIDE_IDEAL_PUSH_BACK,
    OVERRIDE_SOLENOID,
    TOOL_FITTED,
    UNBLOCK_RING_ALONE,
    WET,
)
from dctsim.plant.trace_row import record

WITHDRAW_MARGIN = 0.2e-3  # m: the sleeve must retreat this far behind X₀ before the ring can block again


@jit
def _crossing(old, new, level, t, dt):
    """Time at which a linear path from ``old`` to ``new`` over [t, t+dt] meets ``level``."""
    if new == old:
        return t + dt
    return t + dt * (level - old) / (new - old)


@block
def _phase(locked, engaged_at, offset_set, position, hub_contact, ring):
    """The phase the trace and reports name (``PRESYNC`` … ``WITHDRAWING``) from the modes."""
    if locked == 1:
        return st.ENGAGED if not math.isnan(engaged_at) else st.FINAL_TRAVEL
    if not math.isnan(engaged_at):
        return st.WITHDRAWING  # out of the gear, on the way back to neutral
    if offset_set == 1 and position >= hub_contact:
        return st.INDEXING
    if ring == st.RING_BLOCKING:
        return st.SYNCHRONISING
    if ring == st.RING_UNBLOCKING:
        return st.UNBLOCKING
    if ring == st.RING_PASSED:
        return st.SECONDARY
    return st.PRESYNC


@block
def _drag(p, hub_speed, engine_speed, s):
    """Drag torque on the gear, N·m — eqs. (7)/(8): the gear at ω_H + s (rad/s), the open clutch's slip
    Δω_CL = γ₄ω_G − ω_e against the drum at ``engine_speed`` (rad/s)."""
    gear_speed = hub_speed + s
    clutch_slip = p.target_ratio * gear_speed - engine_speed
    return drag_torque(
        gear_speed,
        clutch_slip,
        p.target_ratio,
        p.drag_gear_group,
        p.drag_shaft_group,
        p.clutch_drag_coefficient,
        p.clutch_wet == WET,
        p.drag_sign_regularisation,
    )


@block
def _sleeve_forces(p, p_active, p_idle, active, idle, x, v):
    """(hydraulic, detent, end-stop) forces on the sleeve, N: two opposed cylinders at ``p_active`` and
    ``p_idle`` (Pa) on one rail (Fig. 4), the sleeve at ``x`` (m) moving at ``v`` (m/s)."""
    if p.ideal_force > 0.0:
        f_hyd = p.ideal_force * ((1.0 if active else 0.0) - (1.0 if idle else 0.0))
    else:
        f_hyd = p.piston_area * (p_active - p_idle)
    f_detent = detent_force(x, v, p.detent_peak, p.detent_width, p.detent_friction, VELOCITY_WIDTH)
    f_stop = end_stop_force(x, v, p.full_travel, p.stop_stiffness, p.stop_damping)
    return f_hyd, f_detent, f_stop


@block
def _integrate_mechanics(p, x, v, s, t, dt, sleeve_force, gear_torque, held, cone_slips, gear_angle, psi):
    """Sleeve and gear by symplectic Euler (velocities first, positions with the new velocities), ψ wrapped to
    [−δ/2, δ/2); the synchronisation when the slip crosses zero while the pressed cone slips.

    ``sleeve_force`` is the net axial force on the sleeve (N), ``gear_torque`` the net torque on the gear
    (N·m); ``held``: the gear turns with the hub (interlocked, or the stuck cone holds it); ``cone_slips``:
    the pressed cone slips (the ring blocking, or turning back under option A). Returns (x, v, s, the
    gear's angle, ψ after the step — m, m/s, rad/s, rad, rad — and the time the slip crossed zero in s, NaN
    if it did not)."""
    accel = sleeve_force / p.sleeve_mass
    inertia = p.gear_inertia
    if p.tool_fitted == TOOL_FITTED:
        inertia += p.tool_pinion_inertia / (p.tool_ratio * p.tool_ratio)
    slip_accel = 0.0 if held else gear_torque / inertia
    v_new = v + dt * accel
    x_new = x + dt * v_new
    s_new = s + dt * slip_accel
    if held:
        s_new = 0.0
    synchronised_at = math.nan
    if cone_slips and s != 0.0 and s * s_new <= 0.0:
        # slip crosses zero: synchronised, the cone sticks (eq. 1 line 3)
        synchronised_at = t + dt * s / (s - s_new)
        s_new = 0.0
    gear_angle += dt * s_new
    psi = psi + dt * s_new
    half = 0.5 * p.chamfer_pitch
    if psi >= half:
        psi -= p.chamfer_pitch
    elif psi < -half:
        psi += p.chamfer_pitch
    return x_new, v_new, s_new, gear_angle, psi, synchronised_at


@block
def _hydraulics(
    p,
    active,
    idle,
    ideal,
    ps_active,
    ps_idle,
    p_active,
    p_idle,
    void_active,
    void_idle,
    x_new,
    v_new,
    dt,
    decay_on,
    decay_off,
):
    """Solenoids, eq. (9), and the two cylinders, eqs. (10)–(11), over one step (pressures in Pa, vapour
    cavities in m³, the sleeve at ``x_new`` m moving at ``v_new`` m/s). ``ideal``: the paper's override
    idealisation is acting (§2.2). Returns the solenoid and cylinder pressures and the cavities after the
    step (active, idle)."""
    ps_active = solenoid_pressure(
        ps_active,
        active,
        p.supply_pressure,
        p.exhaust_pressure,
        0.0 if ideal else decay_on,
        0.0 if ideal else decay_off,
    )
    ps_idle = solenoid_pressure(
        ps_idle,
        idle,
        p.supply_pressure,
        p.exhaust_pressure,
        0.0 if ideal else decay_on,
        0.0 if ideal else decay_off,
    )
    if ideal and p.override_inputs == OVERRIDE_IDEAL_CYLINDER:
        # ideal cylinder pressures: no orifice, no volume, no cavity
        return ps_active, ps_idle, ps_active, ps_idle, 0.0, 0.0
    volume_active = p.dead_volume + p.piston_area * (p.full_travel + x_new)
    volume_idle = p.dead_volume + p.piston_area * (p.full_travel - x_new)
    p_active, void_active = cylinder_step(
        p_active, void_active, ps_active, p.piston_area * v_new, volume_active, p.orifice_active_area, dt, p
    )
    p_idle, void_idle = cylinder_step(
        p_idle, void_idle, ps_idle, -p.piston_area * v_new, volume_idle, p.orifice_idle_area, dt, p
    )
    return ps_active, ps_idle, p_active, p_idle, void_active, void_idle


@block
def _path_events(S, M, E, p, x, x_new, s_new, t, dt):
    """Modes and events on the sleeve's path from ``x`` to ``x_new`` (interpolated inside the step): cone
    contact, the ring passed (option A), withdrawal behind the cone (the episode ends), hub contact (ψ set),
    full travel."""
    if M[st.RING] == st.RING_FREE and x < p.cone_contact <= x_new:
        M[st.RING] = st.RING_BLOCKING
        S[st.BLOCKING_SIGN] = sign(s_new) if s_new != 0.0 else 1.0
        M[st.CONE_STUCK] = 1 if s_new == 0.0 else 0
        if math.isnan(E[st.EV_CONE_CONTACT]):
            E[st.EV_CONE_CONTACT] = _crossing(x, x_new, p.cone_contact, t, dt)
    elif (
        M[st.RING] == st.RING_UNBLOCKING
        and p.unblocking_option == UNBLOCK_RING_ALONE
        and x_new >= p.cone_contact + p.ring_chamfer_length
    ):
        M[st.RING] = st.RING_PASSED
        if math.isnan(E[st.EV_UNBLOCKED]):
            E[st.EV_UNBLOCKED] = _crossing(x, x_new, p.cone_contact + p.ring_chamfer_length, t, dt)
    elif M[st.RING] != st.RING_FREE and x_new < p.cone_contact - WITHDRAW_MARGIN:
        # sleeve withdrawn behind the cone (disengagement, or an engagement abandoned): the ring is free
        # again and the episode ends; its events move to the second set and the next engagement starts afresh
        M[st.RING] = st.RING_FREE
        M[st.CONE_STUCK] = 0
        M[st.OFFSET_SET] = 0
        M[st.LOCKED] = 0
        M[st.OVERRIDING] = 0
        for i in range(st.N_EVENTS):
            E[st.N_EVENTS + i] = E[i]
            E[i] = math.nan
        M[st.EPISODES] += 1
    if M[st.OFFSET_SET] == 0 and x < p.hub_contact <= x_new:
        M[st.OFFSET_SET] = 1
        if M[st.TAKE_ALIGNMENT] == 1:  # the given alignment; otherwise ψ as the slip has turned it
            S[st.OFFSET] = S[st.INITIAL_OFFSET]
        E[st.EV_HUB_CONTACT] = _crossing(x, x_new, p.hub_contact, t, dt)
        E[st.EV_SLIP_AT_HUB] = s_new
    if M[st.LOCKED] == 1 and math.isnan(E[st.EV_ENGAGED]) and x < p.full_travel <= x_new:
        E[st.EV_ENGAGED] = _crossing(x, x_new, p.full_travel, t, dt)


@block
def step(S, M, E, p, active, idle, excite, dt, decay_on, decay_off, cot_beta):
    """Advance the plant by one step ``dt`` (s) with the actuator command held.

    ``active``/``idle``: the solenoids energised (bool); ``excite``: the excitation tool's inertia switched in
    (bool); ``decay_on``/``decay_off`` = e^(−dt/τ), e^(−dt/τ_off) for the solenoids; ``cot_beta`` = cot β of
    the chamfer angle β. The blocks are pure
    functions of what they are given; this is where the state is read and written, block after block.
    """
    t = S[st.TIME]
    x = S[st.POSITION]
    v = S[st.VELOCITY]
    s = S[st.SLIP]
    t_drag = _drag(p, S[st.HUB_SPEED], S[st.ENGINE_SPEED], s)
    f_hyd, f_detent, f_stop = _sleeve_forces(p, S[st.P_ACTIVE], S[st.P_IDLE], active, idle, x, v)
    fitted = p.tool_fitted == TOOL_FITTED
    t_spring = tool_spring_torque(S[st.TOOL_DEFLECTION], p.tool_stiffness) if fitted else 0.0  # eq. (12)

    f_ring, t_cone, t_ring_on_gear, hold_slip, ring, stuck, angle_at_unblock, passed = ring_and_cone(
        p,
        M[st.RING],
        M[st.CONE_STUCK],
        S[st.GEAR_ANGLE],
        S[st.ANGLE_AT_UNBLOCK],
        S[st.LOAD_AT_UNBLOCK],
        S[st.BLOCKING_SIGN],
        x,
        v,
        s,
        t_drag,
        t_spring,
        cot_beta,
    )
    if ring == st.RING_UNBLOCKING and M[st.RING] == st.RING_BLOCKING:
        S[st.LOAD_AT_UNBLOCK] = f_ring  # the load the turning ring takes off the cone (option A)
    M[st.RING] = ring
    M[st.CONE_STUCK] = stuck
    S[st.ANGLE_AT_UNBLOCK] = angle_at_unblock
    if passed and math.isnan(E[st.EV_UNBLOCKED]):
        E[st.EV_UNBLOCKED] = t

    f_hub, t_index, locked, interlocked = hub_chamfer(
        p, M[st.LOCKED], M[st.OFFSET_SET], S[st.OFFSET], x, v, s, cot_beta
    )
    M[st.LOCKED] = locked
    if interlocked:
        M[st.OVERRIDING] = 0
        if math.isnan(E[st.EV_INTERLOCKED]):
            E[st.EV_INTERLOCKED] = t
            # the clash: the gear's relative motion the interlock stops at once, ½·I·s² (hub frame)
            inertia = p.gear_inertia
            if p.tool_fitted == TOOL_FITTED:
                inertia += p.tool_pinion_inertia / (p.tool_ratio * p.tool_ratio)
            E[st.EV_CLASH_ENERGY] = 0.5 * inertia * s * s

    option_a_unblocking = M[st.RING] == st.RING_UNBLOCKING and p.unblocking_option == UNBLOCK_RING_ALONE
    pressed_cone_slips = M[st.CONE_STUCK] == 0 and (M[st.RING] == st.RING_BLOCKING or option_a_unblocking)
    sleeve_force = f_hyd - f_detent - p.sleeve_damping * v - f_ring - f_hub - f_stop
    gear_torque = t_cone + t_index + t_drag + t_ring_on_gear + t_spring
    x_new, v_new, s_new, S[st.GEAR_ANGLE], S[st.OFFSET], synchronised_at = _integrate_mechanics(
        p,
        x,
        v,
        s,
        t,
        dt,
        sleeve_force,
        gear_torque,
        M[st.LOCKED] == 1 or hold_slip,
        pressed_cone_slips,
        S[st.GEAR_ANGLE],
        S[st.OFFSET],
    )
    if not math.isnan(synchronised_at):
        if math.isnan(E[st.EV_SYNCHRONISED]):
            E[st.EV_SYNCHRONISED] = synchronised_at
        M[st.CONE_STUCK] = 1
    if fitted:
        M[st.TOOL_STEPPED], S[st.TOOL_SPEED], S[st.TOOL_DEFLECTION] = tool_step(
            p, excite, M[st.TOOL_STEPPED], S[st.TOOL_SPEED], S[st.TOOL_DEFLECTION], t_spring, s_new, dt
        )

    # The idle solenoid energised before this engagement has interlocked can only be an override (a
    # disengagement starts interlocked): the paper's idealised inputs act from here until the splines
    # interlock, or the episode ends (hydraulics.override_inputs other than "solenoid").
    if (
        p.override_inputs != OVERRIDE_SOLENOID
        and idle
        and M[st.LOCKED] == 0
        and M[st.RING] != st.RING_FREE
        and math.isnan(E[st.EV_ENGAGED])
    ):
        M[st.OVERRIDING] = 1
    # ideal-push-back (Fig. 9): the swap to the idle side is ideal, the re-application of the active side has
    # eq. (9)'s lags again ("a delay as the pressures are released in the second cylinder")
    ideal = M[st.OVERRIDING] == 1 and (p.override_inputs != OVERRIDE_IDEAL_PUSH_BACK or idle)
    (
        S[st.PS_ACTIVE],
        S[st.PS_IDLE],
        S[st.P_ACTIVE],
        S[st.P_IDLE],
        S[st.VOID_ACTIVE],
        S[st.VOID_IDLE],
    ) = _hydraulics(
        p,
        active,
        idle,
        ideal,
        S[st.PS_ACTIVE],
        S[st.PS_IDLE],
        S[st.P_ACTIVE],
        S[st.P_IDLE],
        S[st.VOID_ACTIVE],
        S[st.VOID_IDLE],
        x_new,
        v_new,
        dt,
        decay_on,
        decay_off,
    )

    _path_events(S, M, E, p, x, x_new, s_new, t, dt)
    S[st.POSITION] = x_new
    S[st.VELOCITY] = v_new
    S[st.SLIP] = s_new
    S[st.TIME] = t + dt
    S[st.RING_FORCE] = f_ring
    S[st.HUB_FORCE] = f_hub
    S[st.CONE_TORQUE] = t_cone + t_ring_on_gear
    S[st.INDEXING_TORQUE] = t_index
    S[st.DRAG_TORQUE] = t_drag
    S[st.HYDRAULIC_FORCE] = f_hyd
    M[st.PHASE] = _phase(
        M[st.LOCKED], E[st.EV_ENGAGED], M[st.OFFSET_SET], S[st.POSITION], p.hub_contact, M[st.RING]
    )


@jit
def all_finite(S):
    """Every element of ``S`` is finite (no inf, no nan)."""
    for x in S:  # noqa: SIM110 (a loop numba compiles, not a generator)
        if not math.isfinite(x):
            return False
    return True


@jit
def advance(S, M, E, p, active, idle, excite, n_steps, dt, trace, row, trace_every):
    """Take ``n_steps`` steps of ``dt`` (s) with the command held; record every ``trace_every``-th step
    into ``trace`` from ``row`` on (if ``trace_every`` > 0). Returns the next free trace row."""
    decay_on = math.exp(-dt / p.solenoid_tau)
    decay_off = math.exp(-dt / p.solenoid_release_tau) if p.solenoid_release_tau > 0.0 else 0.0
    cot_beta = 1.0 / math.tan(p.chamfer_angle)  # β, the chamfer angle: once, not a libm call a step
    for _ in range(n_steps):
        step(S, M, E, p, active, idle, excite, dt, decay_on, decay_off, cot_beta)
        M[st.STEP_COUNT] += 1
        if trace_every > 0 and M[st.STEP_COUNT] % trace_every == 0 and row < trace.shape[0]:
            record(S, M, trace, row)
            row += 1
    return row
