"""The synchroniser's equations of motion and the integrator that steps them.

One fixed-step, semi-implicit scheme for the whole plant (model-notes §1.9.12):
- mechanics (sleeve, target gear, excitation tool) by symplectic Euler — energy-stable for the
  contact and hydraulic oscillations (≈ 0.7–1 kHz, ω·Δt ≈ 0.03 at Δt = 5 µs);
- cylinder pressures by the implicit trapezoidal rule (plant.hydraulics), because the orifices are stiff
  near Δp = 0;
- solenoid pressures exactly (first-order lag);
- the discontinuities — cone contact, stick/slip, unblocking, hub contact, interlock, end of travel —
  as modes, with event times interpolated inside the step.

State (S), modes (M) and phase event times (E) are flat arrays indexed by the constants below, so the
step compiles to plain machine code. Units: SI throughout (m, m/s, Pa, rad, rad/s, N, N·m, s).
Speeds and angles of the gear are *relative to the hub*, which turns at constant ω_H (SEED §2).
"""

import math

import numpy as np

from plant._jit import jit
from plant.chamfer import blocking_torque, chamfer_factor, hub_chamfer_surface, indexing_torque
from plant.cone import cone_friction_torque, film_thickness, viscous_cone_torque
from plant.drag import drag_torque
from plant.excitation import tool_inertia, tool_spring_torque
from plant.hydraulics import cylinder_pressure_step, solenoid_pressure
from plant.sleeve import contact_force, detent_force, end_stop_force

# --- state vector S --------------------------------------------------------------------------------
TIME = 0  # s
POSITION = 1  # sleeve travel x, m, + towards the target gear
VELOCITY = 2  # m/s
P_ACTIVE = 3  # cylinder 1 (pushes +x), Pa gauge
P_IDLE = 4  # cylinder 2 (pushes −x), Pa gauge
PS_ACTIVE = 5  # solenoid 1 output, Pa
PS_IDLE = 6  # solenoid 2 output, Pa
SLIP = 7  # cone slip s = ω_G − ω_H, rad/s
GEAR_ANGLE = 8  # ∫s dt, rad (unwrapped)
OFFSET = 9  # ψ: gear tooth tip − sleeve tooth tip, rad, wrapped to [−δ/2, δ/2)
TOOL_DEFLECTION = 10  # θ_C − θ_gear, rad
TOOL_SPEED = 11  # θ̇_C relative to the hub, rad/s
RING_FORCE = 12  # axial ring chamfer contact force, N (diagnostic)
HUB_FORCE = 13  # axial hub chamfer contact force, N (diagnostic)
CONE_TORQUE = 14  # on the gear, N·m (diagnostic)
INDEXING_TORQUE = 15  # on the gear, N·m (diagnostic)
DRAG_TORQUE = 16  # on the gear, N·m (diagnostic)
ANGLE_AT_UNBLOCK = 17  # gear angle when the ring began to turn back, rad
BLOCKING_SIGN = 18  # side the ring blocked on, sgn(s) at cone contact
INITIAL_OFFSET = 19  # ψ₀ = θ_H − δ/2, taken when the sleeve first reaches X_C (model-notes §1.9.6)
HUB_SPEED = 20  # ω_H, rad/s
ENGINE_SPEED = 21  # ω_e, clutch drum, rad/s
HYDRAULIC_FORCE = 22  # N (diagnostic)
N_STATE = 23

# --- modes M ---------------------------------------------------------------------------------------
RING = 0  # RING_FREE / RING_BLOCKING / RING_UNBLOCKING / RING_PASSED
CONE_STUCK = 1  # 1 while the pressed cone sticks (eq. 1, lines 3–4)
OFFSET_SET = 2  # 1 once ψ has been initialised at X_C
LOCKED = 3  # 1 once the splines interlock: gear turns with the hub
PHASE = 4
STEP_COUNT = 5
EPISODES = 6  # engagement episodes ended so far (sleeve withdrawn behind the cone, model-notes §1.9.4)
TAKE_ALIGNMENT = 7  # 1: set ψ from INITIAL_OFFSET at the next X_C crossing; 0: keep the physical ψ
TOOL_STEPPED = 8  # 1 while the tool's inertia step ΔI is switched in (eq. 13)
OVERRIDING = 9  # 1 from the idle solenoid's first command in an unfinished engagement until interlock
# (or until the episode ends, the sleeve back behind the cone: it cannot tell a retreat from an abort)
N_MODES = 10

RING_FREE, RING_BLOCKING, RING_UNBLOCKING, RING_PASSED = 0, 1, 2, 3

# phases, as the trace and reports name them
PRESYNC, SYNCHRONISING, UNBLOCKING, SECONDARY, INDEXING, FINAL_TRAVEL, ENGAGED, WITHDRAWING = range(8)
PHASE_NAMES = ("presync", "synchronising", "unblocking", "secondary", "indexing", "final_travel", "engaged",
               "withdrawing")

# --- events E (first occurrence, s; NaN until it happens) -----------------------------------------
EV_CONE_CONTACT = 0
EV_SYNCHRONISED = 1
EV_UNBLOCKED = 2
EV_HUB_CONTACT = 3
EV_INTERLOCKED = 4
EV_ENGAGED = 5
EV_SLIP_AT_HUB = 6  # value, rad/s: the regenerated slip when the sleeve reaches X_C
N_EVENTS = 7
# E holds two sets: [0, N_EVENTS) the current episode, [N_EVENTS, 2·N_EVENTS) the last one that ended

# --- trace columns ---------------------------------------------------------------------------------
TRACE_COLUMNS = ("time_s", "position_m", "velocity_m_s", "p_active_pa", "p_idle_pa", "ps_active_pa",
                 "ps_idle_pa", "slip_rad_s", "offset_rad", "ring_force_n", "hub_force_n", "cone_torque_nm",
                 "indexing_torque_nm", "drag_torque_nm", "phase", "tool_deflection_rad", "hydraulic_force_n")
N_TRACE = len(TRACE_COLUMNS)

VELOCITY_WIDTH = 1e-3  # m/s: sliding-friction sign smoothing for detent and chamfers
WITHDRAW_MARGIN = 0.2e-3  # m: the sleeve must retreat this far behind X₀ before the ring can block again


@jit
def _sign(value):
    return 1.0 if value > 0.0 else (-1.0 if value < 0.0 else 0.0)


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
def step(S, M, E, p, active, idle, excite, dt, decay_on, decay_off):
    """Advance the plant by one step ``dt`` (s) with the actuator command held.

    ``active``/``idle``: solenoid commands (0/1); ``excite``: excitation tool inertia switched in;
    ``decay_on``/``decay_off`` = e^(−dt/τ), e^(−dt/τ_off) for the solenoids.
    """
    t = S[TIME]
    x = S[POSITION]
    v = S[VELOCITY]
    s = S[SLIP]
    cot_beta = 1.0 / math.tan(p.chamfer_angle)

    # ---- drag, eqs. (7)/(8): gear at ω_H + s, open clutch slip Δω_CL = γ₄ω_G − ω_e
    gear_speed = S[HUB_SPEED] + s
    clutch_slip = p.target_ratio * gear_speed - S[ENGINE_SPEED]
    t_drag = drag_torque(gear_speed, clutch_slip, p.target_ratio, p.drag_gear_group, p.drag_shaft_group,
                         p.drag_clutch_viscous, p.clutch_wet > 0.5, p.drag_sign_regularisation)

    # ---- actuator force on the sleeve: two opposed cylinders on one rail (Fig. 4)
    if p.ideal_force > 0.0:
        f_hyd = p.ideal_force * (active - idle)
    else:
        f_hyd = p.piston_area * (S[P_ACTIVE] - S[P_IDLE])
    f_detent = detent_force(x, v, p.detent_peak, p.detent_width, p.detent_friction, VELOCITY_WIDTH)
    f_stop = end_stop_force(x, v, p.full_travel, p.stop_stiffness, p.stop_damping)

    # ---- excitation tool spring on the gear, eq. (12)
    fitted = p.tool_fitted > 0.5
    t_spring = tool_spring_torque(S[TOOL_DEFLECTION], p.tool_stiffness) if fitted else 0.0

    # ---- ring and cone, eqs. (1), (2), (4), (5)
    ring = M[RING]
    f_ring = 0.0
    t_cone = 0.0
    t_ring_on_gear = 0.0
    hold_slip = False
    if ring == RING_FREE:
        h = film_thickness(x, p.cone_contact, p.film_min, p.cone_angle)
        t_cone = -viscous_cone_torque(s, h, p.oil_viscosity, p.cone_radius, p.cone_band_semi_width, p.cone_count)
    elif ring == RING_BLOCKING:
        f_ring = contact_force(x - p.cone_contact, v, p.contact_stiffness, p.contact_damping)
        t_block = blocking_torque(f_ring, p.chamfer_radius, p.chamfer_friction, p.chamfer_angle)
        if M[CONE_STUCK] == 0:
            t_capacity = cone_friction_torque(f_ring, p.cone_friction, p.cone_radius, p.cone_angle, p.cone_count)
            t_cone = -_sign(s) * t_capacity  # eq. (1) line 2: dynamic friction against the slip
            if f_ring > 0.0 and t_block > t_capacity:
                # eq. (4) violated: the ring cannot hold the sleeve while slipping (clash / block-through)
                M[RING] = RING_UNBLOCKING
                S[ANGLE_AT_UNBLOCK] = S[GEAR_ANGLE]
        else:
            # eq. (1) line 3: stuck, the cone carries whatever keeps s = 0 ...
            t_other = t_drag + t_spring
            t_static = cone_friction_torque(f_ring, p.cone_friction_static, p.cone_radius, p.cone_angle,
                                            p.cone_count)
            if abs(t_other) > t_static:
                M[CONE_STUCK] = 0  # ... up to the static limit (line 4): stick–slip, slipping again
                t_cone = -_sign(t_other) * cone_friction_torque(f_ring, p.cone_friction, p.cone_radius,
                                                                p.cone_angle, p.cone_count)
            else:
                t_cone = -t_other
                hold_slip = True
                if t_block > abs(t_other):
                    # eq. (5): the chamfer torque now exceeds what the stuck cone carries: the ring turns back
                    M[RING] = RING_UNBLOCKING
                    S[ANGLE_AT_UNBLOCK] = S[GEAR_ANGLE]
    elif ring == RING_UNBLOCKING:
        if p.unblocking_option < 0.5:
            # option A (model-notes §1.9.4): only the (light) ring turns back; the cone is unloaded
            t_cone = -viscous_cone_torque(s, p.film_min, p.oil_viscosity, p.cone_radius, p.cone_band_semi_width,
                                          p.cone_count)
        else:
            # option B: ring and gear turn back together through the stuck cone
            turned = S[BLOCKING_SIGN] * (S[ANGLE_AT_UNBLOCK] - S[GEAR_ANGLE])
            if turned < 0.0:
                turned = 0.0
            surface = p.cone_contact + p.chamfer_radius * turned * cot_beta
            surface_rate = p.chamfer_radius * cot_beta * (-S[BLOCKING_SIGN] * s)
            f_ring = contact_force(x - surface, v - surface_rate, p.contact_stiffness, p.contact_damping)
            t_push = f_ring * p.chamfer_radius * chamfer_factor(math.tanh(v / VELOCITY_WIDTH), p.chamfer_friction,
                                                                p.chamfer_angle)
            t_static = cone_friction_torque(f_ring, p.cone_friction_static, p.cone_radius, p.cone_angle,
                                            p.cone_count)
            if t_push > t_static:  # the cone would slip: it passes on only its dynamic torque
                t_push = cone_friction_torque(f_ring, p.cone_friction, p.cone_radius, p.cone_angle, p.cone_count)
            t_ring_on_gear = -S[BLOCKING_SIGN] * t_push
            if turned >= p.ring_rotation:
                M[RING] = RING_PASSED
                if math.isnan(E[EV_UNBLOCKED]):
                    E[EV_UNBLOCKED] = t
    else:  # RING_PASSED: sleeve teeth between the ring teeth, cone unloaded (eq. 6 rarely holds)
        t_cone = -viscous_cone_torque(s, p.film_min, p.oil_viscosity, p.cone_radius, p.cone_band_semi_width,
                                      p.cone_count)

    # ---- hub (gear dog) chamfers, eq. (3), penalty contact (model-notes §1.9.5)
    f_hub = 0.0
    t_index = 0.0
    if M[LOCKED] == 0 and M[OFFSET_SET] == 1:
        psi = S[OFFSET]
        a = abs(psi)
        if a < p.hub_half_width:
            surface = hub_chamfer_surface(psi, p.hub_contact, p.chamfer_radius, p.chamfer_angle, p.tip_half_angle)
            on_flank = a > p.tip_half_angle
            surface_rate = p.chamfer_radius * cot_beta * _sign(psi) * s if on_flank else 0.0
            f_hub = contact_force(x - surface, v - surface_rate, p.contact_stiffness, p.contact_damping)
            if on_flank and f_hub > 0.0:
                # λ = sgn ψ; the tip land carries load with no circumferential torque (model-notes §1.9.5)
                t_index = indexing_torque(_sign(psi), f_hub, p.chamfer_radius, p.chamfer_friction,
                                          p.chamfer_angle, math.tanh(v / VELOCITY_WIDTH))
        elif x >= p.hub_contact + p.hub_chamfer_length:
            M[LOCKED] = 1  # teeth past the chamfers, between the gear's straight flanks: interlocked
            M[OVERRIDING] = 0
            if math.isnan(E[EV_INTERLOCKED]):
                E[EV_INTERLOCKED] = t
    elif M[LOCKED] == 1 and x < p.hub_contact:
        M[LOCKED] = 0  # sleeve withdrawn from the gear (disengagement)

    # ---- accelerations
    accel = (f_hyd - f_detent - p.sleeve_damping * v - f_ring - f_hub - f_stop) / p.sleeve_mass
    inertia = p.gear_inertia
    if fitted:
        inertia += p.tool_pinion_inertia / (p.tool_ratio * p.tool_ratio)
    if M[LOCKED] == 1 or hold_slip:
        slip_accel = 0.0
    else:
        slip_accel = (t_cone + t_index + t_drag + t_ring_on_gear + t_spring) / inertia

    # ---- symplectic Euler: velocities first, then positions with the new velocities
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
    if fitted:
        stepped = 1 if excite > 0.5 else 0
        if stepped == 1 and M[TOOL_STEPPED] == 0 and p.tool_step_momentum > 0.5:
            # eq. (13) step, momentum variant: ΔI joins from rest relative to the hub, I_C0·θ̇ = I_C·θ̇⁺
            S[TOOL_SPEED] *= p.tool_inertia_initial / p.tool_inertia_final
        M[TOOL_STEPPED] = stepped
        i_tool = tool_inertia(stepped == 1, p.tool_inertia_initial, p.tool_inertia_final)
        # eq. (13) step, velocity variant (default): θ̇_C continuous (no impulse), model-notes §1.8
        S[TOOL_SPEED] += dt * (-t_spring / i_tool)
        S[TOOL_DEFLECTION] += dt * (S[TOOL_SPEED] - s_new)

    # ---- hydraulics, eqs. (9)–(11)
    # The idle solenoid energised before this engagement has interlocked can only be an override (a
    # disengagement starts interlocked). The paper simulated the override "using ideal input pressures"
    # (§2.2); override_inputs > 0 reproduces that from here until the splines interlock (or the episode ends).
    if p.override_inputs > 0.5 and idle > 0.5 and M[LOCKED] == 0 and M[RING] != RING_FREE \
            and math.isnan(E[EV_ENGAGED]):
        M[OVERRIDING] = 1
    ideal = M[OVERRIDING] == 1
    S[PS_ACTIVE] = solenoid_pressure(S[PS_ACTIVE], active > 0.5, p.supply_pressure, p.exhaust_pressure,
                                     0.0 if ideal else decay_on, 0.0 if ideal else decay_off)
    S[PS_IDLE] = solenoid_pressure(S[PS_IDLE], idle > 0.5, p.supply_pressure, p.exhaust_pressure,
                                   0.0 if ideal else decay_on, 0.0 if ideal else decay_off)
    if ideal and p.override_inputs > 1.5:
        S[P_ACTIVE] = S[PS_ACTIVE]  # ideal cylinder pressures: the orifices and volumes take no time
        S[P_IDLE] = S[PS_IDLE]
    else:
        volume_active = p.dead_volume + p.piston_area * (p.full_travel + x_new)
        volume_idle = p.dead_volume + p.piston_area * (p.full_travel - x_new)
        S[P_ACTIVE] = cylinder_pressure_step(S[P_ACTIVE], S[PS_ACTIVE], p.piston_area * v_new, volume_active,
                                             p.orifice_active_area, dt, p)
        S[P_IDLE] = cylinder_pressure_step(S[P_IDLE], S[PS_IDLE], -p.piston_area * v_new, volume_idle,
                                           p.orifice_idle_area, dt, p)

    # ---- events on the sleeve path (interpolated inside the step)
    if M[RING] == RING_FREE and x < p.cone_contact <= x_new:
        M[RING] = RING_BLOCKING
        S[BLOCKING_SIGN] = _sign(s_new) if s_new != 0.0 else 1.0
        M[CONE_STUCK] = 1 if s_new == 0.0 else 0
        if math.isnan(E[EV_CONE_CONTACT]):
            E[EV_CONE_CONTACT] = _crossing(x, x_new, p.cone_contact, t, dt)
    elif M[RING] == RING_UNBLOCKING and p.unblocking_option < 0.5 and x_new >= p.cone_contact + p.ring_chamfer_length:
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
def _record(S, M, trace, row):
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
    """Take ``n_steps`` steps of ``dt`` with the command held; record every ``trace_every``-th step
    into ``trace`` from ``row`` on (if ``trace_every`` > 0). Returns the next free trace row."""
    decay_on = math.exp(-dt / p.solenoid_tau)
    decay_off = math.exp(-dt / p.solenoid_release_tau) if p.solenoid_release_tau > 0.0 else 0.0
    for _ in range(n_steps):
        step(S, M, E, p, active, idle, excite, dt, decay_on, decay_off)
        M[STEP_COUNT] += 1
        if trace_every > 0 and M[STEP_COUNT] % trace_every == 0 and row < trace.shape[0]:
            _record(S, M, trace, row)
            row += 1
    return row


def new_state():
    """Fresh (S, M, E) arrays; the caller fills the initial conditions."""
    S = np.zeros(N_STATE)
    M = np.zeros(N_MODES, dtype=np.int64)
    E = np.full(2 * N_EVENTS, np.nan)
    return S, M, E
