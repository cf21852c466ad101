"""dctsim sweep: grids and Monte Carlo draws, local pool and Dask, identical tables, resume."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from dctsim.ground.errors import SweepError
from dctsim.scenarios.reports.sweep_plots import plot_sweep
from dctsim.scenarios.studies.sweep import (
    PARTIAL,
    check_base,
    load_spec,
    read_rows,
    row_inputs,
    run_row,
    run_sweep,
)
from dctsim.scenarios.studies.table3 import ALIGNMENTS, PAPER_MS

SMALL = """
[sweep]
name = "small"
seed = 11
samples = 6
[base]
clutch = "wet"
shift = "up"
[grid]
strategy = ["open-loop", "sleeve-override"]
[random]
alignment = { uniform = [0.0, 1.0] }
"plant.cone.friction_dynamic" = { normal = [0.12, 0.01] }
"plant.drag.scale" = { uniform = [0.8, 1.2] }
"ecu.override.stop_speed_mm_s" = { uniform = [15.0, 35.0] }
"""


def _spec(tmp_path, text=SMALL, name="s.toml"):
    path = tmp_path / name
    path.write_text(text)
    return load_spec(path)


def test_rows_are_a_pure_function_of_seed_and_index(tmp_path):
    spec = _spec(tmp_path)
    assert spec.rows == 12
    a = [row_inputs(spec, i) for i in range(spec.rows)]
    assert a == [row_inputs(spec, i) for i in reversed(range(spec.rows))][::-1]
    assert [r["strategy"] for r in a] == ["open-loop"] * 6 + ["sleeve-override"] * 6
    assert len({r["alignment"] for r in a}) == 12 and all(0 <= r["alignment"] < 1 for r in a)
    other = _spec(tmp_path, SMALL.replace("seed = 11", "seed = 12"), "t.toml")
    assert row_inputs(other, 0) != a[0]


@pytest.mark.slow
def test_dask_local_cluster_and_local_pool_give_identical_tables(tmp_path):
    distributed = pytest.importorskip("dask.distributed")
    spec = _spec(tmp_path)
    pool = run_sweep(spec, tmp_path / "pool", workers=2)
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address="127.0.0.1:0"
    ) as cluster:
        assert cluster.scheduler_address.startswith("tcp://127.0.0.1:")
        dask = run_sweep(spec, tmp_path / "dask", scheduler=cluster.scheduler_address)
    one = run_sweep(spec, tmp_path / "one", workers=1, chunk=5)
    assert one.rows == pool.rows == dask.rows
    table = (tmp_path / "pool" / "results.csv").read_text()
    assert (
        table
        == (tmp_path / "dask" / "results.csv").read_text()
        == (tmp_path / "one" / "results.csv").read_text()
    )
    assert len(table.splitlines()) == 13 and dask.workers == 2
    rows = read_rows(tmp_path / "pool" / "results.csv")
    assert len({r["duration_ms"] for r in rows}) > 6  # the draws matter
    assert {s["strategy"] for s in pool.summary} == {"open-loop", "sleeve-override"}


def test_a_plant_choice_parameter_is_a_categorical_axis(tmp_path):
    spec = _spec(
        tmp_path,
        """
[base]
clutch = "wet"
shift = "up"
strategy = "sleeve-override"
alignment = 0.25
[grid]
"plant.hydraulics.override_inputs" = ["solenoid", "ideal-valve"]
""",
    )
    run_sweep(spec, tmp_path / "o", workers=1)
    rows = read_rows(tmp_path / "o" / "results.csv")
    assert [r["plant.hydraulics.override_inputs"] for r in rows] == ["solenoid", "ideal-valve"]
    assert all(r["engaged"] and int(r["overrides"]) >= 1 for r in rows)
    assert rows[0]["duration_ms"] - rows[1]["duration_ms"] > 20.0  # the idealised override recovers sooner


def test_full_range_alignment_curve_passes_through_the_paper_points(tmp_path):
    spec = load_spec(Path(__file__).parents[1] / "scenarios/files/sweeps/alignment_wet_up.toml")
    spec = type(spec)(
        spec.name,
        spec.seed,
        spec.samples,
        spec.base,
        (("strategy", ("open-loop",)), spec.grid[1]),
        spec.random,
        spec.path,
    )
    result = run_sweep(spec, tmp_path / "curve", workers=2)
    plot_sweep(result, tmp_path / "curve")
    rows = result.rows
    assert len(rows) == 200 and all(r["engaged"] for r in rows)
    xs = np.array([r["alignment"] for r in rows])
    ys = np.array([r["duration_ms"] for r in rows])
    for alignment, paper in zip(ALIGNMENTS, PAPER_MS[("wet", "open-loop", "up")], strict=True):
        ours = float(np.interp(alignment, xs, ys))
        assert abs(ours - paper) / paper <= 0.05, (alignment, ours, paper)  # Table 3's ±5 %
    assert (tmp_path / "curve" / "duration_vs_alignment.png").stat().st_size > 10_000


@pytest.mark.slow
def test_an_interrupted_sweep_keeps_its_rows_and_resumes_to_the_same_table(tmp_path):
    spec_path = tmp_path / "mc.toml"
    spec_path.write_text(SMALL.replace("samples = 6", "samples = 60"))
    out = tmp_path / "mc"
    cmd = [
        sys.executable,
        "-m",
        "dctsim",
        "sweep",
        str(spec_path),
        "--out",
        str(out),
        "--workers",
        "1",
        "--no-plots",
    ]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            if (out / PARTIAL).exists() and len(read_rows(out / PARTIAL)) >= 10:
                break
            time.sleep(0.05)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130, err
    kept = read_rows(out / PARTIAL)
    assert 10 <= len(kept) < 120 and "run the same command again to resume" in err
    assert not (out / "results.csv").exists()
    resumed = subprocess.run([*cmd, "--json", "--quiet"], capture_output=True, text=True, timeout=300)
    assert resumed.returncode == 0, resumed.stderr
    import json

    doc = json.loads(resumed.stdout)
    assert doc["resumed_rows"] >= len(kept) and doc["rows"] == 120
    fresh = run_sweep(load_spec(spec_path), tmp_path / "fresh", workers=2)
    assert (out / "results.csv").read_text() == (tmp_path / "fresh" / "results.csv").read_text()
    assert not (out / PARTIAL).exists() and len(fresh.rows) == 120


@pytest.mark.parametrize(
    "edit, needle",
    [
        (lambda t: t + "[bogus]\n", "bogus: unknown section"),
        (lambda t: t.replace("samples = 6", "samples = 0"), "sweep.samples: must be a whole number ≥ 1"),
        (
            lambda t: t.replace('"plant.drag.scale"', '"plant.cone.nope"'),
            "unknown plant parameter 'cone.nope'",
        ),
        (
            lambda t: t.replace('"ecu.override.stop_speed_mm_s"', '"ecu.nope"'),
            "unknown calibration key 'nope'",
        ),
        (lambda t: t.replace("uniform = [0.0, 1.0]", "uniform = [1.0, 0.0]"), "low must be below high"),
        (
            lambda t: t.replace('["open-loop", "sleeve-override"]', '["open-loop", "psychic"]'),
            "'psychic' is not one of",
        ),
        (
            lambda t: t.replace("[grid]", "[grid]\nalignment = { from = 0, to = 1, steps = 5 }"),
            "alignment 1 is outside",
        ),
        (
            lambda t: t.replace('clutch = "wet"', 'clutch = "wet"\nset = { "cone.friction_dynamic" = 9 }'),
            "base:",
        ),
        (lambda t: t.replace("seed = 11", "seed = 11 = 2"), "TOML syntax error"),
        (
            lambda t: t.replace(
                "[grid]", '[grid]\n"plant.hydraulics.override_inputs" = ["solenoid", "magic"]'
            ),
            "'magic' is not one of solenoid, ideal-valve, ideal-cylinder, ideal-push-back",
        ),
        (
            lambda t: t + '"plant.hydraulics.override_inputs" = { uniform = [0, 1] }\n',
            "is categorical: use choice",
        ),
    ],
)
def test_bad_sweep_files_are_one_line_errors(tmp_path, edit, needle):
    path = tmp_path / "bad.toml"
    path.write_text(edit(SMALL))
    with pytest.raises(SweepError) as err:
        load_spec(path)
    assert str(path) in str(err.value) and needle in str(err.value)
    res = subprocess.run(
        [sys.executable, "-m", "dctsim", "sweep", str(path), "--out", str(tmp_path / "o")],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert res.returncode == 2 and needle in res.stderr and "Traceback" not in res.stderr
    assert not (tmp_path / "o").exists()


def test_a_remote_scheduler_is_refused_without_allow_remote(tmp_path):
    spec = _spec(tmp_path)
    with pytest.raises(SweepError, match="not a loopback address"):
        run_sweep(spec, tmp_path / "x", scheduler="tcp://10.1.2.3:8786")


def test_drawn_values_out_of_range_are_invalid_rows_not_a_crash(tmp_path):
    text = SMALL.replace("{ normal = [0.12, 0.01] }", "{ normal = [0.12, 0.5] }")  # friction often < 0
    result = run_sweep(_spec(tmp_path, text), tmp_path / "inv", workers=1)
    bad = [r for r in result.rows if r["error"]]
    assert bad and all("cone.friction_dynamic" in r["error"] and not r["engaged"] for r in bad)
    assert sum(s["invalid"] for s in result.summary) == len(bad)


def test_parquet_table_matches_the_csv_when_pyarrow_is_installed(tmp_path):
    pq = pytest.importorskip("pyarrow.parquet")
    result = run_sweep(_spec(tmp_path), tmp_path / "pq", workers=1)
    table = pq.read_table(tmp_path / "pq" / "results.parquet").to_pylist()
    assert table == result.rows == read_rows(tmp_path / "pq" / "results.csv")


def test_an_unreachable_scheduler_is_one_line_and_leaves_no_files(tmp_path):
    pytest.importorskip("dask.distributed")
    import socket

    with socket.socket() as s:  # a loopback port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    path = tmp_path / "s.toml"
    path.write_text(SMALL)
    res = subprocess.run(
        [
            sys.executable,
            "-m",
            "dctsim",
            "sweep",
            str(path),
            "--scheduler",
            f"tcp://127.0.0.1:{port}",
            "--connect-timeout",
            "1",
            "--out",
            str(tmp_path / "o"),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert res.returncode == 2 and len(lines) == 1 and f"127.0.0.1:{port}" in lines[0], res.stderr
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize(
    "path",
    sorted((Path(__file__).parents[1] / "scenarios/files/sweeps").glob("*.toml")),
    ids=lambda p: p.name,
)
def test_every_shipped_sweep_spec_is_valid(path):
    spec = load_spec(path)
    check_base(spec)
    assert spec.rows > 0
    for index in (0, spec.rows - 1):  # every axis value of the first and last row is one the runner accepts
        assert set(row_inputs(spec, index)) >= set(spec.axes())


def test_a_row_whose_plant_diverges_is_an_error_row_not_a_crash(tmp_path, monkeypatch):
    from dctsim.ground.errors import PlantDiverged

    def diverge(*args, **kwargs):
        raise PlantDiverged("plant diverged at t = 75.0 ms: slip -137 rad/s, tool -1.072e+04 rad/s")

    monkeypatch.setattr("dctsim.scenarios.run.batch.run_engagement", diverge)
    row = run_row(_spec(tmp_path), 0)
    assert row["engaged"] is False and row["error"].startswith("plant diverged at t = 75.0 ms")
    assert row["duration_ms"] is None


def _percentile(values, q):
    """The q-th percentile with linear interpolation between closest ranks (numpy's default), written out."""
    xs = sorted(values)
    h = (len(xs) - 1) * q / 100.0
    lo = int(h)
    return xs[lo] + (h - lo) * (xs[min(lo + 1, len(xs) - 1)] - xs[lo])


def test_the_summary_statistics_are_those_of_the_table(tmp_path):
    import csv
    import json

    spec = _spec(tmp_path, SMALL.replace("samples = 6", "samples = 25"))
    run_sweep(spec, tmp_path / "st", workers=1)
    rows = list(csv.DictReader((tmp_path / "st" / "results.csv").open()))
    summary = json.loads((tmp_path / "st" / "summary.json").read_text())["summary"]
    assert {s["strategy"] for s in summary} == {"open-loop", "sleeve-override"}
    for s in summary:
        mine = [r for r in rows if r["strategy"] == s["strategy"]]
        done = [float(r["duration_ms"]) for r in mine if r["engaged"] == "true" and not r["error"]]
        assert s["rows"] == len(mine) == 25 and s["engaged"] == len(done) > 20
        assert s["mean_ms"] == pytest.approx(sum(done) / len(done), abs=1e-4)
        assert s["p50_ms"] == pytest.approx(_percentile(done, 50), abs=1e-4)
        assert s["p95_ms"] == pytest.approx(_percentile(done, 95), abs=1e-4)
        assert s["max_ms"] == pytest.approx(max(done), abs=1e-4)
        assert s["p95_ms"] > s["p50_ms"]  # the draws spread: the two are told apart
        valid = [r for r in mine if not r["error"]]
        assert s["failure_rate"] == pytest.approx(
            sum(r["engaged"] != "true" for r in valid) / len(valid), abs=1e-6
        )


def _interrupted(spec, out, kept):
    """The folder an interrupted sweep leaves: its first ``kept`` rows and the sweep's fingerprint."""
    import json

    from dctsim.scenarios.studies.sweep.rows import rows_csv

    full = run_sweep(spec, out.parent / f"{out.name}-full", workers=1)
    out.mkdir()
    (out / PARTIAL).write_text(rows_csv(spec, full.rows[:kept]))
    (out / "sweep.meta.json").write_text(
        json.dumps({"name": spec.name, "fingerprint": spec.fingerprint(), "rows": spec.rows})
    )
    return full


def test_a_changed_sweep_file_is_refused_and_fresh_starts_over(tmp_path):
    spec = _spec(tmp_path)
    out = tmp_path / "o"
    full = _interrupted(spec, out, kept=5)
    changed = _spec(tmp_path, SMALL.replace("seed = 11", "seed = 99"), "changed.toml")
    with pytest.raises(SweepError, match=r"rows of a different sweep .* use --fresh"):
        run_sweep(changed, out, workers=1)
    assert len(read_rows(out / PARTIAL)) == 5  # refused: nothing mixed in, nothing lost
    fresh = run_sweep(changed, out, workers=1, fresh=True)
    clean = run_sweep(changed, tmp_path / "clean", workers=1)
    assert fresh.resumed == 0 and fresh.rows == clean.rows != full.rows
    assert (out / "results.csv").read_text() == (tmp_path / "clean" / "results.csv").read_text()
    again = tmp_path / "again"
    _interrupted(spec, again, kept=5)
    resumed = run_sweep(spec, again, workers=1)  # the same file: the five rows are kept, the rest run
    assert resumed.resumed == 5 and resumed.rows == full.rows
