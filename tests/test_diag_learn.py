"""The hub-contact position learn (RoutineControl 0x0203), with udsoncan as the tester: the positions it
reports against the plant's own geometry (X₀, X_C of its parameter file), the sleeve back in neutral, the
conditions it needs and a vehicle request that ends it."""

from __future__ import annotations

import pytest
from udsoncan.exceptions import NegativeResponseException

import dctsim
from dctsim.ecu import learn
from dctsim.plant import load_params
from dctsim.plant.params import CLUTCH_FILES

LEARN = 0x0203


def results(tester) -> tuple[int, float | None, float | None, int]:
    record = tester.get_routine_result(LEARN).service_data.routine_status_record
    status, ring, hub, reason = record[0], record[1:3], record[3:5], record[5]

    def mm(raw: bytes) -> float | None:
        value = int.from_bytes(raw, "big")
        return None if value == learn.NOT_FOUND else value / 1e3

    return status, mm(ring), mm(hub), reason


def run_learn(rig) -> tuple[int, float | None, float | None, int]:
    tester = rig.diag
    tester.start_routine(LEARN)
    for _ in range(80):  # ≤ 4 s of simulated time
        rig.step(50)
        found = results(tester)
        if found[0] != learn.RUNNING:
            return found
    raise AssertionError("the learn did not end")


@pytest.mark.parametrize("clutch", ["dry", "wet"])
def test_the_learn_finds_the_ring_and_the_hub_chamfers_and_returns_to_neutral(clutch):
    params = load_params(CLUTCH_FILES[clutch])
    cone_mm, hub_mm = params.cone_contact * 1e3, params.hub_contact * 1e3
    with dctsim.Rig(clutch=clutch, shift="up", alignment=0.25) as rig:
        rig.step(20)
        rig.diag.change_session(3)
        rig.diag.unlock_security_access(1)
        status, ring, hub, reason = run_learn(rig)
        assert (status, reason) == (learn.COMPLETED, 0)
        assert ring == pytest.approx(cone_mm, abs=0.05)  # held by the ring while it synchronises
        assert hub is not None and hub_mm - 0.5 <= hub <= hub_mm + 0.3  # docs/physics.md: the accuracy
        assert abs(rig.plant.sleeve_mm) < 0.5 and not rig.plant.engaged
        assert rig.signal("TCU_SyncStatus.SyncState") == "Idle"


def test_the_learn_needs_neutral_and_a_quiet_vehicle_and_yields_to_a_request():
    with dctsim.Rig(clutch="wet", shift="up", alignment=0.25) as rig:
        tester = rig.diag
        tester.change_session(3)
        tester.unlock_security_access(1)
        with pytest.raises(NegativeResponseException) as never:
            tester.get_routine_result(LEARN)
        assert never.value.response.code == 0x24  # no learn started yet
        rig.send("VEH_ShiftRequest", SyncRequest="Engage", TargetGear=4)
        rig.wait_for("TCU_SyncStatus.SyncState", "Engaged", within_ms=500)
        with pytest.raises(NegativeResponseException) as refused:
            tester.start_routine(LEARN)
        assert refused.value.response.code == 0x22  # engaged, and the vehicle asks
        rig.send("VEH_ShiftRequest", SyncRequest="Disengage", TargetGear=4)
        rig.wait_for("TCU_SyncStatus.SyncState", "Idle", within_ms=400)
        rig.send("VEH_ShiftRequest", SyncRequest="None")
        rig.step(50)
        tester.start_routine(LEARN)
        rig.step(30)  # on its way to the ring
        assert results(tester)[0] == learn.RUNNING and rig.plant.sleeve_mm > 0.5
        rig.send("VEH_ShiftRequest", SyncRequest="Engage", TargetGear=4)
        rig.wait_for("TCU_SyncStatus.SyncState", "Engaged", within_ms=1000)  # served after the learn
        status, _, hub, reason = results(tester)
        assert (status, hub, reason) == (learn.ABORTED, None, learn.REASONS["vehicle request"])
