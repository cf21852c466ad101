"""A plant at rest is held, not integrated (plant.rest): what it changes and what it must not."""

from dataclasses import astuple

import numpy as np
import pytest

from dctsim.plant import Plant, load_params, rest
from dctsim.plant import state as st


def _engage_then_idle(hold: bool, clutch: str = "wet", idle_ms: int = 600, disengage_ms: int = 0) -> Plant:
    """A wet/dry up-shift engagement, the solenoid off once engaged, ``idle_ms`` of idle, then (if given)
    ``disengage_ms`` with the idle solenoid energised and off again."""
    plant = Plant(load_params(clutch=clutch), "up", 0.25, trace_capacity_s=2.0, hold_at_rest=hold)
    plant.command(active=True)
    k = 0
    while not plant.engaged:
        k += 1
        plant.advance_to(k * 1e-3)
    plant.command()
    for _ in range(idle_ms):
        k += 1
        plant.advance_to(k * 1e-3)
    if disengage_ms:
        plant.command(idle=True)
        for _ in range(disengage_ms):
            k += 1
            plant.advance_to(k * 1e-3)
        plant.command()
        for _ in range(200):
            k += 1
            plant.advance_to(k * 1e-3)
    return plant


@pytest.mark.parametrize("clutch", ["wet", "dry"])
def test_an_engaged_plant_comes_to_rest_and_its_events_and_clock_are_those_of_integrating(clutch):
    held, integrated = _engage_then_idle(True, clutch), _engage_then_idle(False, clutch)
    assert held.resting and not integrated.resting
    assert held.events() == integrated.events()  # to the last digit: the rest comes after the events
    assert held.time == integrated.time
    a, b = held.trace(), integrated.trace()
    assert np.array_equal(a["time_s"], b["time_s"])  # the trace goes on at its interval while held
    assert np.array_equal(a["phase"], b["phase"])
    # what the hold leaves out is below the rest's thresholds (the decay it skips only shrinks)
    assert np.max(np.abs(a["velocity_m_s"] - b["velocity_m_s"])) < 2 * rest.REST_SLEEVE_SPEED
    for column in ("p_active_pa", "p_idle_pa", "ps_active_pa", "ps_idle_pa"):
        assert np.max(np.abs(a[column] - b[column])) < 2 * rest.REST_PRESSURE, column
    assert np.max(np.abs(a["position_m"] - b["position_m"])) < 1e-8
    assert astuple(held.sensors()) == pytest.approx(astuple(integrated.sensors()), abs=1e-4)  # as on the bus


def test_the_rest_skips_the_steps():
    """A held tick costs no plant steps: the step counter advances, the state does not move."""
    plant = _engage_then_idle(True, idle_ms=400)
    assert plant.resting
    before = plant.S.copy()
    steps = int(plant.M[st.STEP_COUNT])
    plant.advance_to(plant.time + 0.010)
    assert int(plant.M[st.STEP_COUNT]) == steps + round(0.010 / plant.dt)
    assert np.array_equal(plant.S[1:], before[1:]) and plant.S[st.TIME] == pytest.approx(
        before[st.TIME] + 0.010
    )


def test_a_command_wakes_a_held_plant_and_the_disengagement_is_that_of_integrating():
    held = _engage_then_idle(True, idle_ms=600, disengage_ms=150)
    integrated = _engage_then_idle(False, idle_ms=600, disengage_ms=150)
    assert len(held.episodes()) == len(integrated.episodes()) == 1
    assert held.sensors().sleeve_position_mm == pytest.approx(
        integrated.sensors().sleeve_position_mm, abs=1e-3
    )
    assert not held.engaged and not integrated.engaged
    assert held.sensors().sleeve_position_mm < 1.0  # back in neutral


def test_a_change_from_outside_wakes_a_held_plant():
    """The vehicle side's speeds change (or a gearbox writes the state): the held copy no longer matches."""
    plant = _engage_then_idle(True, idle_ms=400)
    assert plant.resting
    drag = plant.S[st.DRAG_TORQUE]
    plant.set_drive(plant.hub_speed * 1.1, None)
    plant.advance_to(plant.time + 0.001)
    assert plant.S[st.DRAG_TORQUE] != drag  # integrated: the drag on the faster gear, not the held value
    steps = int(plant.M[st.STEP_COUNT])
    plant.S[st.POSITION] -= 1e-3  # pulled back 1 mm from outside: the end-stop and detent act again
    plant.advance_to(plant.time + 0.001)
    assert int(plant.M[st.STEP_COUNT]) == steps + round(0.001 / plant.dt)
    assert plant.S[st.VELOCITY] != 0.0  # integrated: the sleeve moves


def test_a_free_gear_in_neutral_is_held_only_once_a_tick_changes_nothing():
    """In neutral the gear floats on its drag: only an exact standstill of the state is a rest there (a
    threshold would move the speed the next engagement starts from)."""
    plant = Plant(load_params(clutch="wet"), "up", 0.25)
    plant.advance_to(0.001)
    first = plant.S.copy()
    plant.advance_to(0.002)
    exact = np.array_equal(first[1:], plant.S[1:])
    plant.advance_to(0.003)
    assert plant.resting == exact
