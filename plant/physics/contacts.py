"""The two contacts of the synchroniser as blocks of the plant step: the blocker ring on the cone (eqs. 1, 2,
4, 5) and the sleeve on the hub (gear dog) chamfers (eq. 3), as penalty contacts whose surface follows the
tooth geometry (model-notes §1.9.4–§1.9.5). Pure functions of the state they are given: they return their
forces and torques and the modes they move, and the plant step writes those back (units SI).
"""

import math

from dctsim.plant.jit import block, jit
from dctsim.plant.physics.chamfer import blocking_torque, chamfer_factor, hub_chamfer_surface, indexing_torque
from dctsim.plant.physics.cone import cone_friction_torque, film_thickness, viscous_cone_torque
from dctsim.plant.physics.sleeve import contact_force
from dctsim.plant.schema import UNBLOCK_RING_ALONE
from dctsim.plant.state import RING_BLOCKING, RING_FREE, RING_PASSED, RING_UNBLOCKING

VELOCITY_WIDTH = 1e-3  # m/s: sliding-friction sign smoothing for detent and chamfers


@jit
def sign(value):
    """sgn(value): −1, 0 or 1."""
    return 1.0 if value > 0.0 else (-1.0 if value < 0.0 else 0.0)


@block
def ring_and_cone(
    p,
    ring,
    cone_stuck,
    gear_angle,
    angle_at_unblock,
    load_at_unblock,
    blocking_sign,
    x,
    v,
    s,
    t_drag,
    t_spring,
    cot_beta,
):
    """Ring chamfer force and cone torques — eqs. (1), (2), (4), (5) — and the ring's next mode.

    Given the ring's mode (``RING_*``), whether the pressed cone sticks, the gear's angle and its angle when
    the ring began to turn back (rad), the ring's axial load on the cone then (N), the side the ring blocked
    on, the sleeve at ``x`` (m) moving at ``v`` (m/s), the slip ``s`` (rad/s), the drag and tool-spring
    torques on the gear (N·m).

    Returns (axial ring force F_A in N, cone torque on the gear in N·m, the ring's torque on the gear through
    the stuck cone (option B) in N·m, whether the stuck cone holds the slip at 0, the ring's mode, the cone
    stuck (0/1), the angle at unblocking in rad, whether the ring has just passed (option B))."""
    f_ring = 0.0
    t_cone = 0.0
    t_ring_on_gear = 0.0
    hold_slip = False
    passed = False
    if ring == RING_FREE:
        h = film_thickness(x, p.cone_contact, p.film_min, p.cone_angle)
        t_cone = -viscous_cone_torque(
            s, h, p.film_viscosity, p.cone_radius, p.cone_band_semi_width, p.cone_count
        )
    elif ring == RING_BLOCKING:
        f_ring = contact_force(x - p.cone_contact, v, p.contact_stiffness, p.contact_damping)
        t_block = blocking_torque(f_ring, p.chamfer_radius, p.chamfer_friction, p.chamfer_angle)
        if cone_stuck == 0:
            t_capacity = cone_friction_torque(
                f_ring, p.cone_friction, p.cone_radius, p.cone_angle, p.cone_count
            )
            t_cone = -sign(s) * t_capacity  # eq. (1) line 2: dynamic friction against the slip
            if f_ring > 0.0 and t_block > t_capacity:
                # eq. (4) violated: the ring cannot hold the sleeve while slipping (clash / block-through)
                ring = RING_UNBLOCKING
                angle_at_unblock = gear_angle
        else:
            # eq. (1) line 3: stuck, the cone carries whatever keeps s = 0 ...
            t_other = t_drag + t_spring
            t_static = cone_friction_torque(
                f_ring, p.cone_friction_static, p.cone_radius, p.cone_angle, p.cone_count
            )
            if abs(t_other) > t_static:
                cone_stuck = 0  # ... up to the static limit (line 4): stick–slip, slipping again
                t_cone = -sign(t_other) * cone_friction_torque(
                    f_ring, p.cone_friction, p.cone_radius, p.cone_angle, p.cone_count
                )
            else:
                t_cone = -t_other
                hold_slip = True
                if t_block > abs(t_other):
                    # eq. (5): the chamfer torque now exceeds what the stuck cone carries: the ring turns back
                    ring = RING_UNBLOCKING
                    angle_at_unblock = gear_angle
    elif ring == RING_UNBLOCKING:
        if p.unblocking_option == UNBLOCK_RING_ALONE:
            # option A (model-notes §1.9.4): only the (light) ring turns back, the gear is not turned with it.
            # The cone's load goes as the ring turns: "as unblocking completes load is removed from the cone
            # clutch" (SEED §1.2 stage 3), the ring's rotation following the sleeve over the ring chamfer's
            # axial length L_r, so F_cone = F_unblock·(1 − (x − X₀)/L_r); the cone holds the gear to its
            # static limit (eq. 1 lines 3–4) and slips at its dynamic torque beyond (line 2)
            turned = (x - p.cone_contact) / p.ring_chamfer_length
            turned = min(max(turned, 0.0), 1.0)
            f_cone = load_at_unblock * (1.0 - turned)
            t_viscous = -viscous_cone_torque(
                s, p.film_min, p.film_viscosity, p.cone_radius, p.cone_band_semi_width, p.cone_count
            )
            t_dynamic = cone_friction_torque(
                f_cone, p.cone_friction, p.cone_radius, p.cone_angle, p.cone_count
            )
            if cone_stuck == 1:
                t_other = t_drag + t_spring
                t_static = cone_friction_torque(
                    f_cone, p.cone_friction_static, p.cone_radius, p.cone_angle, p.cone_count
                )
                if f_cone > 0.0 and abs(t_other) <= t_static:
                    t_cone = -t_other
                    hold_slip = True
                else:
                    cone_stuck = 0
                    t_cone = -sign(t_other) * t_dynamic + t_viscous
            else:
                t_cone = -sign(s) * t_dynamic + t_viscous
        else:
            # option B: ring and gear turn back together through the stuck cone
            turned = blocking_sign * (angle_at_unblock - gear_angle)
            if turned < 0.0:
                turned = 0.0
            surface = p.cone_contact + p.chamfer_radius * turned * cot_beta
            surface_rate = p.chamfer_radius * cot_beta * (-blocking_sign * s)
            f_ring = contact_force(x - surface, v - surface_rate, p.contact_stiffness, p.contact_damping)
            t_push = (
                f_ring
                * p.chamfer_radius
                * chamfer_factor(math.tanh(v / VELOCITY_WIDTH), p.chamfer_friction, p.chamfer_angle)
            )
            t_static = cone_friction_torque(
                f_ring, p.cone_friction_static, p.cone_radius, p.cone_angle, p.cone_count
            )
            if t_push > t_static:  # the cone would slip: it passes on only its dynamic torque
                t_push = cone_friction_torque(
                    f_ring, p.cone_friction, p.cone_radius, p.cone_angle, p.cone_count
                )
            t_ring_on_gear = -blocking_sign * t_push
            if turned >= p.ring_rotation:
                ring = RING_PASSED
                passed = True
    else:  # RING_PASSED: sleeve teeth between the ring teeth, cone unloaded (eq. 6 rarely holds)
        t_cone = -viscous_cone_torque(
            s, p.film_min, p.film_viscosity, p.cone_radius, p.cone_band_semi_width, p.cone_count
        )
    return f_ring, t_cone, t_ring_on_gear, hold_slip, ring, cone_stuck, angle_at_unblock, passed


@block
def hub_chamfer(p, locked, offset_set, psi, x, v, s, cot_beta):
    """Hub (gear dog) chamfer contact, eq. (3), penalty contact (model-notes §1.9.5); interlock and release.

    Given whether the splines are interlocked and ψ is set (0/1), the offset ψ (rad), the sleeve at ``x`` (m)
    moving at ``v`` (m/s) and the slip ``s`` (rad/s). Returns (axial hub force in N, indexing torque on the
    gear in N·m, interlocked (0/1) after the step, whether the splines have just interlocked)."""
    f_hub = 0.0
    t_index = 0.0
    interlocked = False
    if locked == 0 and offset_set == 1:
        a = abs(psi)
        if a < p.hub_half_width:
            surface = hub_chamfer_surface(
                psi, p.hub_contact, p.chamfer_radius, p.chamfer_angle, p.tip_half_angle
            )
            on_flank = a > p.tip_half_angle
            surface_rate = p.chamfer_radius * cot_beta * sign(psi) * s if on_flank else 0.0
            f_hub = contact_force(x - surface, v - surface_rate, p.contact_stiffness, p.contact_damping)
            if not on_flank and f_hub > 0.0 and p.tip_land_friction > 0.0:
                # tip-on-tip: the flat land slides around at R_I·s; its friction (an option) brakes the gear
                t_index = (
                    -p.tip_land_friction
                    * f_hub
                    * p.chamfer_radius
                    * math.tanh(p.chamfer_radius * s / VELOCITY_WIDTH)
                )
            if on_flank and f_hub > 0.0:
                # λ = sgn ψ; the tip land carries load with no circumferential torque (model-notes §1.9.5).
                # Friction opposes the sliding along the face: the relative velocity's tangential part,
                # v·cos β axially plus R_I·d|ψ|/dt·sin β around (d|ψ|/dt = sgn ψ·s); + is deeper
                sliding = v * math.cos(p.chamfer_angle) + p.chamfer_radius * sign(psi) * s * math.sin(
                    p.chamfer_angle
                )
                t_index = indexing_torque(
                    sign(psi),
                    f_hub,
                    p.chamfer_radius,
                    p.chamfer_friction,
                    p.chamfer_angle,
                    math.tanh(sliding / VELOCITY_WIDTH),
                )
        elif x >= p.hub_contact + p.hub_chamfer_length:
            locked = 1  # teeth past the chamfers, between the gear's straight flanks: interlocked
            interlocked = True
    elif locked == 1 and x < p.hub_contact:
        locked = 0  # sleeve withdrawn from the gear (disengagement)
    return f_hub, t_index, locked, interlocked
