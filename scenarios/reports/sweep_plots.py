"""A sweep's figures: duration over the alignment range, duration distributions, sensitivity."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from dctsim.scenarios.reports.plots import plt, save
from dctsim.scenarios.studies.sweep import SweepResult, group_axes
from dctsim.scenarios.studies.table3 import ALIGNMENTS, PAPER_MS


def plot_sweep(result: SweepResult, out_dir: Path) -> list[Path]:
    """A sweep's figures: duration against alignment per strategy and clutch (the paper's Fig. 8 over the
    whole range, Table 3's points marked), duration histograms and CDFs per strategy, and the sensitivity of
    the mean duration to each random parameter."""
    out_dir = Path(out_dir)
    rows = [r for r in result.rows if not r.get("error")]
    written = []
    # one panel per clutch and shift; in it one curve per strategy and value of every other grid axis
    extra = [k for k in group_axes(result.spec) if k not in ("clutch", "shift", "strategy")]
    keys = ["strategy", *extra]
    gearbox = result.spec.base.get("configuration") == "gearbox"
    if gearbox:
        written += _preselection(result, rows, out_dir)
    panels = sorted({(r["clutch"], r.get("shift", "")) for r in rows})
    if not gearbox and len({r["alignment"] for r in rows}) > 1:
        clutches = sorted({c for c, _ in panels})
        shifts = sorted({s for _, s in panels}, reverse=True)  # up before down
        # many curves: one legend for the figure, right of the panels, clear of the data
        many = (
            max(
                len({tuple(r[k] for k in keys) for r in rows if (r["clutch"], r["shift"]) == p})
                for p in panels
            )
            > 6
        )
        title = None if not extra else "\n".join(["strategy"] + [k.split(".")[-1] for k in extra])
        fig, axes = plt.subplots(
            len(clutches),
            len(shifts),
            figsize=((9 if len(shifts) == 1 else 13) + (3 if many else 0), 5 if len(clutches) == 1 else 8),
            squeeze=False,
            sharex=True,
        )
        for clutch, shift in panels:
            ax = axes[clutches.index(clutch)][shifts.index(shift)]
            mine = [r for r in rows if (r["clutch"], r["shift"]) == (clutch, shift)]
            groups = sorted({tuple(r[k] for k in keys) for r in mine}, key=lambda g: tuple(str(v) for v in g))
            circled = set()
            for i, g in enumerate(groups):
                strategy = g[0]
                sub = sorted(
                    (r for r in mine if tuple(r[k] for k in keys) == g), key=lambda r: r["alignment"]
                )
                ok = [r for r in sub if r["engaged"]]
                label = " · ".join([strategy] + [f"{v:g}" if isinstance(v, float) else str(v) for v in g[1:]])
                style = {"color": plt.cm.tab20(i % 20) if len(groups) > 10 else f"C{i}", "label": label}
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
        fig.suptitle(
            "engagement time over the alignment range (circles: the paper's Table 3; x: not engaged)",
            fontsize=10,
        )
        rect: tuple[float, float, float, float] = (0, 0, 1, 1)
        if many:
            handles, labels = max(
                (ax.get_legend_handles_labels() for ax in axes.flat), key=lambda hl: len(hl[1])
            )
            fig.legend(
                handles, labels, loc="center right", fontsize=7, frameon=False, title=title, title_fontsize=7
            )
            rect = (0, 0, 1 - 3.0 / fig.get_figwidth(), 1)
        written.append(save(fig, out_dir / "duration_vs_alignment.png", rect))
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
        written.append(save(fig, out_dir / "duration_distribution.png"))
    if result.sensitivity:
        params = list(dict.fromkeys(s["parameter"] for s in result.sensitivity))
        fig, ax = plt.subplots(figsize=(9, 0.6 * len(params) * max(1, len(strategies)) + 1.5))
        height = 0.8 / max(1, len(strategies))
        for i, strategy in enumerate(strategies):
            vals = {s["parameter"]: s["ms_per_sd"] for s in result.sensitivity if s["strategy"] == strategy}
            ax.barh(
                [k + i * height for k in range(len(params))],
                [vals.get(p, 0.0) for p in params],
                height=height,
                color=f"C{i}",
                label=strategy,
            )
        ax.set_yticks([k + 0.4 - height / 2 for k in range(len(params))], params, fontsize=8)
        ax.axvline(0, color="k", lw=0.8)
        ax.set_xlabel("change of the mean duration per +1 standard deviation of the parameter (ms)")
        ax.grid(alpha=0.3, axis="x")
        ax.legend(fontsize=8)
        written.append(save(fig, out_dir / "sensitivity.png"))
    return written


def _preselection(result: SweepResult, rows: list[dict], out_dir: Path) -> list[Path]:
    """The whole gearbox: each pre-selection's duration against the first numeric grid axis (the output
    speed, where it varies), one curve per gear and value of every other axis."""
    numeric = [a for a, values in result.spec.grid if all(isinstance(v, float) for v in values)]
    if not numeric:
        return []
    x = "start_rpm" if "start_rpm" in numeric else numeric[0]
    keys = [k for k in group_axes(result.spec) if k != x]
    if "gear" not in keys:
        keys.insert(0, "gear")
    fig, ax = plt.subplots(figsize=(9, 5))
    groups = sorted({tuple(r[k] for k in keys) for r in rows}, key=lambda g: tuple(str(v) for v in g))
    for i, g in enumerate(groups):
        mine = sorted((r for r in rows if tuple(r[k] for k in keys) == g), key=lambda r: r[x])
        label = " · ".join(
            f"{k.split('.')[-1]} {v:g}" if isinstance(v, float) else f"{k} {v}"
            for k, v in zip(keys, g, strict=True)
        )
        ok = [r for r in mine if r["engaged"]]
        ax.plot(
            [r[x] for r in ok],
            [r["duration_ms"] for r in ok],
            "o-",
            lw=1.2,
            ms=3,
            color=f"C{i % 10}",
            label=label,
        )
    ax.set_xlabel("output shaft speed at the request, rpm" if x == "start_rpm" else x)
    ax.set_ylabel("pre-selection: request → engaged (ms)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.suptitle("the whole gearbox: each gear's pre-selection time", fontsize=10)
    return [save(fig, out_dir / f"preselection_vs_{x.split('.')[-1]}.png")]
