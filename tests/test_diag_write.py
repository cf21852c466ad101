"""WriteDataByIdentifier of the TCU's calibration values and ECUReset, with udsoncan over can-isotp as the
tester (``rig.diag``): the session and security a write needs, the values validated like a calibration
file, kept in NVM, in effect from the next reset or start."""

from __future__ import annotations

import pytest
from udsoncan import Request
from udsoncan.exceptions import NegativeResponseException
from udsoncan.services import WriteDataByIdentifier

import dctsim
from dctsim.ecu.calibration import load_calibration
from dctsim.ecu.diag.caldids import CALIBRATION_DIDS, PENDING_DID

TIMEOUT_DID = 0x0306  # monitoring.engagement_timeout_ms
HUB_ZONE_DID = 0x0300  # position.hub_zone_mm, µm


def refused(call, *args) -> int:
    with pytest.raises(NegativeResponseException) as no:
        call(*args)
    return no.value.response.code


def unlocked(tester) -> None:
    tester.change_session(3)
    tester.unlock_security_access(1)


def engage(rig) -> str:
    rig.send("VEH_ShiftRequest", SyncRequest="Engage", TargetGear=4)
    done = rig.wait_for(
        "TCU_SyncStatus.SyncState", None, within_ms=700, predicate=lambda s: s in ("Engaged", "Failed")
    )
    return done.signals["SyncState"]


def disengage(rig) -> None:
    rig.send("VEH_ShiftRequest", SyncRequest="Disengage", TargetGear=4)
    rig.wait_for("TCU_SyncStatus.SyncState", "Idle", within_ms=400)


def test_a_write_needs_the_extended_session_security_and_a_valid_value():
    with dctsim.Rig(clutch="wet", shift="up") as rig:
        tester = rig.diag
        write = tester.write_data_by_identifier
        assert refused(write, TIMEOUT_DID, 20) == 0x31  # default session: not writable here
        tester.change_session(3)
        assert refused(write, TIMEOUT_DID, 20) == 0x33  # not unlocked
        tester.unlock_security_access(1)
        assert refused(write, 0x0101, 20) == 0x31  # a live value is not writable
        assert refused(write, HUB_ZONE_DID, 45_000) == 0x31  # outside [0.1, 39.9] mm
        assert refused(write, HUB_ZONE_DID, 8_700) == 0x31  # not below position.engaged_mm (8.6 mm)
        assert rig.diag.read_data_by_identifier(PENDING_DID).service_data.values[PENDING_DID] == (0,)
        short = Request(WriteDataByIdentifier, data=bytes([0x03, 0x06, 0x00, 0x14]))  # 2 bytes, not 4
        assert refused(tester.send_request, short) == 0x13
        assert tester.read_data_by_identifier(PENDING_DID).service_data.values[PENDING_DID] == (0,)


def test_a_written_value_applies_at_the_next_reset_and_reads_back_before():
    with dctsim.Rig(clutch="wet", shift="up") as rig:
        tester = rig.diag
        unlocked(tester)
        before = tester.read_data_by_identifier(0xF1A0).service_data.values[0xF1A0]
        assert tester.read_data_by_identifier(TIMEOUT_DID).service_data.values[TIMEOUT_DID] == (500,)
        tester.write_data_by_identifier(TIMEOUT_DID, 20)  # an engagement takes longer than 20 ms
        values = tester.read_data_by_identifier([TIMEOUT_DID, PENDING_DID]).service_data.values
        assert values[TIMEOUT_DID] == (20,) and values[PENDING_DID] == (1,)
        assert engage(rig) == "Engaged"  # not in effect yet
        disengage(rig)
        rig.send("VEH_ShiftRequest", SyncRequest="Engage", TargetGear=4)
        rig.wait_for("TCU_SyncStatus.SyncState", "Engaging", within_ms=30)
        assert refused(tester.ecu_reset, 1) == 0x22  # the sleeve moves: no reset now
        rig.wait_for("TCU_SyncStatus.SyncState", "Engaged", within_ms=700)
        disengage(rig)
        rig.send("VEH_ShiftRequest", SyncRequest="None")
        rig.step(20)
        tester.ecu_reset(1)
        values = tester.read_data_by_identifier([PENDING_DID, 0xF1A0]).service_data.values
        assert values[PENDING_DID] == (0,) and values[0xF1A0] != before
        failed = engage(rig)
        assert failed == "Failed" and rig.signal("TCU_SyncStatus.FaultCode") == "EngagementTimeout"


def test_written_values_survive_a_restart_in_nvm_and_a_failed_write_says_so(tmp_path):
    nvm = tmp_path / "tcu_nvm.json"
    with dctsim.Rig(clutch="wet", shift="up", nvm=nvm) as rig:
        unlocked(rig.diag)
        rig.diag.write_data_by_identifier(TIMEOUT_DID, 20)
    with dctsim.Rig(clutch="wet", shift="up", nvm=nvm) as restarted:  # in effect from the start
        values = restarted.diag.read_data_by_identifier([TIMEOUT_DID, PENDING_DID]).service_data.values
        assert values[TIMEOUT_DID] == (20,) and values[PENDING_DID] == (0,)
        assert engage(restarted) == "Failed"
    blocked = tmp_path / "a_file"
    blocked.write_text("")
    with dctsim.Rig(clutch="wet", shift="up", nvm=blocked / "nvm.json") as rig:  # its folder cannot exist
        unlocked(rig.diag)
        assert refused(rig.diag.write_data_by_identifier, TIMEOUT_DID, 20) == 0x72
        assert rig.diag.read_data_by_identifier(TIMEOUT_DID).service_data.values[TIMEOUT_DID] == (500,)


def test_every_writable_value_round_trips_at_its_calibration_value():
    with dctsim.Rig() as rig:
        unlocked(rig.diag)
        read = rig.diag.read_data_by_identifier(list(CALIBRATION_DIDS)).service_data.values
        for did, d in CALIBRATION_DIDS.items():
            (raw,) = read[did]
            assert raw / d.scale == pytest.approx(d.current(load_calibration())), d.key
            rig.diag.write_data_by_identifier(did, raw)  # the value it has: valid, nothing pending
        pending = rig.diag.read_data_by_identifier(PENDING_DID).service_data.values[PENDING_DID]
        assert pending == (0,)
