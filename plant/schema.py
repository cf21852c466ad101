"""The plant parameter schema: every key of the parameter files declared once — its unit (in the key's name),
the factor to SI, its physically plausible range and its source tag — and the SI record the compiled plant
step takes, :class:`PlantParams`. Loading and validating a file is :mod:`plant.params`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

from dctsim.ground.errors import LayoutError

DEG = math.pi / 180.0
BAR = 1e5

#: the names of the choice parameters, in the order of their codes (a choice is stored as its index)
CLUTCH_TYPES = ("dry", "wet")
UNBLOCKING_OPTIONS = ("A", "B")
OVERRIDE_INPUTS = ("solenoid", "ideal-valve", "ideal-cylinder", "ideal-push-back")
TOOL_STEP_CONTINUITY = ("velocity", "momentum", "gear")
#: the codes the compiled plant step compares with, by name (a bool parameter is stored as 0.0 / 1.0)
WET = float(CLUTCH_TYPES.index("wet"))
TOOL_FITTED = 1.0
#: ``excitation.fitted = "auto"``: the tool is fitted for the excitation-trigger strategy only (resolved by
#: :func:`plant.params.fit_tool_for`; unresolved, the plant runs without it)
TOOL_AUTO = 2.0
UNBLOCK_RING_ALONE = float(UNBLOCKING_OPTIONS.index("A"))  # model-notes §1.9.4 option A
OVERRIDE_SOLENOID = float(OVERRIDE_INPUTS.index("solenoid"))
OVERRIDE_IDEAL_CYLINDER = float(OVERRIDE_INPUTS.index("ideal-cylinder"))
OVERRIDE_IDEAL_PUSH_BACK = float(OVERRIDE_INPUTS.index("ideal-push-back"))
STEP_MOMENTUM = float(TOOL_STEP_CONTINUITY.index("momentum"))
STEP_GEAR = float(TOOL_STEP_CONTINUITY.index("gear"))

#: an override value: what a TOML value or a ``--set`` can be
Value = int | float | str | bool


@dataclass(frozen=True)
class Field:
    key: str  # "section.name" as written in TOML
    attr: str  # PlantParams attribute (SI)
    factor: float  # TOML value × factor = SI value
    lo: float  # plausible range, in the TOML unit
    hi: float
    kind: str = "float"  # float | int | bool | choice | auto (true, false or "auto": 1, 0, 2)
    choices: tuple = ()
    doc: str = ""


SCHEMA: tuple[Field, ...] = (
    # gear and shafts
    Field("gear.target_ratio", "target_ratio", 1, 0.3, 6, doc="γ₄, ratio of the target gear [SEED T2]"),
    Field(
        "gear.reflected_inertia_kg_m2",
        "gear_inertia",
        1,
        1e-5,
        1.0,
        doc="I_FW, reflected to the gear [SEED T2]",
    ),
    Field("speeds.output_shaft_rpm", "output_speed", 2 * math.pi / 60, 10, 12000, doc="ω_H, hub speed [EST]"),
    Field("speeds.upshift_engaged_ratio", "upshift_ratio", 1, 0.3, 6, doc="γ₃ (3rd engaged) [EST]"),
    Field("speeds.downshift_engaged_ratio", "downshift_ratio", 1, 0.3, 6, doc="γ₅ (5th engaged) [CALIB]"),
    # cone clutch, eq. (1)
    Field("cone.count", "cone_count", 1, 1, 4, "int", doc="n_c, friction cones"),
    Field("cone.mean_radius_mm", "cone_radius", 1e-3, 5, 200, doc="R_C [SEED T2]"),
    Field("cone.angle_deg", "cone_angle", DEG, 2, 30, doc="α [SEED T2]"),
    Field("cone.friction_dynamic", "cone_friction", 1, 0.01, 0.6, doc="μ_C [SEED T2]"),
    Field("cone.friction_static", "cone_friction_static", 1, 0.01, 0.8, doc="μ_C,S [EST]"),
    Field("cone.band_semi_width_mm", "cone_band_semi_width", 1e-3, 0.5, 30, doc="b [EST]"),
    Field("cone.film_min_um", "film_min", 1e-6, 1, 500, doc="h_min [EST]"),
    Field(
        "oil.viscosity_Pa_s", "oil_viscosity", 1, 1e-4, 1.0, doc="μ_oil at the reference temperature [EST]"
    ),
    # temperatures in °C (the viscosity law converts to K)
    Field("oil.temperature_C", "oil_temperature", 1, -40, 150, doc="the oil's temperature [EST]"),
    Field(
        "oil.reference_temperature_C",
        "oil_reference_temperature",
        1,
        -40,
        150,
        doc="the temperature the viscosity and c_CL are given at [EST]",
    ),
    Field(
        "oil.kinematic_viscosity_40C_mm2_s",
        "oil_nu40",
        1,
        1,
        1000,
        doc="ν at 40 °C of the fluid, for the Walther law's slope [EST: a DCTF]",
    ),
    Field(
        "oil.kinematic_viscosity_100C_mm2_s",
        "oil_nu100",
        1,
        0.5,
        200,
        doc="ν at 100 °C of the fluid [EST: a DCTF]",
    ),
    # chamfers, eqs. (2), (3)
    Field("chamfer.pitch_radius_mm", "chamfer_radius", 1e-3, 5, 300, doc="R_I [SEED T2]"),
    Field("chamfer.angle_deg", "chamfer_angle", DEG, 30, 85, doc="β from the shaft axis [SEED T2]"),
    Field("chamfer.friction", "chamfer_friction", 1, 0.0, 0.4, doc="μ_I [SEED T2]"),
    Field("chamfer.count", "chamfer_count", 1, 8, 200, "int", doc="N_C [CALIB]"),
    Field("chamfer.ring_rotation_fraction", "ring_rotation_fraction", 1, 0.02, 0.5, doc="Δθ_r/δ [EST]"),
    Field("chamfer.hub_half_width_fraction", "hub_half_width_fraction", 1, 0.05, 0.5, doc="ψ_c/δ [EST]"),
    Field("chamfer.tip_land_mm", "tip_land", 1e-3, 0.0, 2.0, doc="flat tip land, tip-on-tip [EST]"),
    Field(
        "chamfer.tip_land_friction",
        "tip_land_friction",
        1,
        0.0,
        0.4,
        doc="μ on the tip land against the gear's turning; 0 (shipped): frictionless [EST]",
    ),
    Field("chamfer.contact_stiffness_N_per_m", "contact_stiffness", 1, 1e5, 1e10, doc="penalty [EST]"),
    Field("chamfer.contact_damping_Ns_per_m", "contact_damping", 1, 0.0, 1e6, doc="penalty [EST]"),
    Field(
        "ring.unblocking",
        "unblocking_option",
        1,
        0,
        1,
        "choice",
        UNBLOCKING_OPTIONS,
        doc="model-notes §1.9.4: A ring alone turns back, B ring and gear together",
    ),
    # sleeve
    Field("sleeve.mass_kg", "sleeve_mass", 1, 0.05, 10, doc="m_s, sleeve+fork+rail+piston [EST]"),
    Field("sleeve.damping_Ns_per_m", "sleeve_damping", 1, 0.0, 1e4, doc="c_x [EST]"),
    Field("sleeve.cone_contact_mm", "cone_contact", 1e-3, 0.1, 20, doc="X₀ [EST]"),
    Field("sleeve.hub_contact_mm", "hub_contact", 1e-3, 0.2, 30, doc="X_C [CALIB]"),
    Field("sleeve.full_travel_mm", "full_travel", 1e-3, 0.5, 40, doc="X_full [CALIB: moves with X_C]"),
    Field("sleeve.end_stop_stiffness_N_per_m", "stop_stiffness", 1, 1e5, 1e10, doc="[CODE Modelica_TDL]"),
    Field("sleeve.end_stop_damping_Ns_per_m", "stop_damping", 1, 0.0, 1e6, doc="[EST]"),
    Field("detent.peak_force_N", "detent_peak", 1, 0.0, 1000, doc="[EST]"),
    Field("detent.notch_width_mm", "detent_width", 1e-3, 0.1, 10, doc="force peaks at half the width [EST]"),
    Field("detent.friction_N", "detent_friction", 1, 0.0, 200, doc="[CODE Modelica_TDL]"),
    # hydraulics, eqs. (9)-(11)
    Field("hydraulics.supply_bar", "supply_pressure", BAR, 1, 200, doc="P_IN [CALIB]"),
    Field("hydraulics.exhaust_bar", "exhaust_pressure", BAR, -0.5, 5, doc="P_EX, gauge [EST]"),
    Field(
        "hydraulics.solenoid_time_constant_ms", "solenoid_tau", 1e-3, 0.05, 100, doc="τ, switching on [CALIB]"
    ),
    Field(
        "hydraulics.solenoid_release_time_constant_ms",
        "solenoid_release_tau",
        1e-3,
        0.0,
        100,
        doc="τ_off, switching off; 0 = eq. (9)'s instantaneous P_EX [EST]",
    ),
    Field(
        "hydraulics.override_inputs",
        "override_inputs",
        1,
        0,
        3,
        "choice",
        OVERRIDE_INPUTS,
        doc="while the idle solenoid overrides an unfinished engagement: eq. (9) lags (solenoid), ideal "
        "steps of P_S (ideal-valve) or of the cylinder pressures (ideal-cylinder), paper §2.2; or ideal "
        "steps of P_S for the push-back only, eq. (9) lags when the active side is applied again "
        "(ideal-push-back, Fig. 9)",
    ),
    Field("hydraulics.orifice_active_mm", "orifice_active", 1e-3, 0.1, 20, doc="D_CV1 [CALIB]"),
    Field("hydraulics.orifice_idle_mm", "orifice_idle", 1e-3, 0.1, 20, doc="D_CV2 [CALIB: = D_CV1]"),
    Field("hydraulics.bore_mm", "bore", 1e-3, 2, 200, doc="D_S; A_S = πD_S²/4 [EST]"),
    Field("hydraulics.dead_volume_cm3", "dead_volume", 1e-6, 0.01, 1000, doc="[EST]"),
    Field(
        "hydraulics.bulk_modulus_GPa",
        "bulk_modulus",
        1e9,
        0.05,
        3.0,
        doc="β of the oil with the cylinder's and lines' compliance, without air [EST]",
    ),
    Field(
        "hydraulics.air_fraction_pct",
        "air_fraction",
        0.01,
        0.0,
        10.0,
        doc="entrained air, % of the oil's volume at atmospheric pressure (isothermal) [EST]",
    ),
    Field("hydraulics.discharge_coefficient", "discharge_coefficient", 1, 0.1, 1.0, doc="C_D [PAGE]"),
    Field("hydraulics.seal_clearance_um", "seal_clearance", 1e-6, 0.0, 100, doc="C_RS [EST]"),
    Field("hydraulics.oil_density_kg_m3", "oil_density", 1, 500, 1200, doc="ρ [EST]"),
    Field("hydraulics.sqrt_regularisation_bar", "sqrt_regularisation", BAR, 1e-6, 0.5, doc="numerics"),
    Field(
        "actuator.ideal_force_N",
        "ideal_force",
        1,
        0.0,
        1e5,
        doc="0 = hydraulic actuator; >0 = ideal constant force while a solenoid is on (test rig)",
    ),
    # drag, eqs. (7), (8)
    Field("drag.clutch", "clutch_wet", 1, 0, 1, "choice", CLUTCH_TYPES, doc="eq. 7 (wet) or eq. 8 (dry)"),
    Field("drag.gear_group_Nm", "drag_gear_group", 1, 0.0, 50, doc="T_W+T_F+T_B,G at the gear [EST]"),
    Field("drag.shaft_group_Nm", "drag_shaft_group", 1, 0.0, 50, doc="T_SH+T_B,S at the input shaft [EST]"),
    Field(
        "drag.clutch_viscous_Nms_per_rad",
        "drag_clutch_viscous",
        1,
        0.0,
        5,
        doc="c_CL at the input shaft, wet only, at the reference temperature [CALIB]",
    ),
    Field(
        "drag.clutch_viscosity_exponent",
        "clutch_viscosity_exponent",
        1,
        0.0,
        1.0,
        doc="n of c_CL ∝ μ_oil^n: the open pack's drag grows less than the viscosity (film breakup) [EST]",
    ),
    Field("drag.sign_regularisation_rad_s", "drag_sign_regularisation", 1, 1e-6, 10, doc="numerics"),
    # excitation tool, eqs. (12), (13)
    Field(
        "excitation.fitted",
        "tool_fitted",
        1,
        0,
        2,
        "auto",
        doc='tool present in the gearbox; "auto": for the excitation-trigger strategy only',
    ),
    Field("excitation.stiffness_Nm_per_rad", "tool_stiffness", 1, 1.0, 1e6, doc="K_C [SEED Table 1]"),
    Field(
        "excitation.inertia_initial_kg_m2", "tool_inertia_initial", 1, 1e-7, 1.0, doc="I_C0 [SEED Table 1]"
    ),
    Field(
        "excitation.inertia_final_kg_m2", "tool_inertia_final", 1, 1e-7, 10.0, doc="I_C0+ΔI [SEED Table 1]"
    ),
    Field("excitation.reduction_ratio", "tool_ratio", 1, 0.05, 20, doc="γ of the tool's gear pair [EST]"),
    Field("excitation.pinion_inertia_kg_m2", "tool_pinion_inertia", 1, 0.0, 1.0, doc="I_P [EST]"),
    Field(
        "excitation.step_continuity",
        "tool_step_mode",
        1,
        0,
        2,
        "choice",
        TOOL_STEP_CONTINUITY,
        doc="eq. (13) step: ΔI joins turning with the gear, momentum kept (gear); θ̇_C continuous "
        "(velocity); or ΔI joins at rest relative to the hub (momentum) [EST]",
    ),
    # numerics
    Field("numerics.step_us", "step", 1e-6, 0.05, 100, doc="plant integration step"),
    Field("numerics.trace_interval_us", "trace_interval", 1e-6, 1, 10000, doc="trace sampling"),
)

#: every parameter by its TOML key ("section.name")
FIELDS: dict[str, Field] = {f.key: f for f in SCHEMA}


class PlantParams(NamedTuple):
    """Plant parameters in SI units, as the compiled plant step takes them: one field per :data:`SCHEMA` entry
    (its TOML key beside it; unit, range and source there), then the derived geometry."""

    target_ratio: float  # gear.target_ratio
    gear_inertia: float  # gear.reflected_inertia_kg_m2
    output_speed: float  # speeds.output_shaft_rpm
    upshift_ratio: float  # speeds.upshift_engaged_ratio
    downshift_ratio: float  # speeds.downshift_engaged_ratio
    cone_count: float  # cone.count
    cone_radius: float  # cone.mean_radius_mm
    cone_angle: float  # cone.angle_deg
    cone_friction: float  # cone.friction_dynamic
    cone_friction_static: float  # cone.friction_static
    cone_band_semi_width: float  # cone.band_semi_width_mm
    film_min: float  # cone.film_min_um
    oil_viscosity: float  # oil.viscosity_Pa_s
    oil_temperature: float  # oil.temperature_C, °C
    oil_reference_temperature: float  # oil.reference_temperature_C, °C
    oil_nu40: float  # oil.kinematic_viscosity_40C_mm2_s (a ratio of two is all the law uses)
    oil_nu100: float  # oil.kinematic_viscosity_100C_mm2_s
    chamfer_radius: float  # chamfer.pitch_radius_mm
    chamfer_angle: float  # chamfer.angle_deg
    chamfer_friction: float  # chamfer.friction
    chamfer_count: float  # chamfer.count
    ring_rotation_fraction: float  # chamfer.ring_rotation_fraction
    hub_half_width_fraction: float  # chamfer.hub_half_width_fraction
    tip_land: float  # chamfer.tip_land_mm
    tip_land_friction: float  # chamfer.tip_land_friction
    contact_stiffness: float  # chamfer.contact_stiffness_N_per_m
    contact_damping: float  # chamfer.contact_damping_Ns_per_m
    unblocking_option: float  # ring.unblocking
    sleeve_mass: float  # sleeve.mass_kg
    sleeve_damping: float  # sleeve.damping_Ns_per_m
    cone_contact: float  # sleeve.cone_contact_mm
    hub_contact: float  # sleeve.hub_contact_mm
    full_travel: float  # sleeve.full_travel_mm
    stop_stiffness: float  # sleeve.end_stop_stiffness_N_per_m
    stop_damping: float  # sleeve.end_stop_damping_Ns_per_m
    detent_peak: float  # detent.peak_force_N
    detent_width: float  # detent.notch_width_mm
    detent_friction: float  # detent.friction_N
    supply_pressure: float  # hydraulics.supply_bar
    exhaust_pressure: float  # hydraulics.exhaust_bar
    solenoid_tau: float  # hydraulics.solenoid_time_constant_ms
    solenoid_release_tau: float  # hydraulics.solenoid_release_time_constant_ms
    override_inputs: float  # hydraulics.override_inputs
    orifice_active: float  # hydraulics.orifice_active_mm
    orifice_idle: float  # hydraulics.orifice_idle_mm
    bore: float  # hydraulics.bore_mm
    dead_volume: float  # hydraulics.dead_volume_cm3
    bulk_modulus: float  # hydraulics.bulk_modulus_GPa
    air_fraction: float  # hydraulics.air_fraction_pct
    discharge_coefficient: float  # hydraulics.discharge_coefficient
    seal_clearance: float  # hydraulics.seal_clearance_um
    oil_density: float  # hydraulics.oil_density_kg_m3
    sqrt_regularisation: float  # hydraulics.sqrt_regularisation_bar
    ideal_force: float  # actuator.ideal_force_N
    clutch_wet: float  # drag.clutch
    drag_gear_group: float  # drag.gear_group_Nm
    drag_shaft_group: float  # drag.shaft_group_Nm
    drag_clutch_viscous: float  # drag.clutch_viscous_Nms_per_rad
    clutch_viscosity_exponent: float  # drag.clutch_viscosity_exponent
    drag_sign_regularisation: float  # drag.sign_regularisation_rad_s
    tool_fitted: float  # excitation.fitted
    tool_stiffness: float  # excitation.stiffness_Nm_per_rad
    tool_inertia_initial: float  # excitation.inertia_initial_kg_m2
    tool_inertia_final: float  # excitation.inertia_final_kg_m2
    tool_ratio: float  # excitation.reduction_ratio
    tool_pinion_inertia: float  # excitation.pinion_inertia_kg_m2
    tool_step_mode: float  # excitation.step_continuity
    step: float  # numerics.step_us
    trace_interval: float  # numerics.trace_interval_us
    # derived, computed once by build()
    chamfer_pitch: float  # δ = 2π/N_C, rad
    ring_rotation: float  # Δθ_r, rad
    ring_chamfer_length: float  # L_r = R_I Δθ_r cot β, m
    hub_half_width: float  # ψ_c, rad
    tip_half_angle: float  # ψ_tip = tip land / R_I, rad
    hub_chamfer_length: float  # L_c = R_I (ψ_c − ψ_tip) cot β, m
    piston_area: float  # A_S = π D_S²/4, m²
    orifice_active_area: float  # m²
    orifice_idle_area: float  # m²
    film_viscosity: float  # μ_oil at the oil's temperature, Pa·s (the cones' film)
    clutch_drag_coefficient: float  # c_CL at the oil's temperature, N·m·s/rad


#: the derived fields (computed by :func:`build`, not in the files)
DERIVED = PlantParams._fields[len(SCHEMA) :]
if PlantParams._fields[: len(SCHEMA)] != tuple(f.attr for f in SCHEMA):  # one list of fields, in one order
    raise LayoutError("plant.params: PlantParams' fields do not follow SCHEMA")
