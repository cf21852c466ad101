"""Batch runner and command line: results, JSON keys, files, one-line errors."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from dctsim.scenarios.cli import main
from dctsim.scenarios.run.batch import run_engagement
from dctsim.scenarios.studies.table3 import difference_with_open_loop, run_table3

DCTSIM = [sys.executable, "-m", "dctsim"]


def test_batch_exchanges_frames_and_engages(wet, cal, codec):
    r = run_engagement(wet, "up", 0.75, "open-loop", cal, codec)
    assert r.engaged and r.sync_state == "Engaged" and r.fault_code == "None"
    ph = r.phases
    assert 0 < ph["cone_contact"] < ph["synchronised"] < ph["unblocked"] < ph["hub_contact"] < ph["engaged"]
    assert r.duration_ms == ph["engaged"]
    # sleeve 1 ms + command 1 ms + pressures 5 ms + speeds 10 ms + request 10 ms + status 10 ms
    n = int(r.duration_ms) + 3
    assert r.frames >= 2 * n


def test_batch_is_deterministic(wet, cal, codec):
    a = run_engagement(wet, "down", 0.75, "sleeve-override", cal, codec).to_json()
    b = run_engagement(wet, "down", 0.75, "sleeve-override", cal, codec).to_json()
    assert a == b


def test_an_override_that_retreats_behind_the_cone_still_reports_the_engagement(cal, codec):
    """Ideal cylinder pressures throw the sleeve back behind the cone (with the retreat switched on position
    alone: the predicted stop, shipped, turns it round in time): the plant's episode ends there, and the
    request is served by the next one (its engagement time is the result, the first attempt's phases stay)."""
    from dctsim.ecu import load_calibration
    from dctsim.plant import load_params

    p = load_params(clutch="wet", overrides={"hydraulics.override_inputs": "ideal-cylinder"})
    late = load_calibration(overrides={"override.retract_lead_ms": 0.0})
    r = run_engagement(p, "down", 0.1, "sleeve-override", late, codec, trace=True)
    assert r.overrides >= 1
    retreat = r.trace["position_m"][r.trace["time_s"] > r.phases["hub_contact"] * 1e-3].min()
    assert retreat < p.cone_contact - 0.2e-3  # behind the cone by more than the plant's withdraw margin
    assert r.engaged and r.sync_state == "Engaged"
    assert r.duration_ms > r.phases["hub_contact"] + 10.0 and r.duration_ms == pytest.approx(
        r.phases["engaged"]
    )


def test_simulate_json_gives_the_engagement_and_its_phases(capsys):
    assert main(["simulate", "--clutch", "dry", "--shift", "down", "--alignment", "0.5", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    for key in ("duration_ms", "engaged", "phases", "overrides", "strategy", "clutch", "shift", "alignment"):
        assert key in out
    assert set(out["phases"]) >= {"cone_contact", "synchronised", "unblocked", "hub_contact", "engaged"}
    assert (
        out["clutch"] == "dry"
        and out["shift"] == "down"
        and out["alignment"] == 0.5
        and out["engaged"] is True
    )
    # the values: the same engagement as the Table 3 snapshot's row, its phases in the order of the physics
    snapshot = json.loads((Path(__file__).parent / "snapshots" / "table3.json").read_text())["rows"]
    row = next(
        r
        for r in snapshot
        if (r["clutch"], r["shift"], r["alignment"], r["strategy"]) == ("dry", "down", 0.5, "open-loop")
    )
    assert out["duration_ms"] == pytest.approx(row["duration_ms"], abs=0.5) and out["overrides"] == 0
    order = ["cone_contact", "synchronised", "unblocked", "hub_contact", "engaged"]
    times = [out["phases"][k] for k in order]
    assert times == sorted(times) and times[-1] == pytest.approx(out["duration_ms"])


def test_simulate_writes_trace_and_plot(tmp_path, capsys):
    trace, plot = tmp_path / "t.csv", tmp_path / "p.png"
    assert main(["simulate", "--trace", str(trace), "--plot", str(plot)]) == 0
    header = trace.read_text().splitlines()[0].split(",")
    assert header[:2] == ["time_s", "position_m"] and len(trace.read_text().splitlines()) > 100
    assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not [p for p in tmp_path.iterdir() if p.suffix == ".tmp"]


@pytest.mark.parametrize(
    "args, needle",
    [
        (["simulate", "--set", "cone.angle_deg=90"], "cone.angle_deg"),
        (["simulate", "--set", "nothing=1"], "unknown key"),
        (["simulate", "--params", "/nonexistent/p.toml"], "/nonexistent/p.toml"),
        (["simulate", "--calibration", "/nonexistent/c.toml"], "/nonexistent/c.toml"),
        (["simulate", "--trace", "out.txt"], "--trace"),
        (["simulate", "--alignment", "1.5"], "alignment"),
        (["simulate", "--strategy", "magic"], "strategy"),
    ],
)
def test_bad_input_is_one_line_exit_2(args, needle, tmp_path):
    proc = subprocess.run(DCTSIM + args, capture_output=True, text=True, cwd=tmp_path)
    assert proc.returncode == 2
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert needle in proc.stderr and "Traceback" not in proc.stderr
    assert len(lines) == 1
    assert not list(tmp_path.iterdir())


def test_a_diverged_plant_is_one_line_exit_1(monkeypatch, capsys):
    from dctsim.ground.errors import PlantDiverged

    def diverge(*args, **kwargs):
        raise PlantDiverged("plant diverged at t = 79.0 ms: slip 0 rad/s, tool -1.792e+04 rad/s")

    monkeypatch.setattr("dctsim.scenarios.run.batch.run_engagement", diverge)
    assert main(["simulate", "--strategy", "excitation-trigger"]) == 1
    err = capsys.readouterr().err
    assert err.startswith("dctsim: error: plant diverged at t = 79.0 ms") and err.count("\n") == 1


def test_table3_json_shape(capsys):
    assert main(["table3", "--json", "--quiet"]) == 0
    rows = json.loads(capsys.readouterr().out)["rows"]
    assert len(rows) == 36
    assert {tuple(sorted(r)) for r in rows} == {
        tuple(
            sorted(
                [
                    "clutch",
                    "strategy",
                    "alignment",
                    "shift",
                    "duration_ms",
                    "paper_ms",
                    "overrides",
                    "engaged",
                ]
            )
        )
    }
    assert len({(r["clutch"], r["strategy"], r["alignment"], r["shift"]) for r in rows}) == 36


def test_override_never_fires_in_the_papers_non_triggered_cases():
    rows = run_table3()
    diffs = difference_with_open_loop(rows)
    for r in rows:
        if r.strategy != "sleeve-override":
            continue
        paper_diff = diffs[(r.clutch, r.strategy, r.alignment, r.shift)][1]
        if abs(paper_diff) < 0.1:  # the paper's override did not act here
            assert r.result.overrides == 0, (r.clutch, r.alignment, r.shift)


@pytest.fixture(scope="module")
def table3_rows():
    return run_table3()


def test_the_paper_has_its_override_act_in_four_cases(table3_rows):
    diffs = difference_with_open_loop(table3_rows)
    acted = {
        (r.clutch, r.alignment, r.shift)
        for r in table3_rows
        if r.strategy == "sleeve-override" and diffs[(r.clutch, r.strategy, r.alignment, r.shift)][1] > 1.0
    }
    # wet up θ_H < δ/2, wet down > δ/2, and the dry misfires at > δ/2 (paper §4.3)
    assert acted == {("wet", 0.25, "up"), ("wet", 0.75, "down"), ("dry", 0.75, "up"), ("dry", 0.75, "down")}


@pytest.mark.parametrize(
    "clutch, alignment, shift",
    [
        ("wet", 0.25, "up"),
        ("wet", 0.75, "down"),
        ("dry", 0.75, "up"),
        pytest.param(
            "dry",
            0.75,
            "down",
            marks=pytest.mark.xfail(
                strict=True,
                reason="the dry down-shift's slowest frame on the flank is 46 mm/s, above the 25 mm/s stop "
                "(docs/table3.md)",
            ),
        ),
    ],
)
def test_override_fires_where_the_papers_override_acted(table3_rows, clutch, alignment, shift):
    (row,) = [
        r
        for r in table3_rows
        if (r.clutch, r.strategy, r.alignment, r.shift) == (clutch, "sleeve-override", alignment, shift)
    ]
    assert row.result.overrides >= 1


def test_table3_override_inputs_change_only_the_rows_where_the_override_fired(capsys):
    ideal = {(r.clutch, r.strategy, r.alignment, r.shift): r for r in run_table3()}
    assert main(["table3", "--json", "--quiet", "--override-inputs", "solenoid"]) == 0
    lagged = json.loads(capsys.readouterr().out)["rows"]
    fired = 0
    for row in lagged:
        r = ideal[(row["clutch"], row["strategy"], row["alignment"], row["shift"])]
        if r.result.overrides == 0 and row["overrides"] == 0:
            assert row["duration_ms"] == r.duration_ms  # ideal inputs act only during an override
        else:
            fired += 1
            assert r.strategy == "sleeve-override" and abs(row["duration_ms"] - r.duration_ms) > 1.0
    assert fired >= 2  # at least the paper's two wet detrimental cases (wet up θ_H < δ/2, down > δ/2)


def test_simulate_exits_1_and_says_so_when_the_sleeve_is_blocked_out(tmp_path):
    """8 bar cannot unblock the ring against the wet drag (tested in physics): no engagement, exit 1."""
    proc = subprocess.run(
        [*DCTSIM, "simulate", "--set", "hydraulics.supply_bar=8"],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        timeout=120,
    )
    assert proc.returncode == 1, proc.stderr
    assert "NOT engaged: TCU state Engaging, fault None" in proc.stdout
    assert "synchronised" in proc.stdout and not proc.stderr.strip()


def test_table3_out_writes_the_figures_and_the_tables(tmp_path, capsys):
    out = tmp_path / "t3"
    assert main(["table3", "--quiet", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert f"wrote 7 files to {out}" in printed
    names = sorted(p.name for p in out.iterdir())
    assert names == sorted(
        [
            "table3.json",
            "table3.txt",
            "table3_comparison.png",
            "table3_dry_down.png",
            "table3_dry_up.png",
            "table3_wet_down.png",
            "table3_wet_up.png",
        ]
    )
    for png in out.glob("*.png"):
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000
    snapshot = json.loads((Path(__file__).parent / "snapshots" / "table3.json").read_text())["rows"][0]
    assert json.loads((out / "table3.json").read_text())["rows"][0]["duration_ms"] == snapshot["duration_ms"]
    assert (out / "table3.txt").read_text().strip().endswith("with the paper's sign: 6/14")
