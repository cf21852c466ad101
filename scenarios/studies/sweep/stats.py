"""A sweep's statistics: per group (strategy, and clutch, shift and every other grid axis where they vary)
the duration's mean, p50, p95, max and the failure rate; the sensitivity to each random parameter."""

from __future__ import annotations

from typing import Any

import numpy as np

from dctsim.scenarios.studies.sweep.spec import CATEGORICAL, Spec, categories


def group_axes(spec: Spec) -> list[str]:
    """The columns a sweep's summary and curves are grouped by: clutch and shift where they vary, every other
    grid axis but the alignment (and any categorical random axis), then the strategy."""
    axes = spec.axes()
    other = [a for a, _ in spec.grid if a not in ("alignment", "clutch", "shift", "strategy")]
    other += [a for a, dist, _ in spec.random if categories(a) and a not in CATEGORICAL and a not in other]
    return [k for k in ("clutch", "shift") if k in axes] + other + ["strategy"]


STAT_KEYS = ("rows", "invalid", "engaged", "failure_rate", "mean_ms", "p50_ms", "p95_ms", "max_ms")


def _stat(fn: Any, durations: np.ndarray) -> float | None:
    return round(float(fn(durations)), 4) if durations.size else None


def summarise(spec: Spec, rows: list[dict]) -> list[dict]:
    """Per strategy (and clutch, shift and the other grid axes where they vary): mean, p50, p95, max duration,
    failure rate."""
    keys = group_axes(spec)
    groups: dict = {}
    for row in rows:
        groups.setdefault(tuple(row[k] for k in keys), []).append(row)
    out = []
    for key in sorted(groups, key=lambda k: tuple(str(x) for x in k)):
        group = groups[key]
        valid = [r for r in group if not r.get("error")]
        durations = np.array([r["duration_ms"] for r in valid if r["engaged"]], dtype=float)
        failed = sum(1 for r in valid if not r["engaged"])

        out.append(
            {
                **dict(zip(keys, key, strict=True)),
                "rows": len(group),
                "invalid": len(group) - len(valid),
                "engaged": int(durations.size),
                "failure_rate": round(failed / len(valid), 6) if valid else None,
                "mean_ms": _stat(np.mean, durations),
                "p50_ms": _stat(lambda d: np.percentile(d, 50), durations),
                "p95_ms": _stat(lambda d: np.percentile(d, 95), durations),
                "max_ms": _stat(np.max, durations),
            }
        )
    return out


def sensitivity(spec: Spec, rows: list[dict]) -> list[dict]:
    """Per random numeric parameter and strategy: change of the mean duration (ms) per one standard deviation
    of the parameter (standardised least-squares slope over engaged rows, all random parameters together)."""
    params = [axis for axis, dist, _ in spec.random if dist != "choice" and not categories(axis)]
    out: list[dict[str, Any]] = []
    if not params:
        return out
    for strategy in sorted({r["strategy"] for r in rows}):
        sub = [r for r in rows if r["strategy"] == strategy and r["engaged"] and not r.get("error")]
        if len(sub) < len(params) + 2:
            continue
        X = np.array([[float(r[p]) for p in params] for r in sub])
        y = np.array([r["duration_ms"] for r in sub], dtype=float)
        sd = X.std(axis=0)
        usable = sd > 0
        Z = np.column_stack([np.ones(len(sub)), (X[:, usable] - X[:, usable].mean(axis=0)) / sd[usable]])
        coef, *_ = np.linalg.lstsq(Z, y, rcond=None)
        slopes = dict(zip([p for p, u in zip(params, usable, strict=True) if u], coef[1:], strict=True))
        for p in params:
            out.append(
                {
                    "strategy": strategy,
                    "parameter": p,
                    "ms_per_sd": round(float(slopes.get(p, 0.0)), 4),
                    "sd": float(sd[params.index(p)]),
                }
            )
    return out
