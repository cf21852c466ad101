"""How much a passive excitation tool can gain: the shipped (momentum) reading of eq. (13)'s step with the
tool's stiffness K_C and final inertia I_C over a grid, for each Table 3 case and θ_H/δ = 0.1, against open
loop through the TCU (docs/table3.md, "The control-tool rows").

    python benchmarks/passive_tools.py              # ≈ 20 s on 2 cores
"""

from __future__ import annotations

import argparse
import itertools
from concurrent.futures import ProcessPoolExecutor

from dctsim import simulate

STIFFNESS = (100, 330, 1000, 3300, 8250, 33000)  # N·m/rad
INERTIA = (0.006, 0.02, 0.06, 0.2, 0.5)  # kg·m², I_C0 + ΔI
ALIGNMENTS = (0.1, 0.25, 0.5, 0.75)


def _tool(args: tuple) -> tuple[tuple, float | None]:
    clutch, shift, alignment, stiffness, inertia = args
    r = simulate(
        clutch,
        shift,
        alignment,
        "excitation-trigger",
        set={
            "excitation.stiffness_Nm_per_rad": stiffness,
            "excitation.inertia_final_kg_m2": inertia,
            "excitation.step_continuity": "momentum",
        },
    )
    return args, (r.duration_ms if r.engaged else None)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    cases = list(itertools.product(("wet", "dry"), ("up", "down"), ALIGNMENTS))
    base = {c: simulate(*c, "open-loop").duration_ms for c in cases}
    grid = [(*c, k, i) for c in cases for k, i in itertools.product(STIFFNESS, INERTIA)]
    best: dict[tuple, tuple[float, float, float, float]] = {}
    with ProcessPoolExecutor(args.workers) as pool:
        for (clutch, shift, a, k, i), duration in pool.map(_tool, grid, chunksize=8):
            if duration is None:
                continue
            gain = base[(clutch, shift, a)] - duration
            if gain > best.get((clutch, shift, a), (-1e9, 0, 0, 0))[0]:
                best[(clutch, shift, a)] = (gain, k, i, duration)
    print(f"{len(STIFFNESS) * len(INERTIA)} passive tools (momentum step) per case, K_C × I_C grid")
    print("case              open loop  best tool  gain     K_C N·m/rad  I_C kg·m²")
    for c in cases:
        gain, k, i, duration = best[c]
        case = f"{c[0]} {c[1]:4s} θ_H/δ={c[2]:<4}"
        print(f"{case}  {base[c]:8.2f}  {duration:8.2f}  {gain:+6.2f}   {k:9}  {i:8}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
