"""Figures: one engagement like the paper's figures, and the Table 3 comparison."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
from matplotlib.figure import Figure

from dctsim.ground.files import atomic_file
from dctsim.scenarios.results.engagement import EngagementResult
from dctsim.scenarios.studies.table3 import (
    ALIGNMENT_LABELS,
    ALIGNMENTS,
    CLUTCHES,
    SHIFTS,
    STRATEGY_NAMES,
    Row,
    match_counts,
    within_tolerance,
)

PHASE_STYLE = {
    "cone_contact": "C0",
    "synchronised": "C1",
    "unblocked": "C2",
    "hub_contact": "C3",
    "interlocked": "C5",
    "engaged": "C4",
}
#: the three strategies drawn so that one curve lying on another still shows (open loop and the override are
#: the same curve wherever the override does not fire)
STRATEGY_STYLE = {
    "open-loop": {"color": "black", "lw": 2.4, "ls": "-"},
    "sleeve-override": {"color": "tab:orange", "lw": 1.4, "ls": "--"},
    "excitation-trigger": {"color": "tab:blue", "lw": 1.2, "ls": ":"},
}


def save(fig: Figure, path: Path, rect: tuple[float, float, float, float] = (0, 0, 1, 1)) -> Path:
    """Lay out (axes inside ``rect``, figure fractions) and write the figure atomically (a reader never sees a
    half-written file); returns the path."""
    path = Path(path)
    try:
        with atomic_file(path) as tmp:
            fig.tight_layout(rect=rect)
            fig.savefig(tmp, dpi=110)
        return path
    finally:
        plt.close(fig)


def plot_engagement(result: EngagementResult, path: Path) -> None:
    """Sleeve travel, slip speed and cylinder pressures against time, phases marked."""
    tr = result.trace
    assert tr is not None, "the engagement was run without its trace"
    t_ms = tr["time_s"] * 1e3
    fig, axes = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
    axes[0].plot(t_ms, tr["position_m"] * 1e3, "k")
    axes[0].set_ylabel("sleeve travel (mm)")
    axes[1].plot(t_ms, tr["slip_rad_s"], "k")
    axes[1].set_ylabel("cone slip (rad/s)")
    axes[2].plot(t_ms, tr["p_active_pa"] / 1e5, label="cylinder 1 (active)")
    axes[2].plot(t_ms, tr["p_idle_pa"] / 1e5, label="cylinder 2 (idle)")
    axes[2].set_ylabel("pressure (bar)")
    axes[2].set_xlabel("time from Engage request (ms)")
    axes[2].legend(loc="best", fontsize=8)
    for key, colour in PHASE_STYLE.items():
        t = result.phases.get(key)
        if t is None:
            continue
        for ax in axes:
            ax.axvline(t, color=colour, lw=0.8, ls="--")
        axes[0].annotate(
            key.replace("_", " "),
            (t, axes[0].get_ylim()[1]),
            rotation=90,
            fontsize=7,
            va="top",
            ha="right",
            color=colour,
        )
    for ax in axes:
        ax.grid(alpha=0.3)
    title = f"{result.clutch} {result.shift}-shift, θ_H = {result.alignment:g}δ, {result.strategy}: " + (
        f"engaged in {result.duration_ms:.2f} ms" if result.engaged else "not engaged"
    )
    fig.suptitle(title, fontsize=10)
    save(fig, path)


def case_label(r: Row) -> str:
    """A Table 3 case as the comparison chart names it: ``wet up, closed loop, θ_H < δ/2``."""
    return f"{r.clutch} {r.shift}, {STRATEGY_NAMES[r.strategy].lower()}, θ_H {ALIGNMENT_LABELS[r.alignment]}"


def plot_table3(rows: list[Row], out_dir: Path) -> list[Path]:
    """Per clutch and shift: sleeve travel of the three strategies at each alignment (like the paper's
    Figs. 9–12), and one chart of all 36 durations, ours against the paper's."""
    out_dir = Path(out_dir)
    written = []
    index = {(r.clutch, r.strategy, r.alignment, r.shift): r for r in rows}
    for clutch in CLUTCHES:
        for shift in SHIFTS:
            fig, axes = plt.subplots(1, 3, figsize=(13, 4), sharey=True)
            for ax, alignment in zip(axes, ALIGNMENTS, strict=True):
                for strategy, label in STRATEGY_NAMES.items():
                    r = index[(clutch, strategy, alignment, shift)].result
                    if r.trace is None:
                        continue
                    ax.plot(
                        r.trace["time_s"] * 1e3,
                        r.trace["position_m"] * 1e3,
                        label=f"{label} ({r.duration_ms:.1f} ms)"
                        if r.duration_ms
                        else f"{label} (not engaged)",
                        **STRATEGY_STYLE[strategy],
                    )
                ax.set_title(f"θ_H {ALIGNMENT_LABELS[alignment]}", fontsize=9)
                ax.set_xlabel("time (ms)")
                ax.grid(alpha=0.3)
                ax.legend(fontsize=7, loc="lower right")
            axes[0].set_ylabel("sleeve travel (mm)")
            fig.suptitle(f"{clutch} clutch, {shift}-shift synchronisation of 4th gear", fontsize=10)
            written.append(save(fig, out_dir / f"table3_{clutch}_{shift}.png"))
    fig, (ax, ax_err) = plt.subplots(
        2, 1, figsize=(12, 8.5), sharex=True, gridspec_kw={"height_ratios": [3, 2]}
    )
    labels = [case_label(r) for r in rows]
    xs = range(len(rows))
    ax.bar([x - 0.2 for x in xs], [r.paper_ms for r in rows], width=0.4, label="paper")
    ax.bar([x + 0.2 for x in xs], [r.duration_ms or 0.0 for r in rows], width=0.4, label="dctsim")
    ax.set_ylabel("duration of engagement (ms)")
    top = max([r.paper_ms for r in rows] + [r.duration_ms or 0.0 for r in rows])
    ax.set_ylim(0, 1.2 * top)  # headroom for the legend
    ax.legend(loc="upper left", ncols=2, fontsize=8)
    ax.grid(alpha=0.3, axis="y")
    # the first measure at a glance: error against the paper, the ±5 % band shaded, misses in red
    ax_err.axhspan(-5, 5, color="tab:green", alpha=0.12)
    ax_err.bar(
        list(xs),
        [r.error_pct or 0.0 for r in rows],
        width=0.6,
        color=["tab:green" if within_tolerance(r) else "tab:red" for r in rows],
    )
    ax_err.axhline(0, color="black", linewidth=0.6)
    within, same, n = match_counts(rows)
    ax_err.set_ylabel("ours vs paper (%)")
    ax_err.set_title(
        f"{within}/{len(rows)} within ±5 % (shaded); differences with open loop > 1 ms with the "
        f"paper's sign: {same}/{n}",
        fontsize=9,
    )
    ax_err.grid(alpha=0.3, axis="y")
    ax_err.set_xticks(list(xs))
    ax_err.set_xticklabels(labels, rotation=90, fontsize=7)
    written.append(save(fig, out_dir / "table3_comparison.png"))
    return written
