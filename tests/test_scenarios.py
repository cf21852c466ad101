"""Scenario files: every shipped one loads and runs in batch; every kind of mistake names file and field."""

from __future__ import annotations

import subprocess
import sys

import pytest

from dctsim.ground.errors import ScenarioError
from dctsim.scenarios.format import Step, dump_scenario, load_scenario, shipped_scenarios
from dctsim.scenarios.run.batch import run_scenario

GOOD = """
name = "t"
[plant]
clutch = "wet"
shift = "up"
alignment = 0.25
[ecu]
strategy = "open-loop"
[run]
max_ms = 300
[[sequence]]
request = "engage"
"""


def test_shipped_scenarios_load_and_the_realistic_ones_engage_in_batch():
    table3 = shipped_scenarios("table3")
    realistic = shipped_scenarios("realistic")
    assert len(table3) == 36 and len(realistic) >= 3
    for path in realistic:  # each engages, or fails as its [expect] says (the cold start)
        sc = load_scenario(path)
        result, _ = run_scenario(sc)
        expected = sc.expect.engaged if sc.expect is not None and sc.expect.engaged is not None else True
        assert result.engaged == expected, (path.name, result.sync_state, result.fault_code)
        if not expected:
            assert (result.sync_state, result.fault_code) == (sc.expect.final_state, sc.expect.fault_code)


def test_a_late_request_delays_the_engagement_by_the_requester_schedule():
    sc = load_scenario(next(p for p in shipped_scenarios("realistic") if p.stem == "preselect_wet_up"))
    result, (gbx, veh, _tcu) = run_scenario(sc)
    assert veh.records[0]["request"] == "none" and veh.records[1]["requested_s"] == pytest.approx(0.05)
    assert gbx.plant.events()["cone_contact"] > 0.05  # nothing moves before the Engage request (plant clock)
    at_once, _ = run_scenario(sc.with_(steps=(Step("engage", 4, 0.0),)))
    # durations count from the request: the same engagement 50 ms later takes the same time
    assert result.phases["cone_contact"] == pytest.approx(at_once.phases["cone_contact"], abs=1e-3)


def test_dump_and_load_round_trip(tmp_path):
    for path in shipped_scenarios():
        sc = load_scenario(path)
        out = tmp_path / "s.toml"
        out.write_text(dump_scenario(sc))
        assert load_scenario(out).with_(path=None) == sc.with_(path=None)


@pytest.mark.parametrize(
    "text, needle",
    [
        (GOOD + "bogus = 1\n", "bogus: unknown field"),
        (GOOD.replace('clutch = "wet"', 'clutch = "damp"'), "plant.clutch: 'damp' is not one of wet, dry"),
        (GOOD.replace("alignment = 0.25", "alignment = 1.5"), "plant.alignment: 1.5 is outside [0, 1)"),
        (GOOD.replace("alignment = 0.25", 'alignment = "half"'), "plant.alignment: expected float, got str"),
        (GOOD.replace('strategy = "open-loop"', 'strategy = "magic"'), "ecu.strategy: 'magic' is not one of"),
        (GOOD.replace("max_ms = 300", "max_ms = -1"), "run.max_ms: must be > 0"),
        (GOOD.replace('request = "engage"', 'request = "jump"'), "sequence[0].request: 'jump' is not one of"),
        (
            GOOD.replace('request = "engage"', 'request = "engage"\nspeed = 3'),
            "sequence[0].speed: unknown field",
        ),
        (GOOD.replace("[run]", "[run]\nclock = 3"), "run.clock: expected str, got int"),
        (GOOD + "[[", "TOML syntax error"),
    ],
)
def test_bad_scenario_names_file_and_field(tmp_path, text, needle):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ScenarioError) as err:
        load_scenario(path)
    assert str(err.value).startswith(str(path)) and needle in str(err.value)


def test_bad_scenario_on_the_command_line_is_one_line_exit_2(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text(GOOD.replace('shift = "up"', 'shift = "sideways"'))
    proc = subprocess.run(
        [sys.executable, "-m", "dctsim", "run", str(path)], capture_output=True, text=True, timeout=60
    )
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0 and "plant.shift" in proc.stderr and str(path) in proc.stderr
    assert not (tmp_path / "dctsim-out").exists()


@pytest.mark.parametrize(
    "args, needle",
    [
        (["plant"], "no bus: give --bus"),
        (["plant", "--bus", "ws://10.0.0.1:5000/"], "only loopback addresses"),
        (["plant", "--bus", "nosuchcan:0"], "unknown python-can interface 'nosuchcan'"),
        (["ecu", "--bus", "ws://127.0.0.1:9/"], "cannot open"),
        (["run", "scenarios/files/table3/wet_up_open_loop_a25.toml", "--bus", "virtual"], "in-process only"),
        (["run", "scenarios/files/table3/wet_up_open_loop_a25.toml", "--log", "x.pdf"], "unknown log format"),
    ],
)
def test_bad_bus_and_node_options_are_one_line_exit_2(args, needle, tmp_path):
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "dctsim",
            *args,
            *(["--out", str(tmp_path / "o")] if args[0] == "run" else []),
        ],
        capture_output=True,
        text=True,
        timeout=60,
        env={"PATH": "/usr/bin:/bin"} | _pyenv(),
    )
    assert proc.returncode == 2, proc.stderr
    assert needle in proc.stderr and proc.stderr.strip().count("\n") == 0, proc.stderr


def _pyenv():
    import os

    return {k: v for k, v in os.environ.items() if k != "DCTSIM_BUS"}


def _realistic(stem):
    return load_scenario(next(p for p in shipped_scenarios("realistic") if p.stem == stem))


def test_cold_oil_is_slower_to_synchronise_and_to_reach_the_cone_than_warm_oil():
    """Cool oil (50 °C: the cones' film ×2.0, the clutch pack's drag ×1.34; 15.5 bar): the lower supply
    reaches the cone later, and the larger clutch drag — which in an up-shift pulls the gear towards the
    faster drum — makes the cone work longer against it."""
    sc = _realistic("cold_oil_wet_up")
    cold, _ = run_scenario(sc)
    warm, _ = run_scenario(sc.with_(param_set={}))
    assert cold.engaged and warm.engaged
    assert cold.phases["cone_contact"] > warm.phases["cone_contact"]
    sync = {
        k: r.phases["synchronised"] - r.phases["cone_contact"] for k, r in (("cold", cold), ("warm", warm))
    }
    assert sync["cold"] > 1.2 * sync["warm"]
    assert cold.duration_ms > warm.duration_ms + 12  # ms: 113.3 against 93.7


def test_a_worn_pump_and_glazed_cone_synchronise_as_much_slower_as_the_cone_torque_is_lower():
    """Dry down-shift, supply 14 instead of 18.27 bar and μ_C 0.10 instead of 0.12: the cone torque
    scales with μ_C times the cylinder pressure (∝ supply at rest), so with the small dry drag the
    synchronising phase lasts about (0.12·18.27)/(0.10·14) = 1.57 times as long."""
    sc = _realistic("worn_pump_dry_down")
    worn, _ = run_scenario(sc)
    new, _ = run_scenario(sc.with_(param_set={}))
    assert worn.engaged and new.engaged
    ratio = (worn.phases["synchronised"] - worn.phases["cone_contact"]) / (
        new.phases["synchronised"] - new.phases["cone_contact"]
    )
    assert ratio == pytest.approx((0.12 * 18.27) / (0.10 * 14.0), rel=0.08)
