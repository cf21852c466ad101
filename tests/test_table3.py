"""Table 3 of the seed paper: where dctsim stands against it, and numerical convergence.

The goal is all 36 within ±5 % and every paper difference > 1 ms with the same sign. That is
not reached yet (docs/table3.md): the strict-xfail tests below say so, and turn red the day it is
reached so the marker gets removed. What *is* reached is asserted plainly.
"""

import json
from pathlib import Path

import pytest

from dctsim.scenarios.studies.table3 import difference_with_open_loop, match_counts, run_table3, same_sign

#: `dctsim table3 --json` as it stood when the physics last changed; update it deliberately, with the
#: commit saying why (docs/testing.md)
SNAPSHOT = Path(__file__).parent / "snapshots" / "table3.json"


@pytest.fixture(scope="module")
def rows():
    return run_table3()


@pytest.fixture(scope="module")
def fine_rows():
    return run_table3(overrides={"numerics.step_us": 0.5})


def test_open_loop_rows_within_the_documented_4_6_percent(rows):
    for r in rows:
        if r.strategy == "open-loop":
            assert r.result.engaged
            assert abs(r.error_pct) <= 4.65, (r.clutch, r.shift, r.alignment, r.duration_ms, r.paper_ms)


def test_every_row_stays_within_half_a_millisecond_of_the_snapshot(rows):
    snapshot = {
        (r["clutch"], r["strategy"], r["alignment"], r["shift"]): r
        for r in json.loads(SNAPSHOT.read_text())["rows"]
    }
    assert len(snapshot) == len(rows) == 36
    moved = []
    for r in rows:
        old = snapshot[(r.clutch, r.strategy, r.alignment, r.shift)]
        if (
            old["engaged"] != r.result.engaged
            or old["overrides"] != r.result.overrides
            or abs(old["duration_ms"] - r.duration_ms) > 0.5
        ):
            moved.append((r.clutch, r.strategy, r.alignment, r.shift, old["duration_ms"], r.duration_ms))
    assert not moved, moved


def test_the_documented_counts_are_a_floor(rows):
    """docs/table3.md: 25 of 36 within ±5 %, 6 of the 14 paper differences > 1 ms with the paper's sign."""
    within, same, signed = match_counts(rows)
    assert signed == 14
    assert within >= 25 and same >= 6, (within, same)


def test_qualitative_findings_of_the_paper(rows):
    ol = {(r.clutch, r.shift, r.alignment): r.duration_ms for r in rows if r.strategy == "open-loop"}
    for clutch in ("wet", "dry"):  # down-shift faster than up-shift for this gear (SEED T3)
        assert max(ol[(clutch, "down", a)] for a in (0.25, 0.5)) < min(
            ol[(clutch, "up", a)] for a in (0.25, 0.5, 0.75)
        )
    assert ol[("wet", "up", 0.25)] - ol[("wet", "up", 0.75)] > 5.0  # θ_H < δ/2 detrimental in wet up-shifts
    assert (
        ol[("wet", "down", 0.75)] - ol[("wet", "down", 0.25)] > 5.0
    )  # θ_H > δ/2 detrimental in wet down-shifts
    assert all(54 < d < 102 for d in ol.values())  # ≈ 100 ms or less (SEED §1)


@pytest.mark.xfail(strict=True, reason="override and excitation rows miss (docs/table3.md)")
def test_all_36_within_5_percent(rows):
    assert all(r.error_pct is not None and abs(r.error_pct) <= 5.0 for r in rows)


@pytest.mark.xfail(strict=True, reason="override and excitation rows miss (docs/table3.md)")
def test_differences_with_open_loop_have_the_papers_sign(rows):
    for ours, paper in difference_with_open_loop(rows).values():
        if abs(paper) > 1.0:
            assert same_sign(ours, paper)


def test_durations_converge_when_the_step_is_ten_times_finer(rows, fine_rows):
    for coarse, fine in zip(rows, fine_rows, strict=True):
        assert (coarse.clutch, coarse.strategy, coarse.alignment, coarse.shift) == (
            fine.clutch,
            fine.strategy,
            fine.alignment,
            fine.shift,
        )
        delta = abs(fine.duration_ms - coarse.duration_ms)
        assert delta < 0.1, (coarse.clutch, coarse.strategy, coarse.alignment, coarse.shift, delta)
