"""On/off solenoids, seed eq. (9), and the two opposed cylinders, seed eqs. (10)–(11) and (A.1)–(A.7).

Pressures in Pa (gauge), flows in m³/s, volumes in m³, areas in m², times in s, forces in N.
"""

import math

from dctsim.plant.jit import block


@block
def signed_sqrt(dp, regularisation):
    """sgn(Δp)·√|Δp|, smoothed for |Δp| ≲ ``regularisation`` (Pa), in Pa^½.

    Δp·(Δp² + r²)^(−¼): exact to 0.01 % once |Δp| > 100·r, finite slope 1/√r at 0 so that a
    cylinder venting to exhaust (Δp → 0) stays integrable.
    """
    return dp / math.sqrt(math.sqrt(dp * dp + regularisation * regularisation))


@block
def signed_sqrt_slope(dp, regularisation):
    """d/dΔp of :func:`signed_sqrt`, Pa^−½ (for the implicit pressure update)."""
    q = dp * dp + regularisation * regularisation
    return (0.5 * dp * dp + regularisation * regularisation) / (q * math.sqrt(math.sqrt(q)))


@block
def solenoid_pressure(pressure, energised, supply, exhaust, decay_on, decay_off):
    """Solenoid output pressure after one step, Pa — eq. (9), switching on *and* off.

    First-order lag towards P_IN (energised) or P_EX (idle): P ← P_target + (P − P_target)·e^(−Δt/τ),
    ``decay_on`` = e^(−Δt/τ), ``decay_off`` = e^(−Δt/τ_off). From P_EX this is eq. (9)'s
    P_IN(1 − e^(−t/τ)) exactly. Eq. (9)'s idle line P_S = P_EX is the limit τ_off → 0 (decay_off = 0);
    τ_off > 0 is the lagged release of model-notes §1.6 (times in s, pressures in Pa).
    """
    if energised:
        return supply + (pressure - supply) * decay_on
    return exhaust + (pressure - exhaust) * decay_off


@block
def orifice_flow(dp, discharge_coefficient, area, density, regularisation):
    """Sharp-edged orifice flow into a cylinder, m³/s — eqs. (10)–(11), inflow term.

    Q = C_D·A·√(2/ρ)·sgn(Δp)√|Δp|. Correction (eqs. 10–11): the seed writes C_D·A·√ΔP; the √(2/ρ)
    is required in SI, and the root must be signed (a venting cylinder has Δp < 0).
    """
    return discharge_coefficient * area * math.sqrt(2.0 / density) * signed_sqrt(dp, regularisation)


@block
def seal_leak_flow(dp, discharge_coefficient, bore, clearance, density, regularisation):
    """Piston seal leakage to exhaust, m³/s — eqs. (10)–(11), leak term: Q_L =
    C_D·π·D_S·C_RS·√(2/ρ)·ssqrt(Δp)."""
    return (
        discharge_coefficient
        * math.pi
        * bore
        * clearance
        * math.sqrt(2.0 / density)
        * signed_sqrt(dp, regularisation)
    )


#: atmospheric pressure, Pa: the gauge pressures' zero and the air's reference state
ATMOSPHERE = 1.01325e5
#: vapour pressure of the oil, Pa gauge (≈ 0.05 bar absolute): a numerical floor only, the air keeps the
#: absolute pressure above it
VAPOUR_PRESSURE = -0.95e5


@block
def effective_bulk_modulus(pressure, bulk_modulus, air_fraction):
    """β_eff of oil with entrained air at ``pressure`` (Pa gauge), Pa; and dβ_eff/dP (dimensionless).

    Isothermal air of volume fraction α₀ at atmospheric pressure p₀ beside a liquid of modulus β (the
    standard mixture model, Merritt, *Hydraulic Control Systems* §2.4): with the gas-to-liquid volume ratio
    a = α₀/(1 − α₀)·p₀/p (p absolute), β_eff = V/(−dV/dp) = β·(1 + a)/(1 + a·β/p). At 20 bar and α₀ = 0.5 %
    that is 0.9·β; at 1 bar absolute 0.02·β; as p → 0 absolute β_eff → p, so the pressure approaches zero
    absolute but never reaches it: the oil's volume deficit is taken by the expanding air (mass-conserving),
    where a floor at the vapour pressure would simply discard it."""
    u = pressure + ATMOSPHERE
    if u < 1e3:  # 0.01 bar absolute: below any real state, kept finite for the Newton iteration
        u = 1e3
    if air_fraction <= 0.0:
        return bulk_modulus, 0.0
    c = air_fraction / (1.0 - air_fraction) * ATMOSPHERE  # a·u, Pa
    den = u * u + c * bulk_modulus
    beta = bulk_modulus * u * (u + c) / den
    slope = bulk_modulus * (2.0 * u * c * bulk_modulus - c * u * u + c * c * bulk_modulus) / (den * den)
    return beta, slope


@block
def _net_inflow(pressure, solenoid, displacement_flow, k_orifice, k_leak, exhaust, regularisation):
    """Q_o(P_S − P) − q_disp − Q_L(P − P_EX), m³/s: the bracket of eqs. (10)/(11)."""
    return (
        k_orifice * signed_sqrt(solenoid - pressure, regularisation)
        - displacement_flow
        - k_leak * signed_sqrt(pressure - exhaust, regularisation)
    )


@block
def cylinder_pressure_step(pressure, solenoid, displacement_flow, volume, orifice_area, dt, p):
    """Cylinder pressure after one step, Pa — eqs. (10)/(11) integrated by the trapezoidal rule.

    dP/dt = β_eff(P)/V·[Q_o(P_S − P) − q_disp − Q_L(P − P_EX)]; ``displacement_flow`` q_disp = +A_S·ẋ for the
    active cylinder (it grows as the sleeve advances), −A_S·ẋ for the idle one (A.7: V₂ = V₂₀ − A_S·x).
    β_eff is the oil's with its entrained air (:func:`effective_bulk_modulus`; the seed's β is a constant).
    Implicit because near Δp = 0 the orifice makes the equation very stiff (time constant ≪ 1 µs);
    trapezoidal (second order, A-stable) rather than backward Euler, whose first-order error in the
    pressures added ≈ 0.17 ms to a 108 ms engagement that rides the chamfer flank for 30 ms at 5 µs steps.
    Newton on a monotone residual; converges in 2–3 iterations.
    """
    k_orifice = p.discharge_coefficient * orifice_area * math.sqrt(2.0 / p.oil_density)
    k_leak = p.discharge_coefficient * math.pi * p.bore * p.seal_clearance * math.sqrt(2.0 / p.oil_density)
    r = p.sqrt_regularisation
    rate = 0.5 * dt / volume  # the trapezoid's weight over the volume, s/m³
    beta_old, _ = effective_bulk_modulus(pressure, p.bulk_modulus, p.air_fraction)
    half_old = (
        rate
        * beta_old
        * _net_inflow(pressure, solenoid, displacement_flow, k_orifice, k_leak, p.exhaust_pressure, r)
    )
    new = pressure
    for _ in range(8):
        dp_in = solenoid - new
        dp_leak = new - p.exhaust_pressure
        beta, beta_slope = effective_bulk_modulus(new, p.bulk_modulus, p.air_fraction)
        inflow = _net_inflow(new, solenoid, displacement_flow, k_orifice, k_leak, p.exhaust_pressure, r)
        residual = new - pressure - half_old - rate * beta * inflow
        inflow_slope = -(k_orifice * signed_sqrt_slope(dp_in, r) + k_leak * signed_sqrt_slope(dp_leak, r))
        slope = 1.0 - rate * (beta_slope * inflow + beta * inflow_slope)
        if slope < 0.5:  # far from the root the air's slope can turn the residual: damp, keep the sign
            slope = 0.5
        step = residual / slope
        new -= step
        if new < VAPOUR_PRESSURE:  # the root is below: the chamber cavitates (see cylinder_step)
            new = VAPOUR_PRESSURE
        if abs(step) < 1e-3:  # Pa
            break
    return new


@block
def cylinder_step(pressure, void, solenoid, displacement_flow, volume, orifice_area, dt, p):
    """One step of a cylinder that may cavitate: (pressure in Pa gauge, vapour cavity in m³) after it.

    Drawn faster than its valve and air can fill it, the oil boils at its vapour pressure and a cavity
    opens; the cavity's volume is kept and refilled by the net inflow of eqs. (10)/(11) at the vapour
    pressure before the pressure may rise again, so no oil is created or lost (a floor on the pressure alone
    would forget the deficit and let the piston push on oil that is not there)."""
    if void <= 0.0:
        new = cylinder_pressure_step(pressure, solenoid, displacement_flow, volume, orifice_area, dt, p)
        if new > VAPOUR_PRESSURE:
            return new, 0.0
    # at the vapour pressure: an open cavity (or one opening within this step) is filled or grown by the net
    # inflow there, −∫(inflow)dt over the step (at its end rate when it just opened)
    k_orifice = p.discharge_coefficient * orifice_area * math.sqrt(2.0 / p.oil_density)
    k_leak = p.discharge_coefficient * math.pi * p.bore * p.seal_clearance * math.sqrt(2.0 / p.oil_density)
    inflow = _net_inflow(
        VAPOUR_PRESSURE,
        solenoid,
        displacement_flow,
        k_orifice,
        k_leak,
        p.exhaust_pressure,
        p.sqrt_regularisation,
    )
    void -= dt * inflow
    return VAPOUR_PRESSURE, (void if void > 0.0 else 0.0)


@block
def steady_pressure(supply, exhaust, orifice_area, bore, clearance):
    """Steady cylinder pressure with the piston still, Pa: orifice inflow = seal leakage (eqs. 10–11, Ṗ = 0).

    C_D A_o √(P_S − P) = C_D π D_S C_RS √(P − P_EX) ⇒ P = P_EX + (P_S − P_EX)·A_o²/(A_o² + A_L²).
    """
    leak_area = math.pi * bore * clearance
    return exhaust + (supply - exhaust) * orifice_area**2 / (orifice_area**2 + leak_area**2)
