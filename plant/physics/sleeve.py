"""Forces on the sleeve other than hydraulics and chamfers: detent and end stops (model-notes §1.9.1,
§1.9.10).

Positions m, velocities m/s, forces N (positive = pushing towards the target gear is *not* the
convention here: these functions return the force that *resists*, to be subtracted).
"""

import math

from dctsim.plant.jit import jit


@jit
def detent_force(position, velocity, peak_force, notch_width, friction, velocity_width):
    """Detent resistance, N (model-notes §1.9.10 [EST]).

    Ball in a notch around neutral: F = F_peak·sin(π·x/w) for |x| < w (peaks at w/2, zero at the
    notch edge), then Coulomb friction, smoothed over |ẋ| ≲ ``velocity_width``.
    """
    if abs(position) < notch_width:
        return peak_force * math.sin(math.pi * position / notch_width)
    return friction * math.tanh(velocity / velocity_width)


@jit
def end_stop_force(position, velocity, full_travel, stiffness, damping):
    """Penalty end stops at ±X_full, N: k·penetration + c·ẋ while in contact, never pulling."""
    if position > full_travel:
        f = stiffness * (position - full_travel) + damping * velocity
        return f if f > 0.0 else 0.0
    if position < -full_travel:
        f = stiffness * (position + full_travel) + damping * velocity
        return f if f < 0.0 else 0.0
    return 0.0


@jit
def contact_force(penetration, penetration_rate, stiffness, damping):
    """Penalty contact force, N: max(k·p + c·ṗ, 0) for p > 0, else 0 (Modelica_TDL-style contact)."""
    if penetration <= 0.0:
        return 0.0
    f = stiffness * penetration + damping * penetration_rate
    return f if f > 0.0 else 0.0
