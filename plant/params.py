"""Plant parameter sets: TOML files with units in the key names, validated on load, converted to SI.

A parameter file is a TOML document of sections (``[cone]``, ``[hydraulics]``, …). Every key is
declared once in :data:`SCHEMA` with its unit, the factor that converts it to SI and the physically
plausible range; an unknown key, a wrong type or a value outside that range is an error that names
the file and the key. Overrides — a mapping of key → value, e.g. from ``--set section.key=value`` — are
validated the same way.

The loaded set is a :class:`PlantParams` named tuple of SI floats (the compiled plant step takes it
as it is), with derived geometry (chamfer pitch δ, ring chamfer length, …) computed here, once.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping
from pathlib import Path

from dctsim.ground.errors import ParamError
from dctsim.ground.inputs import read_toml
from dctsim.plant.physics.excitation import natural_frequency
from dctsim.plant.schema import (
    CLUTCH_TYPES,
    DERIVED,
    FIELDS,
    OVERRIDE_INPUTS,
    SCHEMA,
    TOOL_AUTO,
    TOOL_STEP_CONTINUITY,
    UNBLOCKING_OPTIONS,
    Field,
    PlantParams,
    Value,
)

#: the schema's names, re-exported: most users of a parameter set import them from here
__all__ = [
    "CLUTCH_FILES",
    "CLUTCH_TYPES",
    "DERIVED",
    "FIELDS",
    "OVERRIDE_INPUTS",
    "PARAM_SETS",
    "SCHEMA",
    "TOOL_STEP_CONTINUITY",
    "UNBLOCKING_OPTIONS",
    "Field",
    "ParamError",
    "PlantParams",
    "Value",
    "build",
    "clutch_name",
    "fit_tool_for",
    "load_params",
]


PARAM_DIR = Path(__file__).with_name("params")
CLUTCH_FILES = {"wet": PARAM_DIR / "wet_4th.toml", "dry": PARAM_DIR / "dry_4th.toml"}
#: the embedded parameter sets, each a file per clutch: ``shipped`` keeps the paper's clutch-pack drag;
#: ``table3-fit`` is the open-loop fit with that drag freed below the paper's §4.3 — an alternative that
#: contradicts the paper, never the default (docs/table3.md)
PARAM_SETS = {
    "shipped": CLUTCH_FILES,
    "table3-fit": {c: PARAM_DIR / f"{c}_4th_table3_fit.toml" for c in ("wet", "dry")},
}


def _coerce(field: Field, value, where: str) -> float:
    """Check one TOML value against its schema field; return it in the TOML unit as float."""
    if field.kind == "choice":
        if value not in field.choices:
            raise ParamError(f"{where}: {field.key} = {value!r}: must be one of {', '.join(field.choices)}")
        return float(field.choices.index(value))
    if field.kind == "bool" or field.kind == "auto":
        if field.kind == "auto" and value == "auto":
            return TOOL_AUTO
        if not isinstance(value, bool):
            choices = 'true, false or "auto"' if field.kind == "auto" else "true or false"
            raise ParamError(f"{where}: {field.key} = {value!r}: must be {choices}")
        return float(value)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParamError(f"{where}: {field.key} = {value!r}: must be a number")
    v = float(value)
    if field.kind == "int" and math.isfinite(v) and v != int(v):
        raise ParamError(f"{where}: {field.key} = {value!r}: must be a whole number")
    if not math.isfinite(v) or not (field.lo <= v <= field.hi):
        raise ParamError(
            f"{where}: {field.key} = {value!r}: outside the plausible range [{field.lo:g}, {field.hi:g}]"
        )
    return v


def _flatten(doc: dict, where: str) -> dict:
    flat = {}
    for section, body in doc.items():
        if not isinstance(body, dict):
            raise ParamError(f"{where}: {section!r}: expected a [section] of keys")
        for name, value in body.items():
            key = f"{section}.{name}"
            if key not in FIELDS:
                raise ParamError(f"{where}: unknown key {key!r}")
            flat[key] = value
    return flat


def load_params(
    path: str | Path | None = None,
    overrides: Mapping[str, Value] | None = None,
    clutch: str | None = None,
    *,
    source: str = "override",
) -> PlantParams:
    """Load a parameter file (default: the embedded set for ``clutch``) and apply ``overrides``, a mapping of
    TOML key → value in the key's unit (``{"hydraulics.supply_bar": 16}``), validated like the file.

    Raises :class:`ParamError` with a one-line message naming the file and key (``source`` names where the
    overrides came from, e.g. ``--set``).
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
    for key, raw in (overrides or {}).items():
        if key not in FIELDS:
            raise ParamError(f"{source} {key}={raw}: unknown key {key!r}")
        values[key] = _coerce(FIELDS[key], raw, f"{source} {key}={raw}")
    return build(values, str(path))


@functools.lru_cache(maxsize=32)
def _file_values(path: str, mtime_ns: int, size: int) -> dict:
    """A parameter file read and validated (TOML units), cached while the file is unchanged: a sweep loads
    the same file for every engagement. Callers copy before changing it."""
    doc = read_toml(path, ParamError, "parameter")
    flat = _flatten(doc, path)
    missing = [f.key for f in SCHEMA if f.key not in flat]
    if missing:
        raise ParamError(
            f"{path}: missing key {missing[0]!r}"
            + (f" (and {len(missing) - 1} more)" if len(missing) > 1 else "")
        )
    return {key: _coerce(FIELDS[key], val, path) for key, val in flat.items()}


def kinematic_viscosity(temperature_c: float, nu40: float, nu100: float) -> float:
    """ν of a mineral or synthetic lubricant at ``temperature_c`` (°C), mm²/s, through its ν at 40 and
    100 °C — the Walther equation of ASTM D341: log₁₀ log₁₀(ν + 0.7) = A − B·log₁₀ T, T in K."""
    t40, t100 = math.log10(313.15), math.log10(373.15)
    w40, w100 = math.log10(math.log10(nu40 + 0.7)), math.log10(math.log10(nu100 + 0.7))
    slope = (w40 - w100) / (t100 - t40)  # B
    w = w40 - slope * (math.log10(temperature_c + 273.15) - t40)
    return float(10.0 ** (10.0**w) - 0.7)


def _at_temperature(si: dict) -> dict:
    """The cones' film viscosity and the clutch pack's drag coefficient at the oil's temperature:
    μ(T) = μ_ref·ν(T)/ν(T_ref) (ASTM D341's law; the density's few % over the range neglected), the cone
    film's torque ∝ μ (laminar shear, :func:`~plant.physics.cone.viscous_cone_torque`), and
    c_CL(T) = c_CL,ref·(μ/μ_ref)ⁿ."""
    nu = [
        kinematic_viscosity(t, si["oil_nu40"], si["oil_nu100"])
        for t in (si["oil_temperature"], si["oil_reference_temperature"])
    ]
    ratio = nu[0] / nu[1]
    return {
        "film_viscosity": si["oil_viscosity"] * ratio,
        "clutch_drag_coefficient": si["drag_clutch_viscous"] * ratio ** si["clutch_viscosity_exponent"],
    }


def build(values: dict, where: str = "parameters") -> PlantParams:
    """Convert validated TOML-unit values to SI, derive the geometry, check cross-constraints."""
    si = {f.attr: values[f.key] * f.factor for f in SCHEMA}
    chamfer_pitch = 2 * math.pi / si["chamfer_count"]
    ring_rotation = si["ring_rotation_fraction"] * chamfer_pitch
    hub_half_width = si["hub_half_width_fraction"] * chamfer_pitch
    tip_half_angle = si["tip_land"] / si["chamfer_radius"]
    cot_beta = 1.0 / math.tan(si["chamfer_angle"])
    derived = {
        "chamfer_pitch": chamfer_pitch,
        "ring_rotation": ring_rotation,
        "ring_chamfer_length": si["chamfer_radius"] * ring_rotation * cot_beta,
        "hub_half_width": hub_half_width,
        "tip_half_angle": tip_half_angle,
        "hub_chamfer_length": si["chamfer_radius"] * (hub_half_width - tip_half_angle) * cot_beta,
        "piston_area": math.pi * si["bore"] ** 2 / 4,
        "orifice_active_area": math.pi * si["orifice_active"] ** 2 / 4,
        "orifice_idle_area": math.pi * si["orifice_idle"] ** 2 / 4,
        **_at_temperature(si),
    }
    p = PlantParams(**si, **derived)
    # cross-field physics: travel order, tooth geometry, static ≥ dynamic friction
    if not (
        0
        < p.cone_contact + p.ring_chamfer_length
        < p.hub_contact
        < p.hub_contact + p.hub_chamfer_length
        < p.full_travel
    ):
        raise ParamError(
            f"{where}: sleeve travel must satisfy cone_contact + ring chamfer "
            f"({p.ring_chamfer_length * 1e3:.2f} mm) "
            f"< hub_contact < hub_contact + hub chamfer ({p.hub_chamfer_length * 1e3:.2f} mm) < full_travel"
        )
    if p.tip_half_angle >= p.hub_half_width:
        raise ParamError(f"{where}: chamfer.tip_land_mm is wider than the hub chamfer")
    if p.cone_friction_static < p.cone_friction:
        raise ParamError(f"{where}: cone.friction_static must be ≥ cone.friction_dynamic")
    if p.tool_inertia_final < p.tool_inertia_initial:
        raise ParamError(f"{where}: excitation.inertia_final_kg_m2 must be ≥ inertia_initial_kg_m2")
    if p.oil_nu100 >= p.oil_nu40:
        raise ParamError(f"{where}: oil.kinematic_viscosity_100C_mm2_s must be below the 40 °C value")
    if p.clutch_wet == 0.0 and p.drag_clutch_viscous != 0.0:
        raise ParamError(f"{where}: drag.clutch_viscous_Nms_per_rad must be 0 for a dry clutch (eq. 8)")
    if p.trace_interval < p.step:
        raise ParamError(f"{where}: numerics.trace_interval_us must be ≥ numerics.step_us")
    if p.tool_fitted > 0.5:
        # the tool's fastest swing (I_C0 on K_C, eq. 12) must be resolved: ω·dt < 0.5, ≥ 12 steps a period
        omega = (
            2.0
            * math.pi
            * natural_frequency(
                p.tool_stiffness, p.tool_inertia_initial, p.gear_inertia, p.tool_ratio, p.tool_pinion_inertia
            )
        )
        if omega * p.step >= 0.5:
            raise ParamError(
                f"{where}: excitation.stiffness_Nm_per_rad on inertia_initial_kg_m2 swings at "
                f"{omega / (2 * math.pi):.4g} Hz, too fast for numerics.step_us = {p.step * 1e6:g} "
                f"(needs ω·dt < 0.5; now {omega * p.step:.3g}): raise the inertia or lower the step"
            )
    return p


#: the ECU strategy whose engagements run with the excitation tool when ``excitation.fitted = "auto"``
TOOL_STRATEGY = "excitation-trigger"


def fit_tool_for(p: PlantParams, strategy: str) -> PlantParams:
    """The parameter set as it runs under ``strategy``: ``excitation.fitted = "auto"`` (the shipped sets)
    fits the tool for the excitation-trigger strategy only, as the paper does (§3: the mechanism "modified to
    include a secondary variable inertia" for the tool study); open loop and the override run on the
    mechanism alone. ``true`` / ``false`` are kept as set."""
    if p.tool_fitted != TOOL_AUTO:
        return p
    return p._replace(tool_fitted=1.0 if strategy == TOOL_STRATEGY else 0.0)


def clutch_name(p: PlantParams) -> str:
    return "wet" if p.clutch_wet else "dry"
