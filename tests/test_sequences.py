"""Shift sequences: engage, disengage back to neutral, vehicle-side changes, engage again — one run."""

import pytest

from dctsim.ecu import FaultCode, SyncRequest, SyncState, load_calibration
from dctsim.ecu.controller import SyncController
from dctsim.ecu.strategies import make_strategy
from dctsim.ground.errors import ScenarioError
from dctsim.plant import Plant, load_params
from dctsim.plant import state as dyn
from dctsim.scenarios.format import Step, load_scenario, shipped_scenarios
from dctsim.scenarios.run.batch import run_sequence

SEQUENCES = shipped_scenarios("sequences")


def _run(name):
    sc = load_scenario(next(p for p in SEQUENCES if p.stem == name))
    return sc, run_sequence(sc)


def test_shipped_sequences_serve_every_request():
    assert len(SEQUENCES) >= 2
    for path in SEQUENCES:
        sc = load_scenario(path)
        results, (gbx, veh, _tcu) = run_sequence(sc)
        engages = [s for s in sc.steps if s.request == "engage"]
        assert len(results) == len(engages) >= 2
        assert all(r.engaged and r.sync_state == "Engaged" for r in results), path.name
        outcomes = [s["outcome"] for s in veh.summary()["steps"]]
        assert outcomes == [
            {"engage": "engaged", "disengage": "neutral", "none": "done"}[s.request] for s in sc.steps
        ], path.name
        # one plant episode per engagement that was withdrawn again, plus the one still engaged (if any)
        assert len(gbx.plant.episodes()) == len(engages)


def test_disengagement_frees_the_gear_and_the_detent_holds_neutral():
    sc, (results, (gbx, _veh, tcu)) = _run("preselect_cancel_then_downshift_wet")
    plant = gbx.plant
    cal = tcu.tcu.cal
    assert sc.steps[-1].request == "disengage"
    assert abs(plant.sensors().sleeve_position_mm) < cal.neutral_window_mm
    assert plant.M[dyn.RING] == dyn.RING_FREE and plant.M[dyn.LOCKED] == 0
    assert tcu.tcu.state == SyncState.IDLE
    # both solenoids off at the end, and nothing engaged: the plant says so too
    assert not plant.engaged and plant.phase == "presync"
    # slip free again: the first disengagement let drag pull the gear away from hub speed (it was 0 engaged)
    assert (
        results[1].slip_at_hub_contact_rad_s is not None and abs(results[1].slip_at_hub_contact_rad_s) > 1.0
    )


def test_vehicle_side_change_reverses_the_slip_for_the_down_shift_preparation():
    _sc, (results, (gbx, veh, _tcu)) = _run("preselect_cancel_then_downshift_wet")
    first, second = results
    # 3rd engaged: the gear runs ahead of the hub (slip > 0); after 3→5 it has been dragged below (slip < 0)
    assert first.slip_at_hub_contact_rad_s > 0 > second.slip_at_hub_contact_rad_s
    changes = gbx.summary()["drive_changes"]
    assert changes and changes[-1][1:] == [2400.0, 5]
    assert gbx.plant.hub_speed == pytest.approx(2400 * 2 * 3.141592653589793 / 60, rel=1e-9)
    # durations count from each Engage request, not from t = 0
    requested_ms = [r["requested_s"] for r in veh.summary()["steps"] if r["request"] == "engage"][1] * 1e3
    assert 0 < second.phases["cone_contact"] < second.duration_ms < requested_ms / 2


def test_given_alignment_applies_to_its_engagement_only():
    sc, (results, _) = _run("preselect_cancel_then_downshift_wet")
    steps = list(sc.steps)
    i = max(k for k, s in enumerate(steps) if s.request == "engage")
    other = sc.with_(steps=(*steps[:i], Step(**{**steps[i].__dict__, "alignment": 0.3}), *steps[i + 1 :]))
    results_b, _ = run_sequence(other)
    assert results_b[0].duration_ms == results[0].duration_ms  # first engagement untouched
    assert results_b[1].phases != results[1].phases  # the later one sees the other alignment


def _controller(**overrides):
    cal = load_calibration(overrides=overrides or None)
    return SyncController(make_strategy("open-loop", cal), cal), cal


def test_disengage_pushes_out_then_coasts_into_neutral():
    ctl, cal = _controller()
    ctl.state = SyncState.ENGAGED
    cmds = []
    path = [8.9] * 3 + [8.9 - 0.4 * k for k in range(1, 22)] + [0.1] * 20
    for k, x in enumerate(path):
        cmds.append((x, ctl.fast_task(k * 1e-3, x, SyncRequest.DISENGAGE)))
    assert all(c.idle and not c.active for x, c in cmds if x > cal.disengage_release_mm)
    assert all(not c.idle and not c.active for x, c in cmds if x <= cal.disengage_release_mm)
    assert ctl.state == SyncState.IDLE
    assert ctl.records[-1]["request"] == "disengage" and ctl.records[-1]["state"] == "IDLE"


def test_a_sleeve_stuck_outside_neutral_gets_a_kick_towards_neutral():
    ctl, cal = _controller()
    ctl.state = SyncState.ENGAGED
    cmds = [ctl.fast_task(k * 1e-3, 2.0, SyncRequest.DISENGAGE) for k in range(40)]
    first_kick = next(k for k, c in enumerate(cmds) if c.idle)
    assert cal.rest_hold_ms <= first_kick <= cal.rest_hold_ms + cal.velocity_span_ms + 1
    kick = [c.idle for c in cmds[first_kick : first_kick + cal.disengage_kick_ms]]
    assert all(kick) and not cmds[first_kick + cal.disengage_kick_ms].idle
    ctl2, _ = _controller()
    ctl2.state = SyncState.ENGAGED
    cmds = [ctl2.fast_task(k * 1e-3, -2.0, SyncRequest.DISENGAGE) for k in range(20)]
    assert any(c.active for c in cmds) and not any(
        c.idle for c in cmds
    )  # overshot: pushed back the other way


def test_disengagement_that_never_reaches_neutral_fails_and_says_why():
    ctl, _cal = _controller(**{"monitoring.disengagement_timeout_ms": 50})
    ctl.state = SyncState.ENGAGED
    for k in range(80):
        cmd = ctl.fast_task(k * 1e-3, 8.9, SyncRequest.DISENGAGE)  # sleeve jammed in the gear
    assert ctl.state == SyncState.FAILED and ctl.fault == FaultCode.DISENGAGEMENT_TIMEOUT
    assert not cmd.active and not cmd.idle
    assert ctl.records[-1]["state"] == "FAILED" and ctl.records[-1]["fault"] == "DISENGAGEMENT_TIMEOUT"


def test_plant_withdrawal_resets_the_ring_and_starts_a_new_episode():
    params = load_params(clutch="dry")
    plant = Plant(params, "up", 0.25, trace=False)
    plant.command(active=True)
    t = 0.0
    while not plant.engaged and t < 0.4:
        t += 1e-3
        plant.advance_to(t)
    assert plant.engaged and plant.M[dyn.RING] == dyn.RING_PASSED
    plant.command(idle=True)
    while plant.sensors().sleeve_position_mm > 1.0 and t < 0.8:
        t += 1e-3
        plant.advance_to(t)
    plant.command()
    assert plant.M[dyn.RING] == dyn.RING_FREE and plant.M[dyn.LOCKED] == 0
    episodes = plant.episodes()
    assert len(episodes) == 1 and episodes[0]["engaged"] is not None
    assert plant.events()["cone_contact"] is None  # the current episode is fresh


@pytest.mark.parametrize(
    "step, needle",
    [
        ('request = "disengage"\nalignment = 0.3', "only an engage step has an alignment"),
        ('request = "none"\nramp_ms = 10', "ramp_ms: needs output_rpm"),
        ('request = "none"\nengaged_gear = 4', "engaged_gear: must be 3, 5"),
        ('request = "none"\noutput_rpm = -5', "output_rpm: must be in [0, 16000] rpm"),
        ('request = "park"', "'park' is not one of engage, disengage, none"),
    ],
)
def test_bad_sequence_steps_are_named(tmp_path, step, needle):
    path = tmp_path / "s.toml"
    path.write_text(f'[plant]\nclutch = "wet"\n[[sequence]]\nrequest = "engage"\n[[sequence]]\n{step}\n')
    with pytest.raises(ScenarioError) as err:
        load_scenario(path)
    assert str(path) in str(err.value) and "sequence[1]" in str(err.value) and needle in str(err.value)
