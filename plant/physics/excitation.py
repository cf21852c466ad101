"""Excitation ("control") tool — seed eqs. (12) and (13).

A torsional inertia I_C on a spring K_C to the target gear, through a gear pair of ratio γ. Angles
in rad relative to the hub (which turns at constant speed, so the frame adds no torque), inertias
kg·m², stiffness N·m/rad, frequencies Hz.

Correction (eq. 12): the seed prints M·θ̈ − K·θ = T, which is unstable; the stiffness term is +K·θ
(model-notes §1.8). With θ_gear = γ·θ_P the spring deflection is θ_C − θ_gear, so in gear
coordinates the pinion inertia I_P appears as I_P/γ² on the gear.
"""

import math

from dctsim.plant.jit import block, jit
from dctsim.plant.schema import STEP_GEAR, STEP_MOMENTUM


@jit
def tool_inertia(engaged, inertia_initial, inertia_final):
    """I_C, kg·m² — eq. (13): I_C0 before, I_C0 + ΔI after the step. The ECU commands the step
    (``ExcitationEngage``); the seed's trigger x ≥ X_C is the ECU's decision here, not the plant's."""
    return inertia_final if engaged else inertia_initial


@jit
def tool_spring_torque(deflection, stiffness):
    """Torque the tool spring puts on the gear, N·m: +K_C·(θ_C − θ_gear) (eq. 12, sign fixed)."""
    return stiffness * deflection


def natural_frequency(stiffness, tool_inertia_value, gear_inertia, ratio=1.0, pinion_inertia=0.0):
    """Natural frequency of the semi-definite two-degree-of-freedom system of eq. (12), Hz.

    ω² = K_C·(1/I_C + γ²/(γ²·I_FW + I_P)) (free vibration of a semi-definite system, Rao);
    with I_P = 0 this is K_C·(1/I_C + 1/I_FW).
    """
    omega2 = stiffness * (1.0 / tool_inertia_value + ratio**2 / (ratio**2 * gear_inertia + pinion_inertia))
    return math.sqrt(omega2) / (2.0 * math.pi)


@block
def tool_step(p, excite, was_stepped, tool_speed, deflection, t_spring, s_new, dt):
    """Excitation tool, eqs. (12)–(13): the inertia step as commanded (``excite``; ``was_stepped`` 0/1 before
    this step), then the tool's own motion. Returns (stepped 0/1, θ̇_C in rad/s, θ_C − θ_gear in rad)."""
    stepped = 1 if excite else 0
    if stepped == 1 and was_stepped == 0:
        if p.tool_step_mode == STEP_MOMENTUM:
            # eq. (13) step, momentum variant: ΔI joins from rest relative to the hub, I_C0·θ̇ = I_C·θ̇⁺
            tool_speed *= p.tool_inertia_initial / p.tool_inertia_final
        elif p.tool_step_mode == STEP_GEAR:
            # eq. (13) step, gear variant: ΔI joins turning with the gear, I_C·θ̇⁺ = I_C0·θ̇ + ΔI·θ̇_gear
            added = p.tool_inertia_final - p.tool_inertia_initial
            tool_speed = (p.tool_inertia_initial * tool_speed + added * s_new) / p.tool_inertia_final
    i_tool = tool_inertia(stepped == 1, p.tool_inertia_initial, p.tool_inertia_final)
    # eq. (13) step, velocity variant: θ̇_C continuous (no impulse), model-notes §1.8
    tool_speed += dt * (-t_spring / i_tool)
    deflection += dt * (tool_speed - s_new)
    return stepped, tool_speed, deflection
