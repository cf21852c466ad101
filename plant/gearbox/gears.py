"""Each gear's synchroniser in the whole gearbox: the paper's 4th-gear set scaled to the gear (every value an
estimate but 3rd/4th/5th's ratios, docs/physics.md, "The whole gearbox").

Ratio γ_g, reflected inertia I_g = I_4·(γ_g/γ_4)² (the input shaft and clutch disc seen through that gear
pair), the gear-side drag of the shaft's gear set reflected as I_g is (T_G,g = T_G,4·γ_g/γ₄), triple cones
on 1st, 2nd and reverse, and below 4th a larger blocker (:data:`BLOCKER_SCALING`).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

from dctsim.plant.params import PlantParams, Value, load_params

#: ratios of the gears the parameter set does not give [EST]: a progressive 7-speed spread of ≈ 5.9 about
#: the paper's 3rd, 4th and 5th (steps 1.53, 1.54 below 3rd, 1.22 and 1.20 above 5th), reverse ≈ 0.9 × 1st
ESTIMATED_RATIOS = {"1": 3.58, "2": 2.34, "6": 0.73, "7": 0.61, "R": 3.20}
#: friction cones per synchroniser [EST]: triple cones where the reflected inertia is largest
CONES = {"1": 3, "2": 3, "R": 3}
#: [EST] the gears below 4th get cone and chamfer radii × √(γ_g/γ₄) (2nd 88 mm, 1st 109 mm chamfer pitch
#: radius against 60 mm): after synchronisation the ring unblocks only once its chamfer torque, ∝ R_I,
#: exceeds the drag the stuck cone carries (eq. 5), and the open clutch's drag reaches the gear multiplied
#: by γ_g. With 4th's blocker, 2nd behind the wet clutch hangs at the ring (measured from 1st at 1000 rpm)
BLOCKER_SCALING = 0.5


def idler(gear: str) -> float:
    """The sign of the gear's turning against its shaft's: −1 for reverse, whose idler makes the gear turn
    against its shaft (gear speed ω_G = −ω_shaft/γ_R, an effective ratio −γ_R), else +1. The hub turns with
    the output in every gear."""
    return -1.0 if gear == "R" else 1.0


def ratio(p: PlantParams, gear: str) -> float:
    """γ of ``gear`` (input shaft speed / gear speed): 3rd, 4th and 5th from the parameter set."""
    given = {"3": p.upshift_ratio, "4": p.target_ratio, "5": p.downshift_ratio}
    return given[gear] if gear in given else ESTIMATED_RATIOS[gear]


def gear_params(
    clutch: str,
    gear: str,
    path: str | Path | None = None,
    overrides: Mapping[str, Value] | None = None,
) -> PlantParams:
    """The synchroniser of ``gear``: the 4th-gear set of ``clutch`` (or the file ``path``) with
    ``overrides`` (key → value, as ``--set`` gives them), scaled to that gear's ratio, reflected inertia and
    cone count. 4th is the set itself."""
    base = load_params(path, overrides, clutch=clutch)
    if gear == "4":
        return base
    g = ratio(base, gear)
    size = max(1.0, (g / base.target_ratio) ** BLOCKER_SCALING)  # below 4th: a larger blocker
    return load_params(
        path,
        {
            **(overrides or {}),
            "gear.target_ratio": g,
            "gear.reflected_inertia_kg_m2": base.gear_inertia * (g / base.target_ratio) ** 2,
            "cone.count": CONES.get(gear, base.cone_count),
            # the gear-side drag (windage, tooth friction, bearings) belongs to the shaft's gear set: one
            # torque at the input shaft, T_GS = T_G,4/γ₄, reflected to each gear as the shaft group is
            # (×γ_g) — so a floating shaft drifts alike whichever gear's plant carries it
            "drag.gear_group_Nm": base.drag_gear_group * g / base.target_ratio,
            "cone.mean_radius_mm": base.cone_radius * 1e3 * size,
            "chamfer.pitch_radius_mm": base.chamfer_radius * 1e3 * size,
        },
        clutch=clutch,
        source="gearbox",
    )
