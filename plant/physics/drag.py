"""Drag torque on the target gear — seed eqs. (7) wet and (8) dry.

Torques in N·m reflected to the target gear, speeds in rad/s. The first group (windage, tooth
friction, gear bearing) follows the absolute gear speed ω_G; the second (clutch pack, concentric
shaft, shaft bearing) follows the open clutch's slip Δω_CL = γ₄ω_G − ω_e and is defined at the
input shaft, so it reaches the gear multiplied by γ₄ (model-notes §1.1). The seed uses T_B both for
bearing drag and for the blocking torque; here they are different names.
"""

import math

from dctsim.plant.jit import jit


@jit
def smooth_sign(value, width):
    """sgn(value) smoothed over |value| ≲ width (tanh), so the integrator sees no jump at 0."""
    return math.tanh(value / width)


@jit
def clutch_viscous_drag(clutch_slip, coefficient):
    """Open wet clutch pack drag magnitude at the input shaft, N·m: T_CL = c_CL·|Δω_CL| (model-notes §1.5
    [EST])."""
    return coefficient * abs(clutch_slip)


@jit
def drag_torque(
    gear_speed, clutch_slip, target_ratio, gear_group, shaft_group, clutch_viscous, wet, sign_width
):
    """Total drag torque on the target gear, N·m — eq. (7) (wet) or eq. (8) (dry, no clutch pack term).

    T_D = −sgn(ω_G)(T_W + T_F + T_B,G) − γ₄·sgn(Δω_CL)(T_CL + T_SH + T_B,S)      (7)
    T_D = −sgn(ω_G)(T_W + T_F + T_B,G) − γ₄·sgn(Δω_CL)(T_SH + T_B,S)             (8)
    Sign convention: −sgn(Δω_CL) pulls the shaft towards the clutch drum (engine) speed.
    """
    shaft = shaft_group
    if wet:
        shaft += clutch_viscous_drag(clutch_slip, clutch_viscous)
    return (
        -smooth_sign(gear_speed, sign_width) * gear_group
        - target_ratio * smooth_sign(clutch_slip, sign_width) * shaft
    )
