"""Chamfer torques: ring blocking, seed eq. (2); hub indexing, seed eq. (3) in its consistent form.

β is the chamfer angle from the shaft axis (model-notes §1.3). Forces N, radii m, torques N·m,
angles rad.
"""

import math

from dctsim.plant.jit import jit


@jit
def chamfer_factor(sliding, friction, chamfer_angle):
    """Circumferential/axial force ratio of a chamfer contact, dimensionless.

    (1 − σ·μ_I·tan β)/(tan β + σ·μ_I), σ ∈ [−1, 1] the direction of sliding along the face
    (+1 = sleeve sliding forward, deeper between the teeth). σ = +1 gives eq. (2).
    """
    t = math.tan(chamfer_angle)
    return (1.0 - sliding * friction * t) / (t + sliding * friction)


@jit
def blocking_torque(axial_force, chamfer_radius, friction, chamfer_angle):
    """Ring blocking torque T_B, N·m — seed eq. (2): T_B = F_A R_I (1 − μ_I tan β)/(μ_I + tan β)."""
    return axial_force * chamfer_radius * chamfer_factor(1.0, friction, chamfer_angle)


@jit
def indexing_torque(flank, axial_force, chamfer_radius, friction, chamfer_angle, sliding):
    """Hub indexing torque on the target gear T_I, N·m — seed eq. (3), physically consistent form.

    T_I = λ·F_ax·R_I·(1 − σ μ_I tan β)/(tan β + σ μ_I).
    Correction (eq. 3): as printed, rows 2–3 have the denominator (μ_I − tan β) < 0, which flips the
    torque when the sleeve reverses. The normal force, hence the sign, depends only on the flank λ;
    sliding direction σ only flips the friction term (model-notes §1.3). F_ax ≥ 0 is the actual axial
    contact force, not the hydraulic force.
    """
    return flank * axial_force * chamfer_radius * chamfer_factor(sliding, friction, chamfer_angle)


@jit
def hub_chamfer_surface(offset, hub_contact, chamfer_radius, chamfer_angle, tip_half_angle):
    """Axial position at which the sleeve tooth meets the gear's chamfer, m (model-notes §1.9.5).

    ``offset`` ψ is the gear tooth tip's angle from the sleeve tooth tip, rad. On the flat tip land
    (|ψ| ≤ ψ_tip) contact is at X_C; on the flank it recedes by R_I(|ψ| − ψ_tip)·cot β.
    """
    a = abs(offset) - tip_half_angle
    if a < 0.0:
        a = 0.0
    return hub_contact + chamfer_radius * a / math.tan(chamfer_angle)
