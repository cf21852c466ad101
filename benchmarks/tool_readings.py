"""The excitation tool's rows of Table 3 under every reading of eq. (13)'s inertia step the plant has, and the
kick the paper's rows would need.

    python benchmarks/tool_readings.py            # ≈ 30 s

1. The 12 control-tool rows through the TCU (excitation trigger) for each ``excitation.step_continuity``
   (gear, shipped; velocity; momentum): duration, the paper's, the difference with our open loop and the
   paper's, and the two counts over the 12.
2. What the paper's rows ask of the gear: the plant alone, without the tool, its solenoid energised, and at
   the TCU's trigger (x ≥ ``excitation.trigger_mm``) a step Δs of the slip — a kick of the gear, as any energy
   put in by a tool would be — scanned over −Δ…+Δ rad/s. For each row the smallest |Δs| whose engagement
   time is within 0.5 ms of the paper's, and the energy it puts in, ½·I_FW·((s + Δs)² − s²) in J (negative:
   energy taken out). "none" when no kick in the scan reaches it.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from dctsim.ecu import load_calibration
from dctsim.plant import Plant, load_params
from dctsim.plant import state as st
from dctsim.plant.params import TOOL_STEP_CONTINUITY, fit_tool_for
from dctsim.scenarios.studies.table3 import (
    ALIGNMENT_LABELS,
    ALIGNMENTS,
    PAPER_MS,
    difference_with_open_loop,
    run_table3,
    same_sign,
)

READINGS = ("gear", "velocity", "momentum")
assert set(READINGS) == set(TOOL_STEP_CONTINUITY)


def tool_rows(reading: str) -> tuple[list[str], int, int, int]:
    rows = run_table3(overrides={"excitation.step_continuity": reading})
    diffs = difference_with_open_loop(rows)
    lines, within, signed, same = [], 0, 0, 0
    for r in rows:
        if r.strategy != "excitation-trigger":
            continue
        ours, paper = diffs[(r.clutch, r.strategy, r.alignment, r.shift)]
        within += r.error_pct is not None and abs(r.error_pct) <= 5.0
        if abs(paper) > 1.0:
            signed += 1
            same += same_sign(ours, paper)
        duration = f"{r.duration_ms:7.2f}" if r.duration_ms is not None else "   none"
        delta = f"{ours:+6.2f}" if ours is not None else "  none"
        lines.append(
            f"| {reading} | {r.clutch} {r.shift} {ALIGNMENT_LABELS[r.alignment]} | {duration} "
            f"| {r.paper_ms:6.2f} | {delta} | {paper:+6.2f} |"
        )
    return lines, within, same, signed


def kicked_duration(clutch: str, shift: str, alignment: float, kick: float, trigger_m: float) -> float | None:
    """Engagement time (ms) of the tool-free plant, solenoid energised, with the slip stepped by ``kick``
    rad/s when the sleeve first reaches ``trigger_m``."""
    p = fit_tool_for(load_params(clutch=clutch), "open-loop")
    plant = Plant(p, shift, alignment, trace=False)
    plant.command(active=True)
    kicked, t = False, 0.0
    while not plant.engaged and t < 0.3:
        if not kicked and plant.S[st.POSITION] >= trigger_m:
            plant.S[st.SLIP] += kick
            kicked = True
        t += 1e-4
        plant.advance_to(t)
    ev = plant.events()["engaged"]
    return None if ev is None else 1e3 * ev


def slip_at_trigger(clutch: str, shift: str, alignment: float, trigger_m: float) -> float:
    p = fit_tool_for(load_params(clutch=clutch), "open-loop")
    plant = Plant(p, shift, alignment, trace=False)
    plant.command(active=True)
    t = 0.0
    while plant.S[st.POSITION] < trigger_m and t < 0.3:
        t += 1e-4
        plant.advance_to(t)
    return float(plant.S[st.SLIP])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--kick-max", type=float, default=20.0, help="scan Δs over ±this, rad/s (default 20)")
    ap.add_argument("--kick-step", type=float, default=0.25, help="rad/s (default 0.25)")
    args = ap.parse_args()
    print("| reading | case | ours ms | paper ms | Δ-open ours | Δ-open paper |\n|---|---|---|---|---|---|")
    counts = []
    for reading in READINGS:
        lines, within, same, signed = tool_rows(reading)
        print("\n".join(lines))
        counts.append(f"{reading}: {within}/12 within ±5 %, {same}/{signed} signs")
        print(f"[{reading} done]", file=sys.stderr)
    print("\n" + "; ".join(counts) + "\n")
    trigger = load_calibration().excitation_trigger_mm * 1e-3
    kicks = np.arange(-args.kick_max, args.kick_max + 1e-9, args.kick_step)
    print("| case | paper ms | slip at trigger rad/s | kick Δs rad/s | energy J |\n|---|---|---|---|---|")
    for clutch in ("wet", "dry"):
        inertia = load_params(clutch=clutch).gear_inertia
        for shift in ("up", "down"):
            for i, alignment in enumerate(ALIGNMENTS):
                paper = PAPER_MS[(clutch, "excitation-trigger", shift)][i]
                s0 = slip_at_trigger(clutch, shift, alignment, trigger)
                hits = []
                for kick in sorted(kicks, key=abs):
                    d = kicked_duration(clutch, shift, alignment, float(kick), trigger)
                    if d is not None and abs(d - paper) <= 0.5:
                        hits.append(float(kick))
                        break
                case = f"{clutch} {shift} {ALIGNMENT_LABELS[alignment]}"
                if hits:
                    k = hits[0]
                    energy = 0.5 * inertia * ((s0 + k) ** 2 - s0**2)
                    print(f"| {case} | {paper:.2f} | {s0:+.2f} | {k:+.2f} | {energy:+.3f} |")
                else:
                    print(f"| {case} | {paper:.2f} | {s0:+.2f} | none in ±{args.kick_max:g} | – |")
                sys.stdout.flush()
    return 0


if __name__ == "__main__":
    sys.exit(main())
