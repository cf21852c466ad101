"""The README's and the docs' example outputs are what the commands print today (tests/docs_examples.py makes
them; ``python tests/docs_examples.py --write`` after a change that moves them), and the README's fault table
states the reaction times the fault scenarios give."""

from __future__ import annotations

import re
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

import docs_examples  # noqa: E402 — the generator lives beside the tests, a script of its own


def test_every_generated_block_is_what_its_command_makes():
    assert docs_examples.stale() == []


def _fault_rows():
    rows = []
    for line in (ROOT / "README.md").read_text(encoding="utf-8").splitlines():
        m = re.match(r"\| .*\(`(\w+)`\) \| .* \| ([\d.]+) ms(?:; vented\* ([\d.]+) ms)? \|", line)
        if m:
            rows.append((m.group(1), float(m.group(2)), float(m.group(3)) if m.group(3) else None))
    return rows


FOLDERS = (ROOT / "scenarios" / "files" / "faults", ROOT / "scenarios" / "files" / "gearbox")


def test_the_readme_lists_every_fault_scenario():
    shipped = {p.stem for folder in FOLDERS for p in folder.glob("*.toml")}
    assert {name for name, _, _ in _fault_rows()} == shipped


@pytest.mark.parametrize("name, detected_ms, vented_ms", _fault_rows())
def test_the_readmes_fault_table_gives_the_times_the_scenario_shows(name, detected_ms, vented_ms):
    from dctsim.scenarios.format import load_scenario
    from dctsim.scenarios.run import batch

    (path,) = [folder / f"{name}.toml" for folder in FOLDERS if (folder / f"{name}.toml").exists()]
    sc = load_scenario(path)
    details = " ".join(c.detail for c in batch.run(sc).checks)
    times = [
        float(t)
        for t in re.findall(r"([\d.]+) ms after the fault|after ([\d.]+) ms", details)
        for t in t
        if t
    ]
    assert detected_ms in times, details
    if vented_ms is not None:
        cylinders = "every rail's cylinders" if sc.gearbox else "both cylinders"
        assert f"{cylinders} < 10 % supply after {vented_ms:.1f} ms" in details, details


def _final_reactions():
    """The single synchroniser's rows whose reaction names the TCU's end: (scenario, state, fault)."""
    rows = []
    for line in (ROOT / "README.md").read_text(encoding="utf-8").splitlines():
        m = re.match(r"\| .*\(`(\w+)`\) \| .* \| .* \| [^|]*?(SafeState|Failed)[^|`]*`(\w+)`", line)
        if m and (FOLDERS[0] / f"{m.group(1)}.toml").exists():
            rows.append(m.groups())
    return rows


@pytest.mark.parametrize("name, state, fault", _final_reactions())
def test_the_readmes_fault_table_gives_the_state_and_fault_the_tcu_ends_in(name, state, fault):
    """The reaction column as the run ends: the table said a stuck sensor ends in EngagementTimeout; the
    TCU ended in DisengagementTimeout (its retry's return to neutral could not see neutral)."""
    from dctsim.scenarios.format import load_scenario
    from dctsim.scenarios.run import batch

    last = batch.run(load_scenario(FOLDERS[0] / f"{name}.toml")).engagements[-1]
    assert (last.sync_state, last.fault_code) == (state, fault)


def _fault_sequences():
    """The single synchroniser's rows: (scenario, the TCU faults its reaction column names, in order)."""
    from dctsim.scenarios.format.faults import codec_of_the_contract

    names = set(codec_of_the_contract().choices("TCU_SyncStatus", "FaultCode").values()) - {"None"}
    rows = []
    for line in (ROOT / "README.md").read_text(encoding="utf-8").splitlines():
        m = re.match(r"\| .*\(`(\w+)`[^|]*\) \| [^|]* \| [^|]* \| ([^|]*) \|$", line)
        if m and (FOLDERS[0] / f"{m.group(1)}.toml").exists():
            rows.append((m.group(1), [n for n in re.findall(r"`(\w+)`", m.group(2)) if n in names]))
    return rows


@pytest.mark.parametrize("name, sequence", _fault_sequences())
def test_the_readmes_fault_table_names_the_faults_the_tcu_logs_in_their_order(name, sequence, tmp_path):
    """Every TCU fault the run logs, once each in the order of first occurrence, is the reaction column's
    list: the gearbox process killed also times the pressures out; a sensor stuck at the ring times the
    engagement out before the push back shows it."""
    import json

    from dctsim.scenarios.format import load_scenario
    from dctsim.scenarios.run import batch

    batch.run(load_scenario(FOLDERS[0] / f"{name}.toml"), out=tmp_path)
    summary = tmp_path / "TCU.json"  # absent when the TCU is the node killed
    log = json.loads(summary.read_text())["fault_log"] if summary.exists() else []
    assert list(dict.fromkeys(e["fault"] for e in log)) == sequence


def test_the_final_fault_is_checked_apart_from_any_fault_logged():
    """[expect] fault_code is a fault logged at any time; final_fault the one the TCU ends with: the stuck
    sensor's scenario with the table's old claim fails."""
    import dataclasses

    from dctsim.scenarios.format import load_scenario
    from dctsim.scenarios.run import batch

    sc = load_scenario(FOLDERS[0] / "sleeve_stuck_at_ring.toml")
    assert sc.expect is not None and sc.expect.final_fault == "SleevePositionStuck"
    assert all(c.ok for c in batch.run(sc).checks)
    claimed = sc.with_(expect=dataclasses.replace(sc.expect, final_fault="EngagementTimeout"))
    failed = [c for c in batch.run(claimed).checks if not c.ok]
    assert [(c.what, c.detail) for c in failed] == [
        ("TCU's fault at the end is EngagementTimeout", "it is SleevePositionStuck")
    ]
