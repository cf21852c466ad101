"""Text reports: the Table 3 comparison, a sweep's summary table, a run's summary."""

from __future__ import annotations

from typing import Any

from dctsim.scenarios.results.run import RunResult
from dctsim.scenarios.results.summaries import lateness_text
from dctsim.scenarios.studies.sweep.stats import STAT_KEYS
from dctsim.scenarios.studies.table3 import (
    ALIGNMENT_LABELS,
    ALIGNMENTS,
    CLUTCHES,
    STRATEGY_NAMES,
    Row,
    difference_with_open_loop,
    match_counts,
)


def format_table(rows: list[Row]) -> str:
    """Table 3, ours beside the paper's: duration, error, difference with open loop (ours and the paper's)."""
    diffs = difference_with_open_loop(rows)
    index = {(r.clutch, r.strategy, r.alignment, r.shift): r for r in rows}

    def cell(clutch, strategy, alignment, shift):
        r = index[(clutch, strategy, alignment, shift)]
        ours = "  —   " if r.duration_ms is None else f"{r.duration_ms:6.2f}"
        err = "" if r.error_pct is None else f"{r.error_pct:+5.1f}%"
        d = diffs.get((clutch, strategy, alignment, shift))
        dtxt = (
            "      –        "
            if d is None
            else (f"{'—' if d[0] is None else format(d[0], '+6.2f')} ({d[1]:+6.2f})")
        )
        return f"{ours} {r.paper_ms:6.2f} {err:>6} {dtxt:>16}"

    head = (
        f"{'clutch':6} {'strategy':12} {'θ_H':6} | {'up-shift: ours  paper  err   Δ-open (paper)':44} | "
        f"{'down-shift: ours paper  err   Δ-open (paper)':44}"
    )
    lines = [head, "-" * len(head)]
    for clutch in CLUTCHES:
        for strategy, label in STRATEGY_NAMES.items():
            for alignment in ALIGNMENTS:
                lines.append(
                    f"{clutch:6} {label:12} {ALIGNMENT_LABELS[alignment]:6} | "
                    f"{cell(clutch, strategy, alignment, 'up'):44} | "
                    f"{cell(clutch, strategy, alignment, 'down'):44}"
                )
    within, same, signed = match_counts(rows)
    worst = max((abs(r.error_pct) for r in rows if r.error_pct is not None), default=float("nan"))
    lines.append("")
    lines.append(
        f"within ±5 %: {within}/{len(rows)} (worst {worst:.1f} %); "
        f"differences > 1 ms with the paper's sign: {same}/{signed}"
    )
    return "\n".join(lines)


def format_summary(summary: list[dict[str, Any]]) -> str:
    """A sweep's summary (:func:`scenarios.studies.sweep.summarise`) as a table."""
    if not summary:
        return "(no rows)"
    keys = [k for k in summary[0] if k not in STAT_KEYS]
    width = {
        k: max(len(k) if k.startswith(("plant.", "ecu.")) else 6, *(len(str(s[k])) for s in summary))
        for k in keys
    }
    head = "  ".join(f"{k:{width[k]}s}" for k in keys)
    lines = [f"{head}  {'rows':>6s} {'mean':>8s} {'p50':>8s} {'p95':>8s} {'max':>8s} {'failed':>7s}"]
    for s in summary:
        cells = "  ".join(f"{s[k]!s:{width[k]}s}" for k in keys)

        def ms(v):
            return f"{v:8.2f}" if v is not None else f"{'—':>8s}"

        rate = "—" if s["failure_rate"] is None else f"{100 * s['failure_rate']:6.2f}%"
        lines.append(
            f"{cells}  {s['rows']:6d} {ms(s['mean_ms'])} {ms(s['p50_ms'])} {ms(s['p95_ms'])} "
            f"{ms(s['max_ms'])} {rate:>7s}" + (f"  ({s['invalid']} invalid)" if s["invalid"] else "")
        )
    return "\n".join(lines)


def _gearbox_lines(result: RunResult) -> list[str]:
    """A whole-gearbox run: the clutch swaps, each rail's engagements with their phases, the faults."""
    shifts = ", ".join(f"{s['gear']} at {s['t'] * 1e3:.0f} ms" for s in result.shifts)
    lines = [f"{result.scenario} [{result.clock}] whole gearbox: shifts {shifts or 'none'}"]
    for rail, rows in result.rails.items():
        for e in rows:
            took = f" in {e.engagement_time_ms:.1f} ms" if e.engagement_time_ms else ""
            lines.append(f"  rail {rail}: {e.gear or '?'} at {e.requested_ms:.0f} ms → {e.state}{took}")
            if e.phases.get("cone_contact") is not None:
                phases = ", ".join(
                    f"{p.replace('_', ' ')} {v:.1f}" for p, v in e.phases.items() if v is not None
                )
                lines.append(f"    {phases} ms after the request")
    faults = ", ".join(f"{f['fault']} ({f.get('where')}) at {f['t'] * 1e3:.0f} ms" for f in result.faults)
    lines.append(f"  faults: {faults or 'none'}")
    return lines


def format_run(result: RunResult, verdict: bool = True) -> str:
    """A run's summary: each request with its outcome, each engagement with its phases (the whole gearbox:
    the shifts, each rail's engagements, the faults), each node's clock, the checks of its [expect], where
    the log is."""
    lines = _gearbox_lines(result) if result.configuration == "gearbox" else []
    if len(result.requests) > 1:
        for req in result.requests:
            done = req.get("completed_s")
            lines.append(
                f"  {req['requested_s'] * 1e3:8.1f} ms  {req['request']:9s} → "
                f"{req.get('outcome', 'not served')}"
                + (f" after {(done - req['requested_s']) * 1e3:.1f} ms" if done is not None else "")
            )
    for i, eng in enumerate(result.engagements):
        if eng.already_engaged:
            state = "already engaged when requested (still in gear from before)"
        elif eng.engaged and eng.sync_state != "Engaged":  # the plant's event and the TCU's verdict disagree
            state = (
                f"the plant engaged in {eng.duration_ms:.2f} ms, but the TCU ended in {eng.sync_state} "
                f"(fault {eng.fault_code})"
            )
        elif eng.engaged:
            state = f"engaged in {eng.duration_ms:.2f} ms"
        else:
            state = f"NOT engaged: TCU {eng.sync_state}, fault {eng.fault_code}"
        lines.append(
            f"{result.scenario} [{result.clock}] engagement {i + 1}: {state}; "
            f"overrides {eng.overrides}, {eng.frames} frames"
        )
        for key, value in eng.phases.items():
            lines.append(f"  {key:13s} {'—' if value is None else f'{value:8.2f} ms'}")
    for name, fig in result.nodes.items():
        extra = ""
        if "lateness_p50_ms" in fig:
            extra = f", lateness {lateness_text(fig)}, {fig['overruns']} overruns"
        missing = (
            f", {fig['frames_missing']} sent frames missing from the log" if fig.get("frames_missing") else ""
        )
        if fig.get("frames_foreign"):
            missing += f", {fig['frames_foreign']} frames on its IDs from another sender"
        rejected = sum(sum(reasons.values()) for reasons in fig.get("frames_rejected", {}).values())
        if rejected:
            missing += f", {rejected} received frames refused"
        lines.append(f"  node {name}: {fig.get('ticks', 0)} ticks{extra}{missing}")
    for name in result.killed:
        lines.append(f"  node {name}: killed by the scenario's fault")
    for c in result.checks:
        lines.append(f"  {'PASS' if c.ok else 'FAIL'}  {c.what}: {c.detail}")
    if result.out:
        lines.append(
            f"log {result.log} ({result.frames_logged} frames), trace and summaries in {result.out}, "
            f"{result.wall_s:.1f} s"
        )
    elif result.log:
        lines.append(f"log {result.log} ({result.frames_logged} frames), {result.wall_s:.1f} s")
    lines += [f"  note: {note}" for note in result.notes]
    if verdict:  # a replay that compares says its own, after the comparison
        lines.append(f"{result.verdict} (exit {result.exit_code})")
    return "\n".join(lines)
