"""Plant parameter sets: TOML files with units in the key names, validated on load, converted to SI.

A parameter file is a TOML document of sections (``[cone]``, ``[hydraulics]``, …). Every key is
declared once in :data:`SCHEMA` with its unit, the factor that converts it to SI and the physically
plausible range; an unknown key, a wrong type or a value outside that range is an error that names
the file and the key. ``--set section.key=value`` overrides are validated the same way.

The loaded set is a :class:`PlantParams` named tuple of SI floats (the compiled plant step takes it
as it is), with derived geometry (chamfer pitch δ, ring chamfer length, …) computed here, once.
"""

from __future__ import annotations

import functools
import math
import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Iterable, NamedTuple

from plant.excitation import natural_frequency

DEG = math.pi / 180.0
BAR = 1e5


class ParamError(ValueError):
    """A parameter file or override that cannot be used; the message names the file and key."""


@dataclass(frozen=True)
class Field:
    key: str  # "section.name" as written in TOML
    attr: str  # PlantParams attribute (SI)
    factor: float  # TOML value × factor = SI value
    lo: float  # plausible range, in the TOML unit
    hi: float
    kind: str = "float"  # float | int | bool | choice
    choices: tuple = ()
    doc: str = ""


SCHEMA: tuple[Field, ...] = (
    # gear and shafts
    Field("gear.target_ratio", "target_ratio", 1, 0.3, 6, doc="γ₄, ratio of the target gear [SEED T2]"),
    Field("gear.reflected_inertia_kg_m2", "gear_inertia", 1, 1e-5, 1.0, doc="I_FW, reflected to the gear [SEED T2]"),
    Field("speeds.output_shaft_rpm", "output_speed", 2 * math.pi / 60, 10, 12000, doc="ω_H, hub speed"),
    Field("speeds.upshift_engaged_ratio", "upshift_ratio", 1, 0.3, 6, doc="γ₃ (3rd engaged) [CALIB]"),
    Field("speeds.downshift_engaged_ratio", "downshift_ratio", 1, 0.3, 6, doc="γ₅ (5th engaged) [CALIB]"),
    # cone clutch, eq. (1)
    Field("cone.count", "cone_count", 1, 1, 4, "int", doc="n_c, friction cones"),
    Field("cone.mean_radius_mm", "cone_radius", 1e-3, 5, 200, doc="R_C [SEED T2]"),
    Field("cone.angle_deg", "cone_angle", DEG, 2, 30, doc="α [SEED T2]"),
    Field("cone.friction_dynamic", "cone_friction", 1, 0.01, 0.6, doc="μ_C [SEED T2]"),
    Field("cone.friction_static", "cone_friction_static", 1, 0.01, 0.8, doc="μ_C,S [EST]"),
    Field("cone.band_semi_width_mm", "cone_band_semi_width", 1e-3, 0.5, 30, doc="b [EST]"),
    Field("cone.film_min_um", "film_min", 1e-6, 1, 500, doc="h_min [EST]"),
    Field("oil.viscosity_Pa_s", "oil_viscosity", 1, 1e-4, 1.0, doc="μ_oil [EST]"),
    # chamfers, eqs. (2), (3)
    Field("chamfer.pitch_radius_mm", "chamfer_radius", 1e-3, 5, 300, doc="R_I [SEED T2]"),
    Field("chamfer.angle_deg", "chamfer_angle", DEG, 30, 85, doc="β from the shaft axis [SEED T2]"),
    Field("chamfer.friction", "chamfer_friction", 1, 0.0, 0.4, doc="μ_I [SEED T2]"),
    Field("chamfer.count", "chamfer_count", 1, 8, 200, "int", doc="N_C [EST]"),
    Field("chamfer.ring_rotation_fraction", "ring_rotation_fraction", 1, 0.02, 0.5, doc="Δθ_r/δ [EST]"),
    Field("chamfer.hub_half_width_fraction", "hub_half_width_fraction", 1, 0.05, 0.5, doc="ψ_c/δ [EST]"),
    Field("chamfer.tip_land_mm", "tip_land", 1e-3, 0.0, 2.0, doc="flat tip land, tip-on-tip [EST]"),
    Field("chamfer.contact_stiffness_N_per_m", "contact_stiffness", 1, 1e5, 1e10, doc="penalty [EST]"),
    Field("chamfer.contact_damping_Ns_per_m", "contact_damping", 1, 0.0, 1e6, doc="penalty [EST]"),
    Field("ring.unblocking", "unblocking_option", 1, 0, 1, "choice", ("A", "B"),
          doc="model-notes §1.9.4: A ring alone turns back, B ring and gear together"),
    # sleeve
    Field("sleeve.mass_kg", "sleeve_mass", 1, 0.05, 10, doc="m_s, sleeve+fork+rail+piston [EST]"),
    Field("sleeve.damping_Ns_per_m", "sleeve_damping", 1, 0.0, 1e4, doc="c_x [EST]"),
    Field("sleeve.cone_contact_mm", "cone_contact", 1e-3, 0.1, 20, doc="X₀ [EST]"),
    Field("sleeve.hub_contact_mm", "hub_contact", 1e-3, 0.2, 30, doc="X_C [EST]"),
    Field("sleeve.full_travel_mm", "full_travel", 1e-3, 0.5, 40, doc="X_full [EST]"),
    Field("sleeve.end_stop_stiffness_N_per_m", "stop_stiffness", 1, 1e5, 1e10, doc="[CODE Modelica_TDL]"),
    Field("sleeve.end_stop_damping_Ns_per_m", "stop_damping", 1, 0.0, 1e6, doc="[EST]"),
    Field("detent.peak_force_N", "detent_peak", 1, 0.0, 1000, doc="[EST]"),
    Field("detent.notch_width_mm", "detent_width", 1e-3, 0.1, 10, doc="force peaks at half the width [EST]"),
    Field("detent.friction_N", "detent_friction", 1, 0.0, 200, doc="[CODE Modelica_TDL]"),
    # hydraulics, eqs. (9)-(11)
    Field("hydraulics.supply_bar", "supply_pressure", BAR, 1, 200, doc="P_IN [CALIB]"),
    Field("hydraulics.exhaust_bar", "exhaust_pressure", BAR, -0.5, 5, doc="P_EX, gauge [EST]"),
    Field("hydraulics.solenoid_time_constant_ms", "solenoid_tau", 1e-3, 0.05, 100, doc="τ, switching on [EST]"),
    Field("hydraulics.solenoid_release_time_constant_ms", "solenoid_release_tau", 1e-3, 0.0, 100,
          doc="τ_off, switching off; 0 = eq. (9)'s instantaneous P_EX [EST]"),
    Field("hydraulics.override_inputs", "override_inputs", 1, 0, 2, "choice", ("solenoid", "ideal-valve", "ideal-cylinder"),
          doc="while the idle solenoid overrides an unfinished engagement: eq. (9) lags (solenoid), ideal "
              "steps of P_S (ideal-valve) or of the cylinder pressures (ideal-cylinder), paper §2.2"),
    Field("hydraulics.orifice_active_mm", "orifice_active", 1e-3, 0.1, 20, doc="D_CV1 [CALIB]"),
    Field("hydraulics.orifice_idle_mm", "orifice_idle", 1e-3, 0.1, 20, doc="D_CV2 [CALIB]"),
    Field("hydraulics.bore_mm", "bore", 1e-3, 2, 200, doc="D_S; A_S = πD_S²/4 [CALIB]"),
    Field("hydraulics.dead_volume_cm3", "dead_volume", 1e-6, 0.01, 1000, doc="[EST]"),
    Field("hydraulics.bulk_modulus_GPa", "bulk_modulus", 1e9, 0.05, 3.0, doc="β, effective [EST]"),
    Field("hydraulics.discharge_coefficient", "discharge_coefficient", 1, 0.1, 1.0, doc="C_D [PAGE]"),
    Field("hydraulics.seal_clearance_um", "seal_clearance", 1e-6, 0.0, 100, doc="C_RS [EST]"),
    Field("hydraulics.oil_density_kg_m3", "oil_density", 1, 500, 1200, doc="ρ [EST]"),
    Field("hydraulics.sqrt_regularisation_bar", "sqrt_regularisation", BAR, 1e-6, 0.5, doc="numerics"),
    Field("actuator.ideal_force_N", "ideal_force", 1, 0.0, 1e5,
          doc="0 = hydraulic actuator; >0 = ideal constant force while a solenoid is on (test rig)"),
    # drag, eqs. (7), (8)
    Field("drag.clutch", "clutch_wet", 1, 0, 1, "choice", ("dry", "wet"), doc="eq. 7 (wet) or eq. 8 (dry)"),
    Field("drag.gear_group_Nm", "drag_gear_group", 1, 0.0, 50, doc="T_W+T_F+T_B,G at the gear [EST]"),
    Field("drag.shaft_group_Nm", "drag_shaft_group", 1, 0.0, 50, doc="T_SH+T_B,S at the input shaft [EST]"),
    Field("drag.clutch_viscous_Nms_per_rad", "drag_clutch_viscous", 1, 0.0, 5,
          doc="c_CL at the input shaft, wet only [CALIB]"),
    Field("drag.sign_regularisation_rad_s", "drag_sign_regularisation", 1, 1e-6, 10, doc="numerics"),
    # excitation tool, eqs. (12), (13)
    Field("excitation.fitted", "tool_fitted", 1, 0, 1, "bool", doc="tool present in the gearbox"),
    Field("excitation.stiffness_Nm_per_rad", "tool_stiffness", 1, 1.0, 1e6, doc="K_C [SEED Table 1]"),
    Field("excitation.inertia_initial_kg_m2", "tool_inertia_initial", 1, 1e-7, 1.0, doc="I_C0 [SEED Table 1]"),
    Field("excitation.inertia_final_kg_m2", "tool_inertia_final", 1, 1e-7, 10.0, doc="I_C0+ΔI [SEED Table 1]"),
    Field("excitation.reduction_ratio", "tool_ratio", 1, 0.05, 20, doc="γ of the tool's gear pair [EST]"),
    Field("excitation.pinion_inertia_kg_m2", "tool_pinion_inertia", 1, 0.0, 1.0, doc="I_P [EST]"),
    Field("excitation.step_continuity", "tool_step_momentum", 1, 0, 1, "choice", ("velocity", "momentum"),
          doc="eq. (13) step: θ̇_C continuous, or ΔI joins at rest relative to the hub (momentum) [EST]"),
    # numerics
    Field("numerics.step_us", "step", 1e-6, 0.05, 100, doc="plant integration step"),
    Field("numerics.trace_interval_us", "trace_interval", 1e-6, 1, 10000, doc="trace sampling"),
)

_BY_KEY = {f.key: f for f in SCHEMA}

_DERIVED = (
    "chamfer_pitch",  # δ = 2π/N_C, rad
    "ring_rotation",  # Δθ_r, rad
    "ring_chamfer_length",  # L_r = R_I Δθ_r cot β, m
    "hub_half_width",  # ψ_c, rad
    "tip_half_angle",  # ψ_tip = tip land / R_I, rad
    "hub_chamfer_length",  # L_c = R_I (ψ_c − ψ_tip) cot β, m
    "piston_area",  # A_S = π D_S²/4, m²
    "orifice_active_area",
    "orifice_idle_area",
)

PlantParams = NamedTuple(
    "PlantParams", [(f.attr, float) for f in SCHEMA] + [(name, float) for name in _DERIVED]
)
PlantParams.__doc__ = "Plant parameters in SI units (see plant.params.SCHEMA for the TOML keys)."

PARAM_DIR = Path(str(resources.files("plant") / "params"))
CLUTCH_FILES = {"wet": PARAM_DIR / "wet_4th.toml", "dry": PARAM_DIR / "dry_4th.toml"}


def _coerce(field: Field, value, where: str) -> float:
    """Check one TOML value against its schema field; return it in the TOML unit as float."""
    if field.kind == "choice":
        if value not in field.choices:
            raise ParamError(f"{where}: {field.key} = {value!r}: must be one of {', '.join(field.choices)}")
        return float(field.choices.index(value))
    if field.kind == "bool":
        if not isinstance(value, bool):
            raise ParamError(f"{where}: {field.key} = {value!r}: must be true or false")
        return float(value)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParamError(f"{where}: {field.key} = {value!r}: must be a number")
    if field.kind == "int" and float(value) != int(value):
        raise ParamError(f"{where}: {field.key} = {value!r}: must be a whole number")
    v = float(value)
    if not math.isfinite(v) or not (field.lo <= v <= field.hi):
        raise ParamError(f"{where}: {field.key} = {value!r}: outside the plausible range [{field.lo:g}, {field.hi:g}]")
    return v


def _flatten(doc: dict, where: str) -> dict:
    flat = {}
    for section, body in doc.items():
        if not isinstance(body, dict):
            raise ParamError(f"{where}: {section!r}: expected a [section] of keys")
        for name, value in body.items():
            key = f"{section}.{name}"
            if key not in _BY_KEY:
                raise ParamError(f"{where}: unknown key {key!r}")
            flat[key] = value
    return flat


def parse_override(text: str) -> tuple[str, object]:
    """Parse one ``--set section.key=value`` into (key, TOML value)."""
    if "=" not in text:
        raise ParamError(f"--set {text!r}: expected section.key=value")
    key, raw = (part.strip() for part in text.split("=", 1))
    if key not in _BY_KEY:
        raise ParamError(f"--set {text!r}: unknown key {key!r}")
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw  # bare words such as B or wet
    return key, value


def load_params(path: str | Path | None = None, overrides: Iterable[str] = (), clutch: str | None = None) -> PlantParams:
    """Load a parameter file (default: the embedded set for ``clutch``), apply ``--set`` overrides.

    Raises :class:`ParamError` with a one-line message naming the file and key.
    """
    if path is None:
        clutch = clutch or "wet"
        if clutch not in CLUTCH_FILES:
            raise ParamError(f"--clutch {clutch!r}: must be wet or dry")
        path = CLUTCH_FILES[clutch]
    path = Path(path)
    try:
        stat = path.stat()
    except FileNotFoundError:
        raise ParamError(f"{path}: parameter file not found") from None
    except OSError as exc:
        raise ParamError(f"{path}: cannot read: {exc.strerror}") from None
    values = dict(_file_values(str(path), stat.st_mtime_ns, stat.st_size))
    for text_override in overrides:
        key, raw = parse_override(text_override)
        values[key] = _coerce(_BY_KEY[key], raw, f"--set {text_override}")
    return build(values, str(path))


@functools.lru_cache(maxsize=32)
def _file_values(path: str, mtime_ns: int, size: int) -> dict:
    """A parameter file read and validated (TOML units), cached while the file is unchanged: a sweep loads
    the same file for every engagement. Callers copy before changing it."""
    try:
        text = Path(path).read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ParamError(f"{path}: parameter file not found") from None
    except OSError as exc:
        raise ParamError(f"{path}: cannot read: {exc.strerror}") from None
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ParamError(f"{path}: TOML syntax error: {exc}") from None
    flat = _flatten(doc, path)
    missing = [f.key for f in SCHEMA if f.key not in flat]
    if missing:
        raise ParamError(f"{path}: missing key {missing[0]!r}" + (f" (and {len(missing) - 1} more)" if len(missing) > 1 else ""))
    return {key: _coerce(_BY_KEY[key], val, path) for key, val in flat.items()}


def build(values: dict, where: str = "parameters") -> PlantParams:
    """Convert validated TOML-unit values to SI, derive the geometry, check cross-constraints."""
    si = {f.attr: values[f.key] * f.factor for f in SCHEMA}
    chamfer_pitch = 2 * math.pi / si["chamfer_count"]
    ring_rotation = si["ring_rotation_fraction"] * chamfer_pitch
    hub_half_width = si["hub_half_width_fraction"] * chamfer_pitch
    tip_half_angle = si["tip_land"] / si["chamfer_radius"]
    cot_beta = 1.0 / math.tan(si["chamfer_angle"])
    derived = dict(
        chamfer_pitch=chamfer_pitch,
        ring_rotation=ring_rotation,
        ring_chamfer_length=si["chamfer_radius"] * ring_rotation * cot_beta,
        hub_half_width=hub_half_width,
        tip_half_angle=tip_half_angle,
        hub_chamfer_length=si["chamfer_radius"] * (hub_half_width - tip_half_angle) * cot_beta,
        piston_area=math.pi * si["bore"] ** 2 / 4,
        orifice_active_area=math.pi * si["orifice_active"] ** 2 / 4,
        orifice_idle_area=math.pi * si["orifice_idle"] ** 2 / 4,
    )
    p = PlantParams(**si, **derived)
    # cross-field physics: travel order, tooth geometry, static ≥ dynamic friction
    if not (0 < p.cone_contact + p.ring_chamfer_length < p.hub_contact < p.hub_contact + p.hub_chamfer_length < p.full_travel):
        raise ParamError(
            f"{where}: sleeve travel must satisfy cone_contact + ring chamfer ({p.ring_chamfer_length * 1e3:.2f} mm) "
            f"< hub_contact < hub_contact + hub chamfer ({p.hub_chamfer_length * 1e3:.2f} mm) < full_travel"
        )
    if p.tip_half_angle >= p.hub_half_width:
        raise ParamError(f"{where}: chamfer.tip_land_mm is wider than the hub chamfer")
    if p.cone_friction_static < p.cone_friction:
        raise ParamError(f"{where}: cone.friction_static must be ≥ cone.friction_dynamic")
    if p.tool_inertia_final < p.tool_inertia_initial:
        raise ParamError(f"{where}: excitation.inertia_final_kg_m2 must be ≥ inertia_initial_kg_m2")
    if p.clutch_wet == 0.0 and p.drag_clutch_viscous != 0.0:
        raise ParamError(f"{where}: drag.clutch_viscous_Nms_per_rad must be 0 for a dry clutch (eq. 8)")
    if p.trace_interval < p.step:
        raise ParamError(f"{where}: numerics.trace_interval_us must be ≥ numerics.step_us")
    if p.tool_fitted > 0.5:
        # the tool's fastest swing (I_C0 on K_C, eq. 12) must be resolved: ω·dt < 0.5, ≥ 12 steps a period
        omega = 2.0 * math.pi * natural_frequency(p.tool_stiffness, p.tool_inertia_initial, p.gear_inertia,
                                                  p.tool_ratio, p.tool_pinion_inertia)
        if omega * p.step >= 0.5:
            raise ParamError(
                f"{where}: excitation.stiffness_Nm_per_rad on inertia_initial_kg_m2 swings at "
                f"{omega / (2 * math.pi):.4g} Hz, too fast for numerics.step_us = {p.step * 1e6:g} "
                f"(needs ω·dt < 0.5; now {omega * p.step:.3g}): raise the inertia or lower the step")
    return p


def clutch_name(p: PlantParams) -> str:
    return "wet" if p.clutch_wet else "dry"

