"""Each gear's synchroniser in the whole gearbox: the paper's 4th-gear set scaled to the gear (every value an
estimate but 3rd/4th/5th's ratios, docs/physics.md, "The whole gearbox").

Ratio γ_g, reflected inertia I_g = I_4·(γ_g/γ_4)² (the input shaft and clutch disc seen through that gear
pair), the gear-side drag of the shaft's gear set reflected as I_g is (T_G,g = T_G,4·γ_g/γ₄). Cone and
chamfer radii stay the 4th-gear set's, as production boxes keep them; the low gears get their capacity as
production does — triple cones (:data:`CONES`), a flatter blocker (:data:`BLOCKER_ANGLE_DEG`), a larger
engaging chamber (:data:`BORE_MM`) — and the TCU refuses to pre-select a gear above its slip limit
(``ecu.gearbox.preselect``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path

from dctsim.plant.params import PlantParams, Value, load_params

#: ratios of the gears the parameter set does not give [EST]: a progressive 7-speed spread of ≈ 5.9 about
#: the paper's 3rd, 4th and 5th (steps 1.53, 1.54 below 3rd, 1.22 and 1.20 above 5th), reverse ≈ 0.9 × 1st
ESTIMATED_RATIOS = {"1": 3.58, "2": 2.34, "6": 0.73, "7": 0.61, "R": 3.20}
#: friction cones per synchroniser [EST]: multi-cone where the reflected inertia is largest, as production
#: boxes get the capacity (the DQ200: triple cones on 1st–3rd); the paper's 4th stays single
CONES = {"1": 3, "2": 3, "3": 3, "R": 3}
#: the blocker (ring and dog chamfer) angle β from the axis per gear, degrees [EST]: flatter on the low gears,
#: so the chamfer's torque turns the ring back against their larger reflected drag after synchronisation
#: (eq. 5: T_B ∝ (1 − μ_I tan β)/(μ_I + tan β), +54 % at 55° against 65°) — their multi-cones keep eq. 4's
#: blocking while they slip
BLOCKER_ANGLE_DEG = {"1": 55.0, "2": 55.0, "3": 60.0, "R": 55.0}
#: the bore of the cylinder chamber that engages each gear, mm [EST]: the low gears' chambers larger (a
#: double-acting cylinder's two sides need not match), 4th–7th the paper's 20 mm
BORE_MM = {"1": 24.0, "2": 24.0, "3": 22.0, "R": 24.0}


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
            # cone and chamfer radii are the 4th-gear set's: a box keeps them about constant across gears
            "chamfer.angle_deg": BLOCKER_ANGLE_DEG.get(gear, math.degrees(base.chamfer_angle)),
            "hydraulics.bore_mm": BORE_MM.get(gear, base.bore * 1e3),
        },
        clutch=clutch,
        source="gearbox",
    )
