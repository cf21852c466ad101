"""Figures: one engagement like the paper's figures, and the Table 3 comparison."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

PHASE_STYLE = {"cone_contact": "C0", "synchronised": "C1", "unblocked": "C2", "hub_contact": "C3", "engaged": "C4"}


def _save(fig, path: Path, rect=(0, 0, 1, 1)) -> Path:
    """Lay out (axes inside ``rect``, figure fractions) and write the figure atomically (a reader never sees a
    half-written file); returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=path.suffix)
    os.close(fd)
    try:
        fig.tight_layout(rect=rect)
        fig.savefig(tmp, dpi=110)
        os.replace(tmp, path)
        return path
    finally:
        plt.close(fig)
        if os.path.exists(tmp):
            os.unlink(tmp)


def plot_engagement(result, path: Path) -> None:
    """Sleeve travel, slip speed and cylinder pressures against time, phases marked."""
    tr = result.trace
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
        axes[0].annotate(key.replace("_", " "), (t, axes[0].get_ylim()[1]), rotation=90, fontsize=7,
                         va="top", ha="right", color=colour)
    for ax in axes:
        ax.grid(alpha=0.3)
    title = (f"{result.clutch} {result.shift}-shift, θ_H = {result.alignment:g}δ, {result.strategy}: "
             + (f"engaged in {result.duration_ms:.2f} ms" if result.engaged else "not engaged"))
    fig.suptitle(title, fontsize=10)
    _save(fig, path)


def plot_table3(rows, out_dir: Path) -> list[Path]:
    """Per clutch and shift: sleeve travel of the three strategies at each alignment (like the paper's
    Figs. 9–12), and one chart of all 36 durations, ours against the paper's."""
    from scenarios.table3 import ALIGNMENT_LABELS, ALIGNMENTS, CLUTCHES, SHIFTS, STRATEGY_NAMES, match_counts, \
        within_tolerance

    out_dir = Path(out_dir)
    written = []
    index = {(r.clutch, r.strategy, r.alignment, r.shift): r for r in rows}
    for clutch in CLUTCHES:
        for shift in SHIFTS:
            fig, axes = plt.subplots(1, 3, figsize=(13, 4), sharey=True)
            for ax, alignment in zip(axes, ALIGNMENTS):
                for strategy, label in STRATEGY_NAMES.items():
                    r = index[(clutch, strategy, alignment, shift)].result
                    if r.trace is None:
                        continue
                    ax.plot(r.trace["time_s"] * 1e3, r.trace["position_m"] * 1e3, label=label)
                ax.set_title(f"θ_H {ALIGNMENT_LABELS[alignment]}", fontsize=9)
                ax.set_xlabel("time (ms)")
                ax.grid(alpha=0.3)
            axes[0].set_ylabel("sleeve travel (mm)")
            axes[0].legend(fontsize=8)
            fig.suptitle(f"{clutch} clutch, {shift}-shift synchronisation of 4th gear", fontsize=10)
            written.append(_save(fig, out_dir / f"table3_{clutch}_{shift}.png"))
    fig, (ax, ax_err) = plt.subplots(2, 1, figsize=(12, 6.5), sharex=True, gridspec_kw={"height_ratios": [3, 2]})
    labels = [f"{r.clutch[0]}{r.shift[0]}-{r.strategy.split('-')[0][:4]}-{r.alignment:g}" for r in rows]
    xs = range(len(rows))
    ax.bar([x - 0.2 for x in xs], [r.paper_ms for r in rows], width=0.4, label="paper")
    ax.bar([x + 0.2 for x in xs], [r.duration_ms or 0.0 for r in rows], width=0.4, label="dctsim")
    ax.set_ylabel("duration of engagement (ms)")
    top = max([r.paper_ms for r in rows] + [r.duration_ms or 0.0 for r in rows])
    ax.set_ylim(0, 1.2 * top)  # headroom for the legend
    ax.legend(loc="upper left", ncols=2, fontsize=8)
    ax.grid(alpha=0.3, axis="y")
    # the measure at a glance: error against the paper, the ±5 % band shaded, misses in red
    ax_err.axhspan(-5, 5, color="tab:green", alpha=0.12)
    ax_err.bar(list(xs), [r.error_pct or 0.0 for r in rows], width=0.6,
               color=["tab:green" if within_tolerance(r) else "tab:red" for r in rows])
    ax_err.axhline(0, color="black", linewidth=0.6)
    within, same, n = match_counts(rows)
    ax_err.set_ylabel("ours vs paper (%)")
    ax_err.set_title(f"{within}/{len(rows)} within ±5 % (shaded); differences with open loop > 1 ms with the "
                     f"paper's sign: {same}/{n}", fontsize=9)
    ax_err.grid(alpha=0.3, axis="y")
    ax_err.set_xticks(list(xs))
    ax_err.set_xticklabels(labels, rotation=90, fontsize=7)
    written.append(_save(fig, out_dir / "table3_comparison.png"))
    return written


def plot_sweep(result, out_dir: Path) -> list[Path]:
    """A sweep's figures: duration against alignment per strategy and clutch (the paper's Fig. 8 over the
    whole range, Table 3's points marked), duration histograms and CDFs per strategy, and the sensitivity of
    the mean duration to each random parameter."""
    import numpy as np

    from scenarios.sweep import group_axes
    from scenarios.table3 import ALIGNMENTS, PAPER_MS

    out_dir = Path(out_dir)
    rows = [r for r in result.rows if not r.get("error")]
    written = []
    # one panel per clutch and shift; in it one curve per strategy and value of every other grid axis
    extra = [k for k in group_axes(result.spec) if k not in ("clutch", "shift", "strategy")]
    keys = ["strategy"] + extra
    panels = sorted({(r["clutch"], r["shift"]) for r in rows})
    if len({r["alignment"] for r in rows}) > 1:
        clutches = sorted({c for c, _ in panels})
        shifts = sorted({s for _, s in panels}, reverse=True)  # up before down
        # many curves: one legend for the figure, right of the panels, clear of the data
        many = max(len({tuple(r[k] for k in keys) for r in rows if (r["clutch"], r["shift"]) == p}) for p in panels) > 6
        title = None if not extra else "\n".join(["strategy"] + [k.split(".")[-1] for k in extra])
        fig, axes = plt.subplots(len(clutches), len(shifts), figsize=((9 if len(shifts) == 1 else 13) + (3 if many else 0),
                                 5 if len(clutches) == 1 else 8), squeeze=False, sharex=True)
        for (clutch, shift) in panels:
            ax = axes[clutches.index(clutch)][shifts.index(shift)]
            mine = [r for r in rows if (r["clutch"], r["shift"]) == (clutch, shift)]
            groups = sorted({tuple(r[k] for k in keys) for r in mine}, key=lambda g: tuple(str(v) for v in g))
            circled = set()
            for i, g in enumerate(groups):
                strategy = g[0]
                sub = sorted((r for r in mine if tuple(r[k] for k in keys) == g), key=lambda r: r["alignment"])
                ok = [r for r in sub if r["engaged"]]
                label = " · ".join([strategy] + [f"{v:g}" if isinstance(v, float) else str(v) for v in g[1:]])
                style = dict(color=plt.cm.tab20(i % 20) if len(groups) > 10 else f"C{i}", label=label)
                xs = [r["alignment"] for r in ok]
                ys = [r["duration_ms"] for r in ok]
                if result.spec.random:
                    ax.scatter(xs, ys, s=6, alpha=0.5, **style)
                else:
                    ax.plot(xs, ys, lw=1.2, **style)
                failed = [r["alignment"] for r in sub if not r["engaged"]]
                if failed:
                    ax.plot(failed, [ax.get_ylim()[1]] * len(failed), "x", color=style["color"], ms=4)
                paper = PAPER_MS.get((clutch, strategy, shift))
                if paper and strategy not in circled:
                    circled.add(strategy)
                    ax.plot(ALIGNMENTS, paper, "o", mfc="none", color=style["color"], ms=8)
            ax.set_title(f"{clutch} clutch, {shift}-shift", fontsize=9)
            ax.set_ylabel("engagement duration (ms)")
            ax.grid(alpha=0.3)
            if not many:
                ax.legend(fontsize=7, title=title, title_fontsize=7)
        for ax in axes[-1]:
            ax.set_xlabel("chamfer alignment at hub contact θ_H/δ")
        fig.suptitle("engagement time over the alignment range (circles: the paper's Table 3; x: not engaged)",
                     fontsize=10)
        rect = (0, 0, 1, 1)
        if many:
            handles, labels = max((ax.get_legend_handles_labels() for ax in axes.flat), key=lambda hl: len(hl[1]))
            fig.legend(handles, labels, loc="center right", fontsize=7, frameon=False, title=title, title_fontsize=7)
            rect = (0, 0, 1 - 3.0 / fig.get_figwidth(), 1)
        written.append(_save(fig, out_dir / "duration_vs_alignment.png", rect))
    strategies = sorted({r["strategy"] for r in rows})
    if rows:
        fig, (hist, cdf) = plt.subplots(1, 2, figsize=(11, 4))
        for i, strategy in enumerate(strategies):
            d = np.sort([r["duration_ms"] for r in rows if r["strategy"] == strategy and r["engaged"]])
            if not d.size:
                continue
            hist.hist(d, bins=min(60, max(10, d.size // 20)), alpha=0.5, color=f"C{i}", label=strategy)
            cdf.plot(d, np.arange(1, d.size + 1) / d.size, color=f"C{i}", label=strategy)
        hist.set_xlabel("engagement duration (ms)")
        hist.set_ylabel("engagements")
        cdf.set_xlabel("engagement duration (ms)")
        cdf.set_ylabel("fraction engaged within")
        for ax in (hist, cdf):
            ax.grid(alpha=0.3)
            ax.legend(fontsize=8)
        written.append(_save(fig, out_dir / "duration_distribution.png"))
    if result.sensitivity:
        params = list(dict.fromkeys(s["parameter"] for s in result.sensitivity))
        fig, ax = plt.subplots(figsize=(9, 0.6 * len(params) * max(1, len(strategies)) + 1.5))
        height = 0.8 / max(1, len(strategies))
        for i, strategy in enumerate(strategies):
            vals = {s["parameter"]: s["ms_per_sd"] for s in result.sensitivity if s["strategy"] == strategy}
            ax.barh([k + i * height for k in range(len(params))], [vals.get(p, 0.0) for p in params], height=height,
                    color=f"C{i}", label=strategy)
        ax.set_yticks([k + 0.4 - height / 2 for k in range(len(params))], params, fontsize=8)
        ax.axvline(0, color="k", lw=0.8)
        ax.set_xlabel("change of the mean duration per +1 standard deviation of the parameter (ms)")
        ax.grid(alpha=0.3, axis="x")
        ax.legend(fontsize=8)
        written.append(_save(fig, out_dir / "sensitivity.png"))
    return written
