"""The synchroniser's equations of motion and the integrator that steps them.

One fixed-step, semi-implicit scheme for the whole plant (model-notes §1.9.12):
- mechanics (sleeve, target gear, excitation tool) by symplectic Euler — energy-stable for the
  contact and hydraulic oscillations (≈ 0.7–1 kHz, ω·Δt ≈ 0.03 at Δt = 5 µs);
- cylinder pressures by the implicit trapezoidal rule (plant.hydraulics), because the orifices are stiff
  near Δp = 0;
- solenoid pressures exactly (first-order lag);
- the discontinuities — cone contact, stick/slip, unblocking, hub contact, interlock, end of travel —
  as modes, with event times interpolated inside the step.

One step is a sequence of blocks, each a compiled function of its own: drag (eqs. 7–8), the forces on the
sleeve, the ring and cone (eqs. 1, 2, 4, 5) and the hub chamfers (eq. 3) — both in :mod:`plant.contacts` —,
the mechanics' integration, the excitation tool (eqs. 12–13), the hydraulics (eqs. 9–11) and the events on
the sleeve's path. The state layout is :mod:`plant.state`; units are SI throughout.
"""

import math

from dctsim.plant.contacts import VELOCITY_WIDTH, hub_chamfer, ring_and_cone, sign
from dctsim.plant.drag import drag_torque
from dctsim.plant.excitation import tool_inertia, tool_spring_torque
from dctsim.plant.hydraulics import cylinder_pressure_step, solenoid_pressure
from dctsim.plant.jit import jit
from dctsim.plant.schema import (
    OVERRIDE_IDEAL_CYLINDER,
    OVERRIDE_SOLENOID,
    STEP_MOMENTUM,
    TOOL_FITTED,
    UNBLOCK_RING_ALONE,
    WET,
)
from dctsim.plant.sleeve import detent_force, end_stop_force
from dctsim.plant.state import (
    BLOCKING_SIGN,
    CONE_STUCK,
    CONE_TORQUE,
    DRAG_TORQUE,
    ENGAGED,
    ENGINE_SPEED,
    EPISODES,
    EV_CONE_CONTACT,
    EV_ENGAGED,
    EV_HUB_CONTACT,
    EV_SLIP_AT_HUB,
    EV_SYNCHRONISED,
    EV_UNBLOCKED,
    FINAL_TRAVEL,
    GEAR_ANGLE,
    HUB_FORCE,
    HUB_SPEED,
    HYDRAULIC_FORCE,
    INDEXING,
    INDEXING_TORQUE,
    INITIAL_OFFSET,
    LOCKED,
    N_EVENTS,
    OFFSET,
    OFFSET_SET,
    OVERRIDING,
    P_ACTIVE,
    P_IDLE,
    PHASE,
    POSITION,
    PRESYNC,
    PS_ACTIVE,
    PS_IDLE,
    RING,
    RING_BLOCKING,
    RING_FORCE,
    RING_FREE,
    RING_PASSED,
    RING_UNBLOCKING,
    SECONDARY,
    SLIP,
    STEP_COUNT,
    SYNCHRONISING,
    TAKE_ALIGNMENT,
    TIME,
    TOOL_DEFLECTION,
    TOOL_SPEED,
    TOOL_STEPPED,
    UNBLOCKING,
    VELOCITY,
    WITHDRAWING,
)

WITHDRAW_MARGIN = 0.2e-3  # m: the sleeve must retreat this far behind X₀ before the ring can block again


@jit
def _crossing(old, new, level, t, dt):
    """Time at which a linear path from ``old`` to ``new`` over [t, t+dt] meets ``level``."""
    if new == old:
        return t + dt
    return t + dt * (level - old) / (new - old)


@jit
def _phase(S, M, E, p):
    if M[LOCKED] == 1:
        return ENGAGED if not math.isnan(E[EV_ENGAGED]) else FINAL_TRAVEL
    if not math.isnan(E[EV_ENGAGED]):
        return WITHDRAWING  # out of the gear, on the way back to neutral
    if M[OFFSET_SET] == 1 and S[POSITION] >= p.hub_contact:
        return INDEXING
    ring = M[RING]
    if ring == RING_BLOCKING:
        return SYNCHRONISING
    if ring == RING_UNBLOCKING:
        return UNBLOCKING
    if ring == RING_PASSED:
        return SECONDARY
    return PRESYNC


@jit
def _drag(S, p, s):
    """Drag torque on the gear, N·m — eqs. (7)/(8): the gear at ω_H + s, open clutch slip Δω_CL = γ₄ω_G −
    ω_e."""
    gear_speed = S[HUB_SPEED] + s
    clutch_slip = p.target_ratio * gear_speed - S[ENGINE_SPEED]
    return drag_torque(
        gear_speed,
        clutch_slip,
        p.target_ratio,
        p.drag_gear_group,
        p.drag_shaft_group,
        p.drag_clutch_viscous,
        p.clutch_wet == WET,
        p.drag_sign_regularisation,
    )


@jit
def _sleeve_forces(S, p, active, idle, x, v):
    """(hydraulic, detent, end-stop) forces on the sleeve, N: two opposed cylinders on one rail (Fig. 4)."""
    if p.ideal_force > 0.0:
        f_hyd = p.ideal_force * ((1.0 if active else 0.0) - (1.0 if idle else 0.0))
    else:
        f_hyd = p.piston_area * (S[P_ACTIVE] - S[P_IDLE])
    f_detent = detent_force(x, v, p.detent_peak, p.detent_width, p.detent_friction, VELOCITY_WIDTH)
    f_stop = end_stop_force(x, v, p.full_travel, p.stop_stiffness, p.stop_damping)
    return f_hyd, f_detent, f_stop


@jit
def _integrate_mechanics(S, M, E, p, x, v, s, t, dt, sleeve_force, gear_torque, hold_slip, fitted):
    """Sleeve and gear by symplectic Euler (velocities first, positions with the new velocities); the
    synchronisation event when the slip crosses zero; ψ wrapped to [−δ/2, δ/2).

    ``sleeve_force`` is the net axial force on the sleeve (N), ``gear_torque`` the net torque on the gear
    (N·m). Returns (x, v, s) after the step (m, m/s, rad/s)."""
    accel = sleeve_force / p.sleeve_mass
    inertia = p.gear_inertia
    if fitted:
        inertia += p.tool_pinion_inertia / (p.tool_ratio * p.tool_ratio)
    if M[LOCKED] == 1 or hold_slip:
        slip_accel = 0.0
    else:
        slip_accel = gear_torque / inertia
    v_new = v + dt * accel
    x_new = x + dt * v_new
    s_new = s + dt * slip_accel
    if M[LOCKED] == 1 or hold_slip:
        s_new = 0.0
    if M[RING] == RING_BLOCKING and M[CONE_STUCK] == 0 and s != 0.0 and s * s_new <= 0.0:
        # slip crosses zero: synchronised, the cone sticks (eq. 1 line 3)
        if math.isnan(E[EV_SYNCHRONISED]):
            E[EV_SYNCHRONISED] = t + dt * s / (s - s_new)
        s_new = 0.0
        M[CONE_STUCK] = 1
    S[GEAR_ANGLE] += dt * s_new
    psi = S[OFFSET] + dt * s_new
    half = 0.5 * p.chamfer_pitch
    if psi >= half:
        psi -= p.chamfer_pitch
    elif psi < -half:
        psi += p.chamfer_pitch
    S[OFFSET] = psi
    return x_new, v_new, s_new


@jit
def _tool(S, M, p, excite, t_spring, s_new, dt):
    """Excitation tool, eqs. (12)–(13): the inertia step as commanded, then the tool's own motion."""
    stepped = 1 if excite else 0
    if stepped == 1 and M[TOOL_STEPPED] == 0 and p.tool_step_momentum == STEP_MOMENTUM:
        # eq. (13) step, momentum variant: ΔI joins from rest relative to the hub, I_C0·θ̇ = I_C·θ̇⁺
        S[TOOL_SPEED] *= p.tool_inertia_initial / p.tool_inertia_final
    M[TOOL_STEPPED] = stepped
    i_tool = tool_inertia(stepped == 1, p.tool_inertia_initial, p.tool_inertia_final)
    # eq. (13) step, velocity variant (default): θ̇_C continuous (no impulse), model-notes §1.8
    S[TOOL_SPEED] += dt * (-t_spring / i_tool)
    S[TOOL_DEFLECTION] += dt * (S[TOOL_SPEED] - s_new)


@jit
def _hydraulics(S, M, E, p, active, idle, x_new, v_new, dt, decay_on, decay_off):
    """Solenoids, eq. (9), and the two cylinders, eqs. (10)–(11), over one step.

    The idle solenoid energised before this engagement has interlocked can only be an override (a
    disengagement starts interlocked). The paper simulated the override "using ideal input pressures"
    (§2.2); ``hydraulics.override_inputs`` other than ``solenoid`` reproduces that from here until the
    splines interlock (or the episode ends)."""
    if (
        p.override_inputs != OVERRIDE_SOLENOID
        and idle
        and M[LOCKED] == 0
        and M[RING] != RING_FREE
        and math.isnan(E[EV_ENGAGED])
    ):
        M[OVERRIDING] = 1
    ideal = M[OVERRIDING] == 1
    S[PS_ACTIVE] = solenoid_pressure(
        S[PS_ACTIVE],
        active,
        p.supply_pressure,
        p.exhaust_pressure,
        0.0 if ideal else decay_on,
        0.0 if ideal else decay_off,
    )
    S[PS_IDLE] = solenoid_pressure(
        S[PS_IDLE],
        idle,
        p.supply_pressure,
        p.exhaust_pressure,
        0.0 if ideal else decay_on,
        0.0 if ideal else decay_off,
    )
    if ideal and p.override_inputs == OVERRIDE_IDEAL_CYLINDER:
        S[P_ACTIVE] = S[PS_ACTIVE]  # ideal cylinder pressures: the orifices and volumes take no time
        S[P_IDLE] = S[PS_IDLE]
    else:
        volume_active = p.dead_volume + p.piston_area * (p.full_travel + x_new)
        volume_idle = p.dead_volume + p.piston_area * (p.full_travel - x_new)
        S[P_ACTIVE] = cylinder_pressure_step(
            S[P_ACTIVE], S[PS_ACTIVE], p.piston_area * v_new, volume_active, p.orifice_active_area, dt, p
        )
        S[P_IDLE] = cylinder_pressure_step(
            S[P_IDLE], S[PS_IDLE], -p.piston_area * v_new, volume_idle, p.orifice_idle_area, dt, p
        )


@jit
def _path_events(S, M, E, p, x, x_new, s_new, t, dt):
    """Modes and events on the sleeve's path from ``x`` to ``x_new`` (interpolated inside the step): cone
    contact, the ring passed (option A), withdrawal behind the cone (the episode ends), hub contact (ψ set),
    full travel."""
    if M[RING] == RING_FREE and x < p.cone_contact <= x_new:
        M[RING] = RING_BLOCKING
        S[BLOCKING_SIGN] = sign(s_new) if s_new != 0.0 else 1.0
        M[CONE_STUCK] = 1 if s_new == 0.0 else 0
        if math.isnan(E[EV_CONE_CONTACT]):
            E[EV_CONE_CONTACT] = _crossing(x, x_new, p.cone_contact, t, dt)
    elif (
        M[RING] == RING_UNBLOCKING
        and p.unblocking_option == UNBLOCK_RING_ALONE
        and x_new >= p.cone_contact + p.ring_chamfer_length
    ):
        M[RING] = RING_PASSED
        if math.isnan(E[EV_UNBLOCKED]):
            E[EV_UNBLOCKED] = _crossing(x, x_new, p.cone_contact + p.ring_chamfer_length, t, dt)
    elif M[RING] != RING_FREE and x_new < p.cone_contact - WITHDRAW_MARGIN:
        # sleeve withdrawn behind the cone (disengagement, or an engagement abandoned): the ring is free
        # again and the episode ends; its events move to the second set and the next engagement starts afresh
        M[RING] = RING_FREE
        M[CONE_STUCK] = 0
        M[OFFSET_SET] = 0
        M[LOCKED] = 0
        M[OVERRIDING] = 0
        for i in range(N_EVENTS):
            E[N_EVENTS + i] = E[i]
            E[i] = math.nan
        M[EPISODES] += 1
    if M[OFFSET_SET] == 0 and x < p.hub_contact <= x_new:
        M[OFFSET_SET] = 1
        if M[TAKE_ALIGNMENT] == 1:  # the given alignment; otherwise ψ as the slip has turned it
            S[OFFSET] = S[INITIAL_OFFSET]
        E[EV_HUB_CONTACT] = _crossing(x, x_new, p.hub_contact, t, dt)
        E[EV_SLIP_AT_HUB] = s_new
    if M[LOCKED] == 1 and math.isnan(E[EV_ENGAGED]) and x < p.full_travel <= x_new:
        E[EV_ENGAGED] = _crossing(x, x_new, p.full_travel, t, dt)


@jit
def step(S, M, E, p, active, idle, excite, dt, decay_on, decay_off):
    """Advance the plant by one step ``dt`` (s) with the actuator command held.

    ``active``/``idle``: the solenoids energised (bool); ``excite``: the excitation tool's inertia switched in
    (bool); ``decay_on``/``decay_off`` = e^(−dt/τ), e^(−dt/τ_off) for the solenoids.
    """
    t = S[TIME]
    x = S[POSITION]
    v = S[VELOCITY]
    s = S[SLIP]
    cot_beta = 1.0 / math.tan(p.chamfer_angle)
    t_drag = _drag(S, p, s)
    f_hyd, f_detent, f_stop = _sleeve_forces(S, p, active, idle, x, v)
    fitted = p.tool_fitted == TOOL_FITTED
    t_spring = tool_spring_torque(S[TOOL_DEFLECTION], p.tool_stiffness) if fitted else 0.0  # eq. (12)
    f_ring, t_cone, t_ring_on_gear, hold_slip = ring_and_cone(
        S, M, E, p, x, v, s, t, t_drag, t_spring, cot_beta
    )
    f_hub, t_index = hub_chamfer(S, M, E, p, x, v, s, t, cot_beta)
    sleeve_force = f_hyd - f_detent - p.sleeve_damping * v - f_ring - f_hub - f_stop
    gear_torque = t_cone + t_index + t_drag + t_ring_on_gear + t_spring
    x_new, v_new, s_new = _integrate_mechanics(
        S, M, E, p, x, v, s, t, dt, sleeve_force, gear_torque, hold_slip, fitted
    )
    if fitted:
        _tool(S, M, p, excite, t_spring, s_new, dt)
    _hydraulics(S, M, E, p, active, idle, x_new, v_new, dt, decay_on, decay_off)
    _path_events(S, M, E, p, x, x_new, s_new, t, dt)
    S[POSITION] = x_new
    S[VELOCITY] = v_new
    S[SLIP] = s_new
    S[TIME] = t + dt
    S[RING_FORCE] = f_ring
    S[HUB_FORCE] = f_hub
    S[CONE_TORQUE] = t_cone + t_ring_on_gear
    S[INDEXING_TORQUE] = t_index
    S[DRAG_TORQUE] = t_drag
    S[HYDRAULIC_FORCE] = f_hyd
    M[PHASE] = _phase(S, M, E, p)


@jit
def record(S, M, trace, row):
    """Write the trace row ``row`` (the columns of :data:`plant.state.TRACE_COLUMNS`) from the state."""
    trace[row, 0] = S[TIME]
    trace[row, 1] = S[POSITION]
    trace[row, 2] = S[VELOCITY]
    trace[row, 3] = S[P_ACTIVE]
    trace[row, 4] = S[P_IDLE]
    trace[row, 5] = S[PS_ACTIVE]
    trace[row, 6] = S[PS_IDLE]
    trace[row, 7] = S[SLIP]
    trace[row, 8] = S[OFFSET]
    trace[row, 9] = S[RING_FORCE]
    trace[row, 10] = S[HUB_FORCE]
    trace[row, 11] = S[CONE_TORQUE]
    trace[row, 12] = S[INDEXING_TORQUE]
    trace[row, 13] = S[DRAG_TORQUE]
    trace[row, 14] = M[PHASE]
    trace[row, 15] = S[TOOL_DEFLECTION]
    trace[row, 16] = S[HYDRAULIC_FORCE]


@jit
def advance(S, M, E, p, active, idle, excite, n_steps, dt, trace, row, trace_every):
    """Take ``n_steps`` steps of ``dt`` (s) with the command held; record every ``trace_every``-th step
    into ``trace`` from ``row`` on (if ``trace_every`` > 0). Returns the next free trace row."""
    decay_on = math.exp(-dt / p.solenoid_tau)
    decay_off = math.exp(-dt / p.solenoid_release_tau) if p.solenoid_release_tau > 0.0 else 0.0
    for _ in range(n_steps):
        step(S, M, E, p, active, idle, excite, dt, decay_on, decay_off)
        M[STEP_COUNT] += 1
        if trace_every > 0 and M[STEP_COUNT] % trace_every == 0 and row < trace.shape[0]:
            record(S, M, trace, row)
            row += 1
    return row
