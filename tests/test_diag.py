"""The TCU's diagnostics at the message level: the fault memory's ISO 14229 status bits over operation
cycles and its NVM; the UDS server's services and negative responses, every request made and every
response read by udsoncan (a tester's library, not ours)."""

from __future__ import annotations

import json

import pytest
from udsoncan import Response
from udsoncan.services import (
    ClearDiagnosticInformation,
    ControlDTCSetting,
    DiagnosticSessionControl,
    ECUReset,
    ReadDataByIdentifier,
    ReadDTCInformation,
    SecurityAccess,
    TesterPresent,
)

from dctsim.ecu.diag import DTCS, DtcMemory, UdsServer, security_key
from dctsim.ecu.diag import dtc as d
from dctsim.ecu.diag.uds import LOCKOUT_S, S3_S, SNAPSHOT_DIDS

Session = DiagnosticSessionControl.Session
Sub = ReadDTCInformation.Subfunction
SNAPSHOT = {
    "time_s": 0.0421,
    "sleeve_mm": 3.217,
    "cylinder1_bar": 17.5,
    "cylinder2_bar": 0.02,
    "output_rpm": 1500.25,
    "target_gear_rpm": 2100.0,
    "state": 1,
}


def ask(server: UdsServer, request, now: float = 0.0) -> Response:
    raw = server.handle(request.get_payload(), now)
    assert raw is not None, "no response"
    return Response.from_payload(raw)


def server_with(memory: DtcMemory | None = None, **kw) -> UdsServer:
    dids = {0xF189: lambda: b"dctsim 1.0", 0x0101: lambda: (3217).to_bytes(2, "big", signed=True)}
    return UdsServer(memory or DtcMemory(), dids, **kw)


def test_each_tcu_fault_has_its_own_p_code_dtc_in_the_iso_15031_encoding():
    numbers = [x.number for x in DTCS]
    assert len(set(numbers)) == len(DTCS) == len({x.fault for x in DTCS})
    assert d.BY_FAULT["SleeveSignalTimeout"].number == 0x171200  # P1712, failure type byte 0
    assert (
        d.DtcDefinition("C0123", "x", "").number == 0x412300
        and d.DtcDefinition("U0401", "x", "").number == 0xC40100
    )


def test_the_status_byte_follows_failures_passes_and_operation_cycles():
    m = DtcMemory()
    assert m.status_of("SleeveSignalTimeout") == d.NOT_COMPLETED_SINCE_CLEAR | d.NOT_COMPLETED_THIS_CYCLE
    m.report("SleeveSignalTimeout", True, SNAPSHOT)
    confirmed = d.TEST_FAILED | d.TEST_FAILED_THIS_CYCLE | d.PENDING | d.CONFIRMED | d.FAILED_SINCE_CLEAR
    assert m.status_of("SleeveSignalTimeout") == confirmed
    m.report("SleeveSignalTimeout", False)  # the signal is back: the latest result passed
    assert m.status_of("SleeveSignalTimeout") == confirmed & ~d.TEST_FAILED
    m.new_operation_cycle()  # failed last cycle: still pending, this cycle not yet tested
    assert (
        m.status_of("SleeveSignalTimeout")
        == d.PENDING | d.CONFIRMED | d.FAILED_SINCE_CLEAR | d.NOT_COMPLETED_THIS_CYCLE
    )
    m.report("SleeveSignalTimeout", False)
    m.new_operation_cycle()  # a whole cycle passed: no longer pending, still confirmed (aging 1)
    assert (
        m.status_of("SleeveSignalTimeout") == d.CONFIRMED | d.FAILED_SINCE_CLEAR | d.NOT_COMPLETED_THIS_CYCLE
    )
    for _ in range(d.AGING_CYCLES - 1):
        m.new_operation_cycle()
    assert not m.status_of("SleeveSignalTimeout") & d.CONFIRMED  # aged out after 40 fault-free cycles
    assert m.status_of("SleeveSignalTimeout") & d.FAILED_SINCE_CLEAR
    record = m.records[0x171200]
    assert record.occurrences == 1 and record.first == SNAPSHOT == record.latest


def test_occurrences_count_failures_not_reports_and_the_latest_snapshot_moves():
    m = DtcMemory()
    for k in range(3):
        m.report("PressureImplausible", True, {"time_s": k})
        m.report("PressureImplausible", True, {"time_s": k + 0.5})  # still failing: the same occurrence
        m.report("PressureImplausible", False)
    record = m.records[d.BY_FAULT["PressureImplausible"].number]
    assert record.occurrences == 3 and record.first == {"time_s": 0} and record.latest == {"time_s": 2}


def test_the_memory_survives_a_restart_and_a_corrupt_file_is_reported_and_reset(tmp_path):
    nvm = tmp_path / "nvm.json"
    m = DtcMemory(nvm)
    m.report("SleeveSignalE2E", True, SNAPSHOT)
    again = DtcMemory(nvm)
    assert again.problem is None and again.status_of("SleeveSignalE2E") == m.status_of("SleeveSignalE2E")
    assert again.records[0x171300].first == SNAPSHOT
    for broken in ("{not json", json.dumps({"version": 1, "dtcs": {"171300": {"status": 999}}}), "[]"):
        nvm.write_text(broken)
        fresh = DtcMemory(nvm)
        assert fresh.problem.startswith(f"{nvm}: unreadable DTC memory")
        assert fresh.status_of("SleeveSignalE2E") == d.CLEARED_STATUS
        assert DtcMemory(nvm).problem is None  # the reset memory was written back
    assert not list(tmp_path.glob(".nvm.json.*"))  # no temporary file left


def test_session_control_and_its_timing_and_the_s3_fall_back():
    s = server_with()
    r = ask(s, DiagnosticSessionControl.make_request(Session.extendedDiagnosticSession))
    DiagnosticSessionControl.interpret_response(r)
    assert r.positive and r.service_data.session_echo == 3
    assert (r.service_data.p2_server_max, r.service_data.p2_star_server_max) == (0.05, 5.0)
    assert ask(s, DiagnosticSessionControl.make_request(Session.programmingSession)).code == 0x12
    assert s.handle(bytes([0x10, 0x03, 0x00]), 0.0) == bytes([0x7F, 0x10, 0x13])  # wrong length
    assert ask(s, TesterPresent.make_request(), 4.0).positive
    s.expire(4.0 + S3_S - 0.1)
    assert s.session == 3  # TesterPresent kept it
    s.expire(4.0 + S3_S + 0.1)
    assert s.session == 1  # S3server: back to default
    assert s.handle(TesterPresent.make_request().get_payload(suppress_positive_response=True), 9.0) is None
    assert ask(s, ECUReset.make_request(ECUReset.ResetType.keyOffOnReset)).code == 0x12


def test_security_access_unlocks_with_the_documented_key_and_locks_out_after_three_bad_keys():
    s = server_with()
    assert ask(s, SecurityAccess.make_request(1, SecurityAccess.Mode.RequestSeed)).code == 0x7E  # default
    ask(s, DiagnosticSessionControl.make_request(Session.extendedDiagnosticSession))
    assert ask(s, SecurityAccess.make_request(1, SecurityAccess.Mode.SendKey, b"\0\0\0\0")).code == 0x24
    for expected in (0x35, 0x35, 0x36):
        r = ask(s, SecurityAccess.make_request(1, SecurityAccess.Mode.RequestSeed), 1.0)
        SecurityAccess.interpret_response(r, SecurityAccess.Mode.RequestSeed)
        bad = (security_key(int.from_bytes(r.service_data.seed, "big")) ^ 1).to_bytes(4, "big")
        assert ask(s, SecurityAccess.make_request(1, SecurityAccess.Mode.SendKey, bad), 1.0).code == expected
    for t in (4.0, 8.0):  # the tester keeps the session while it waits
        assert ask(s, TesterPresent.make_request(), t).positive
    assert (
        ask(s, SecurityAccess.make_request(1, SecurityAccess.Mode.RequestSeed), 1.0 + LOCKOUT_S - 0.1).code
        == 0x37
    )
    r = ask(s, SecurityAccess.make_request(1, SecurityAccess.Mode.RequestSeed), 1.0 + LOCKOUT_S + 0.1)
    SecurityAccess.interpret_response(r, SecurityAccess.Mode.RequestSeed)
    key = security_key(int.from_bytes(r.service_data.seed, "big")).to_bytes(4, "big")
    assert (
        ask(s, SecurityAccess.make_request(1, SecurityAccess.Mode.SendKey, key), 11.2).positive and s.unlocked
    )
    assert ask(s, SecurityAccess.make_request(3, SecurityAccess.Mode.RequestSeed), 11.2).code == 0x12


def test_read_dtc_information_lists_counts_snapshots_and_extended_data_as_udsoncan_reads_them():
    m = DtcMemory()
    m.report("SleeveSignalTimeout", True, SNAPSHOT)
    m.report("EngagementTimeout", True, {"time_s": 0.25})
    m.report("EngagementTimeout", False)
    s = server_with(m)
    r = ask(s, ReadDTCInformation.make_request(Sub.reportNumberOfDTCByStatusMask, status_mask=d.TEST_FAILED))
    ReadDTCInformation.interpret_response(r, Sub.reportNumberOfDTCByStatusMask)
    assert r.service_data.dtc_count == 1 and r.service_data.status_availability.get_byte_as_int() == 0x7F
    r = ask(s, ReadDTCInformation.make_request(Sub.reportDTCByStatusMask, status_mask=d.CONFIRMED))
    ReadDTCInformation.interpret_response(r, Sub.reportDTCByStatusMask)
    listed = {dtc.id: dtc.status.get_byte_as_int() for dtc in r.service_data.dtcs}
    assert listed == {
        0x171100: m.status_of("EngagementTimeout"),
        0x171200: m.status_of("SleeveSignalTimeout"),
    }
    request = ReadDTCInformation.make_request(
        Sub.reportDTCSnapshotRecordByDTCNumber, dtc=0x171200, snapshot_record_number=0xFF
    )
    r = ask(s, request)
    config = {did: fmt for did, _, fmt, _ in SNAPSHOT_DIDS}
    ReadDTCInformation.interpret_response(r, Sub.reportDTCSnapshotRecordByDTCNumber, didconfig=config)
    (dtc,) = r.service_data.dtcs
    assert sorted({snap.record_number for snap in dtc.snapshots}) == [1, 2]  # first and latest
    values = {snap.did: snap.data[0] for snap in dtc.snapshots if snap.record_number == 1}  # struct tuples
    assert values[0x0101] == 3217 and values[0x0100] == 42 and values[0x0104] == 6001 and values[0x0106] == 1
    request = ReadDTCInformation.make_request(
        Sub.reportDTCExtendedDataRecordByDTCNumber, dtc=0x171100, extended_data_record_number=0x01
    )
    r = ask(s, request)
    ReadDTCInformation.interpret_response(r, Sub.reportDTCExtendedDataRecordByDTCNumber, extended_data_size=1)
    assert r.service_data.dtcs[0].extended_data[0].raw_data == bytes([1])  # occurred once
    bad = ReadDTCInformation.make_request(
        Sub.reportDTCSnapshotRecordByDTCNumber, dtc=0x123400, snapshot_record_number=1
    )
    assert ask(s, bad).code == 0x31
    assert ask(s, ReadDTCInformation.make_request(Sub.reportDTCWithPermanentStatus)).code == 0x12
    assert s.handle(bytes([0x19, 0x02]), 0.0) == bytes([0x7F, 0x19, 0x13])


def test_clear_then_reread_and_dtc_setting_off_in_the_extended_session_only():
    m = DtcMemory()
    m.report("SleeveSignalE2E", True, SNAPSHOT)
    s = server_with(m)
    assert ask(s, ClearDiagnosticInformation.make_request(0x123456)).code == 0x31
    assert ask(s, ClearDiagnosticInformation.make_request(0xFFFFFF)).positive
    r = ask(s, ReadDTCInformation.make_request(Sub.reportDTCByStatusMask, status_mask=0x2F))
    ReadDTCInformation.interpret_response(r, Sub.reportDTCByStatusMask)
    assert r.service_data.dtcs == [] and m.records[0x171300].first is None
    assert ask(s, ControlDTCSetting.make_request(ControlDTCSetting.SettingType.off)).code == 0x7F
    ask(s, DiagnosticSessionControl.make_request(Session.extendedDiagnosticSession))
    assert ask(s, ControlDTCSetting.make_request(ControlDTCSetting.SettingType.off)).positive
    m.report("SleeveSignalE2E", True, SNAPSHOT)
    assert m.status_of("SleeveSignalE2E") == d.CLEARED_STATUS  # not recorded while off
    ask(s, DiagnosticSessionControl.make_request(Session.defaultSession))
    m.report("SleeveSignalE2E", True, SNAPSHOT)
    assert m.status_of("SleeveSignalE2E") & d.CONFIRMED  # recording again outside the session


def test_read_data_by_identifier_one_many_unknown_and_malformed():
    s = server_with()
    config = {0xF189: "10s", 0x0101: ">h"}
    r = ask(s, ReadDataByIdentifier.make_request([0xF189, 0x0101], config))
    ReadDataByIdentifier.interpret_response(r, [0xF189, 0x0101], config)
    assert r.service_data.values == {0xF189: (b"dctsim 1.0",), 0x0101: (3217,)}  # udsoncan's struct tuples
    assert ask(s, ReadDataByIdentifier.make_request([0x1234], {0x1234: ">H"})).code == 0x31
    assert s.handle(bytes([0x22, 0xF1]), 0.0) == bytes([0x7F, 0x22, 0x13])
    assert s.handle(bytes([0x23, 0x00]), 0.0) == bytes([0x7F, 0x23, 0x11])  # a service it does not have


def test_ecu_reset_starts_a_new_operation_cycle_and_the_default_session():
    m = DtcMemory()
    resets = []
    s = server_with(m, on_reset=lambda: resets.append(1))
    ask(s, DiagnosticSessionControl.make_request(Session.extendedDiagnosticSession))
    m.report("RequestTimeout", True)
    r = ask(s, ECUReset.make_request(ECUReset.ResetType.hardReset))
    assert r.positive and resets == [1] and s.session == 1
    assert not m.status_of("RequestTimeout") & d.TEST_FAILED_THIS_CYCLE
    assert m.status_of("RequestTimeout") & d.NOT_COMPLETED_THIS_CYCLE


@pytest.mark.parametrize("seed", [0, 1, 0xFFFFFFFF, 0x12345678])
def test_the_security_key_is_the_documented_function(seed):
    rotated = ((seed << 7) | (seed >> 25)) & 0xFFFFFFFF
    assert security_key(seed) == ((rotated ^ 0x5A3C96E1) + 0x1234567) % 2**32


def _seeds(server: UdsServer, n: int = 3) -> list[int]:
    ask(server, DiagnosticSessionControl.make_request(Session.extendedDiagnosticSession))
    out = []
    for _ in range(n):
        raw = server.handle(bytes([0x27, 0x01]), 0.0)
        assert raw is not None and raw[:2] == b"\x67\x01"
        out.append(int.from_bytes(raw[2:6], "big"))
    return out


def test_seeds_differ_at_every_start_in_real_time_and_are_a_fixed_sequence_in_deterministic_runs():
    """A seed/key pair recorded from one start never opens a real-time TCU's next start; lockstep and batch
    runs (the default) give the same seeds every time, so their logs stay byte-identical."""
    assert _seeds(server_with()) == _seeds(server_with())
    first, second = _seeds(server_with(random_seeds=True)), _seeds(server_with(random_seeds=True))
    assert first != second and 0 not in first + second
    from dctsim.dbc import Codec
    from dctsim.scenarios.format.scenario import Scenario
    from dctsim.scenarios.nodes.assembly import build_nodes

    def tcu_seeds(**kw) -> list[int]:
        tcu = build_nodes(Scenario(name="s"), Codec(), **kw).tcu
        inner = getattr(tcu, "node", tcu)  # a scenario's faults wrap it
        return _seeds(inner.diag.uds)

    assert tcu_seeds() == tcu_seeds() and tcu_seeds(random_seeds=True) != tcu_seeds(random_seeds=True)
