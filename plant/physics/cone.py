"""Cone clutch torque — seed eq. (1), with model-notes §1.2 resolutions.

All torques in N·m, forces in N, lengths in m, speeds in rad/s, viscosity in Pa·s.
The stuck/stick–slip lines of eq. (1) are a mode of the integrator (plant.dynamics); this module
gives the two magnitudes those lines need.
"""

import math

from dctsim.plant.jit import jit


@jit
def film_thickness(sleeve_position, cone_contact, film_min, cone_angle):
    """Oil film thickness h between the cones, m (model-notes §1.2 [EST]).

    h = h_min + (X₀ − x)·sin α while the cones are open (x < X₀), h_min once they touch.
    """
    gap = cone_contact - sleeve_position
    if gap < 0.0:
        gap = 0.0
    return film_min + gap * math.sin(cone_angle)


@jit
def viscous_cone_torque(slip, film, oil_viscosity, cone_radius, band_semi_width, cone_count):
    """Viscous shear torque of the open cone, N·m, signed with the slip — eq. (1), line 1.

    T = n_c · 4π·μ_oil·R_C³·b·θ̇_S / h. (The seed's μ here is the oil viscosity; b is the semi-width
    of the band, so the band is 2b wide; n_c multiplies, as for the friction line.)
    """
    return cone_count * 4.0 * math.pi * oil_viscosity * cone_radius**3 * band_semi_width * slip / film


@jit
def cone_friction_torque(axial_force, friction, cone_radius, cone_angle, cone_count):
    """Friction torque capacity of the pressed cone, N·m — eq. (1), lines 2 and 4.

    T = n_c · μ · F_A · R_C / sin α, with μ = μ_C (slipping, line 2) or μ_C,S (static limit, line 4).
    Correction (eq. 1): the seed prints no n_c factor although Table 2 lists the number of cones; each
    cone is one friction surface in parallel, so the torque scales with n_c (model-notes §1.2).
    """
    return cone_count * friction * axial_force * cone_radius / math.sin(cone_angle)
