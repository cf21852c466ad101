import re
from pathlib import Path

import cantools
import pytest
from e2e import p01
from shared import one_line_exit_2

from dctsim.dbc import Codec, frame_bits
from dctsim.ground.errors import DbcError

ROOT = Path(__file__).resolve().parents[1]

REQUIRED = {
    "TCU_SyncCmd": ("TCU", {"ActiveSolenoid", "IdleSolenoid", "ExcitationEngage", "AliveCounter", "CRC"}),
    "GBX_SleevePosition": ("GBX", {"SleevePosition", "AliveCounter", "CRC"}),
    "GBX_Speeds": ("GBX", {"TargetGearSpeed", "OutputShaftSpeed", "InputShaftSpeed"}),
    "GBX_Pressures": ("GBX", {"Cylinder1Pressure", "Cylinder2Pressure"}),
    "VEH_ShiftRequest": ("VEH", {"SyncRequest", "TargetGear"}),
    "TCU_SyncStatus": ("TCU", {"SyncState", "OverrideCount", "EngagementTime", "FaultCode"}),
}


def test_contract_names_senders_and_nodes(codec):
    assert {n.name for n in codec.db.nodes} >= {"TCU", "GBX", "VEH", "SIM"}
    for name, (sender, signals) in REQUIRED.items():
        msg = codec.message(name)
        assert msg.senders == [sender]
        assert signals <= {s.name for s in msg.signals}
        assert not msg.is_extended_frame and not msg.is_fd


def test_cycle_times_bitrate_and_units(codec):
    assert codec.bitrate() == 500_000
    assert codec.message("TCU_SyncCmd").cycle_time == 1
    assert codec.message("GBX_SleevePosition").cycle_time == 1
    pos = codec.message("GBX_SleevePosition").get_signal_by_name("SleevePosition")
    assert pos.unit == "mm" and pos.scale <= 0.001
    assert codec.message("GBX_Speeds").get_signal_by_name("TargetGearSpeed").unit == "rpm"
    assert codec.message("GBX_Pressures").get_signal_by_name("Cylinder1Pressure").unit == "bar"
    assert codec.message("TCU_SyncStatus").get_signal_by_name("EngagementTime").unit == "ms"


def test_choices(codec):
    assert set(codec.choices("VEH_ShiftRequest", "SyncRequest").values()) == {"None", "Engage", "Disengage"}
    from dctsim.ecu import SyncState

    labels = codec.choices("TCU_SyncStatus", "SyncState")
    assert set(labels) == {int(s) for s in SyncState}


def test_e2e_layout_matches_autosar_profile1(codec):
    # a third party computes the CRC from the DBC alone: Data ID attribute, CRC byte 0, counter nibble byte 1
    db = cantools.database.load_file(str(codec.path))
    msg = db.get_message_by_name("GBX_SleevePosition")
    data_id = int(msg.dbc.attributes["E2E_DataID"].value)
    payload = codec.encode("GBX_SleevePosition", {"SleevePosition": 4.321}, counter=7)
    assert payload[1] & 0x0F == 7
    independent = bytearray(payload)
    independent[0] = 0
    p01.e2e_p01_protect(independent, data_id, data_id_mode=p01.E2E_P01_DATAID_BOTH, increment_counter=False)
    assert independent[0] == payload[0]
    decoded = codec.decode(msg.frame_id, payload)
    assert decoded.e2e_ok and decoded.counter == 7
    assert decoded.signals["SleevePosition"] == pytest.approx(4.321, abs=5e-4)


def test_corrupted_frame_fails_crc(codec):
    payload = bytearray(
        codec.encode(
            "TCU_SyncCmd", {"ActiveSolenoid": 1, "IdleSolenoid": 0, "ExcitationEngage": 0}, counter=3
        )
    )
    payload[1] ^= 0x10  # flip a command bit
    assert codec.decode(codec.frame_id("TCU_SyncCmd"), bytes(payload)).e2e_ok is False


def test_counter_wraps_at_15(codec):
    payload = codec.encode(
        "TCU_SyncCmd", {"ActiveSolenoid": 0, "IdleSolenoid": 0, "ExcitationEngage": 0}, counter=15
    )
    assert payload[1] & 0x0F == 0


def test_protected_message_needs_counter(codec):
    with pytest.raises(DbcError):
        codec.encode("TCU_SyncCmd", {"ActiveSolenoid": 0, "IdleSolenoid": 0, "ExcitationEngage": 0})


def test_saturation_and_range_check(codec):
    with pytest.raises(DbcError):
        codec.encode("GBX_Pressures", {"Cylinder1Pressure": 500.0, "Cylinder2Pressure": 0.0})
    data = codec.encode(
        "GBX_Pressures", {"Cylinder1Pressure": 500.0, "Cylinder2Pressure": 0.0}, saturate=True
    )
    assert codec.decode(codec.frame_id("GBX_Pressures"), data).signals["Cylinder1Pressure"] == pytest.approx(
        100.0
    )


def test_bus_load_under_60_percent(codec):
    load = codec.bus_load()
    assert 0.2 < load["total"] < 0.60
    # a 2-byte frame at 1 ms: 47 + 16 + ⌊(34+16−1)/4⌋ = 75 bits → 75 kbit/s = 15 % of 500 kbit/s
    assert frame_bits(2) == 75
    assert load["messages"]["TCU_SyncCmd"] == pytest.approx(0.15)
    assert "SIM_Tick" in load["event"]


def test_bad_dbc_is_a_clear_error(tmp_path):
    bad = tmp_path / "broken.dbc"
    bad.write_text("BO_ this is not a dbc\n")
    with pytest.raises(DbcError, match=r"broken\.dbc"):
        Codec(bad)
    with pytest.raises(DbcError, match="not found"):
        Codec(tmp_path / "missing.dbc")


def test_short_frame_is_rejected(codec):
    with pytest.raises(DbcError, match="GBX_SleevePosition"):
        codec.decode(codec.frame_id("GBX_SleevePosition"), b"\x00")


@pytest.mark.parametrize(
    "signals, needle",
    [
        ({"ActiveSolenoid": 1, "IdleSolenoid": 0}, "signals must be exactly"),  # one missing
        (
            {"ActiveSolenoid": 1, "IdleSolenoid": 0, "ExcitationEngage": 0, "Bogus": 1},
            "signals must be exactly",
        ),
        (
            {"ActiveSolenoid": 2, "IdleSolenoid": 0, "ExcitationEngage": 0},
            "ActiveSolenoid=2: above the DBC maximum",
        ),
        ({"ActiveSolenoid": -1, "IdleSolenoid": 0, "ExcitationEngage": 0}, "below the DBC minimum"),
        ({"ActiveSolenoid": "on", "IdleSolenoid": 0, "ExcitationEngage": 0}, "not a number"),
    ],
)
def test_encode_checks_signals_as_strictly_as_cantools(codec, signals, needle):
    with pytest.raises(DbcError, match=needle):
        codec.encode("TCU_SyncCmd", signals, counter=0)


def test_decoded_frames_are_cached_but_equal_to_a_fresh_decode(codec):
    data = codec.encode("GBX_SleevePosition", {"SleevePosition": 3.21}, counter=4)
    first = codec.decode(codec.frame_id("GBX_SleevePosition"), data)
    again = codec.decode(codec.frame_id("GBX_SleevePosition"), bytearray(data))
    fresh = Codec().decode(codec.frame_id("GBX_SleevePosition"), data)
    assert again is first and fresh == first and first.signals["SleevePosition"] == pytest.approx(3.21)


def test_frame_lengths_are_the_known_worst_cases():
    """With stuffing and the 3-bit interframe space: 8 data bytes are at most 135 bits in a standard frame
    and 160 in an extended one (Davis et al. 2007); no data, 55 and 80."""
    assert (frame_bits(8), frame_bits(8, extended=True)) == (135, 160)
    assert (frame_bits(0), frame_bits(0, extended=True)) == (55, 80)


def test_the_clock_constants_are_the_dbcs_choices(codec):
    from dctsim.dbc import lockstep

    choices = {label: value for value, label in codec.choices("SIM_Control", "Command").items()}
    assert (choices["Start"], choices["Stop"]) == (lockstep.CONTROL_START, lockstep.CONTROL_STOP)
    assert set(lockstep.CLOCK_MESSAGES) == {
        m.name for m in codec.db.messages if m.name.startswith("SIM_") or m.name.endswith("_TickAck")
    }
    assert {codec.sender(f"{n}_TickAck") for n in lockstep.NODE_ORDER} == set(lockstep.NODE_ORDER)


def test_the_decode_cache_stays_bounded(codec):
    """Sensor frames rarely repeat: decoding a long run of distinct ones must not grow memory without end."""
    fresh = Codec(codec.path)
    frame_id = fresh.frame_id("GBX_SleevePosition")
    for k in range(20_000):
        fresh.decode(
            frame_id, fresh.encode("GBX_SleevePosition", {"SleevePosition": k * 1e-3}, counter=k % 15)
        )
    assert len(fresh._decoded) <= 4097


def test_the_tick_phases_are_the_dbcs_choices(codec):
    from dctsim.dbc import lockstep

    phases = {label: value for value, label in codec.choices("SIM_Tick", "Phase").items()}
    assert (phases["Inputs"], phases["Control"]) == (lockstep.PHASE_INPUTS, lockstep.PHASE_CONTROL)


def test_an_explicit_dbc_wins_over_the_environment(tmp_path, monkeypatch, codec):
    other = tmp_path / "other.dbc"
    other.write_text(codec.path.read_text().replace("BO_ 160 ", "BO_ 164 ").replace("BO_ 160 ", "BO_ 164 "))
    monkeypatch.setenv("DCTSIM_DBC", str(other))
    assert Codec().path == other and Codec().frame_id("TCU_SyncCmd") == 0xA4
    assert Codec(codec.path).path == codec.path and Codec(codec.path).frame_id("TCU_SyncCmd") == 0xA0


def test_a_dbc_lacking_contract_messages_names_the_first_and_counts_the_rest(tmp_path, codec):
    text = codec.path.read_text()
    for name in ("GBX_Speeds", "GBX_Pressures"):
        text = text.replace(f" {name}:", f" {name}Renamed:")
    path = tmp_path / "lacking.dbc"
    path.write_text(text)
    with pytest.raises(DbcError, match=r"lacks message GBX_\w+ \(and 1 more\)$"):
        Codec(path)


def test_a_parser_message_of_several_lines_is_cut_to_its_first(tmp_path, monkeypatch, codec):
    def fails(*_args, **_kwargs):
        raise ValueError("Invalid syntax at line 3\n  BO_ >>!<< here\n(context)")

    copy = tmp_path / "copy.dbc"  # a file not parsed before (parsed files are kept by their contents)
    copy.write_bytes(codec.path.read_bytes())
    monkeypatch.setattr(cantools.database, "load_file", fails)
    with pytest.raises(DbcError) as info:
        Codec(copy)
    assert str(info.value).endswith("not a usable DBC: Invalid syntax at line 3")


def test_the_bus_load_assumes_500_kbit_s_when_the_dbc_names_no_baudrate(tmp_path, codec):
    from dctsim.dbc.codec import bus_load

    text = "\n".join(ln for ln in codec.path.read_text().splitlines() if '"Baudrate"' not in ln)
    path = tmp_path / "no_baudrate.dbc"
    path.write_text(text + "\n")
    db = cantools.database.load_file(str(path))
    assert bus_load(db)["bitrate"] == 500_000 and Codec(path).bitrate() == 500_000
    assert bus_load(db, 250_000)["total"] == pytest.approx(2 * bus_load(db)["total"])


def test_repeated_frames_are_encoded_once_and_the_cache_stays_bounded(codec):
    """A held command repeats every millisecond: the second encode is the first's bytes, not a new packing."""
    fresh = Codec(codec.path)
    command = {"ActiveSolenoid": 1, "IdleSolenoid": 0, "ExcitationEngage": 0}
    first = fresh.encode("TCU_SyncCmd", command, counter=3)
    other = fresh.encode("TCU_SyncCmd", command, counter=4)
    assert other != first
    assert fresh.encode("TCU_SyncCmd", dict(command), counter=3) is first  # still cached after another
    for k in range(20_000):
        fresh.encode("GBX_SleevePosition", {"SleevePosition": k * 1e-3}, counter=k % 15)
    assert len(fresh._encoded) <= 4097


def test_a_decoded_frame_is_read_only(codec):
    """Decoded frames are cached and shared between receivers: one receiver must not change another's."""
    import dataclasses

    frame = codec.decode(
        codec.frame_id("GBX_SleevePosition"),
        codec.encode("GBX_SleevePosition", {"SleevePosition": 1.0}, counter=1),
    )
    with pytest.raises(dataclasses.FrozenInstanceError):
        frame.counter = 2


def test_a_saturated_encoding_never_answers_a_strict_one(codec):
    """The encode cache is for strict encodings only: a value the sensor saturated is still refused when a
    caller asks for it strictly, in either order."""
    over = {"SleevePosition": 25.0}  # DBC range ±20 mm
    saturated = codec.encode("GBX_SleevePosition", over, counter=0, saturate=True)
    assert codec.decode(codec.frame_id("GBX_SleevePosition"), saturated).signals["SleevePosition"] == 20.0
    with pytest.raises(DbcError, match="above the DBC maximum"):
        codec.encode("GBX_SleevePosition", over, counter=0)


def test_a_dbc_lacking_one_contract_message_names_it_alone(tmp_path, codec):
    path = tmp_path / "lacking.dbc"
    path.write_text(codec.path.read_text().replace(" GBX_Speeds:", " GBX_SpeedsRenamed:"))
    with pytest.raises(DbcError, match=r"lacks message GBX_Speeds$"):
        Codec(path)


def test_a_frame_failing_its_crc_does_not_resynchronise_the_counter():
    """Only a wrong-sequence frame with a good CRC re-synchronises the receiver (its counter is trusted);
    a corrupt frame's counter is noise: the next good frame is judged against the last good one."""
    from dctsim.dbc import Decoded
    from dctsim.dbc.e2e import OK, WRONG_CRC, E2EReceiver

    rx = E2EReceiver(max_delta=2, error_debounce=3, ok_debounce=3)
    for counter in range(3):
        rx.receive(Decoded("TCU_SyncCmd", {}, True, counter))
    assert rx.classify(Decoded("TCU_SyncCmd", {}, False, 9)) == WRONG_CRC
    rx.receive(Decoded("TCU_SyncCmd", {}, False, 9))
    assert rx.classify(Decoded("TCU_SyncCmd", {}, True, 3)) == OK


@pytest.mark.parametrize(
    "frame, reason",
    [
        ({"frame_id": 0x200, "data": b"\x03"}, "value"),  # SyncRequest 3: the table is 0…2
        ({"frame_id": 0x005, "data": b""}, "short"),  # SIM_Control of 0 bytes
        ({"frame_id": 0x005, "data": b"\x02", "remote": True}, "remote"),
        ({"frame_id": 0x005, "data": b"\x02", "error": True}, "error"),  # never a Stop
        ({"frame_id": 0x005, "data": b"\x02", "fd": True}, "fd"),
        ({"frame_id": 0x0A0, "data": b"\x00\x00", "extended": True}, "extended"),
        ({"frame_id": 0x002, "data": b""}, "short"),  # TCU_TickAck of 0 bytes
    ],
)
def test_the_receive_check_refuses_each_class_of_bad_frame_with_its_reason(codec, frame, reason):
    from dctsim.ground.errors import FrameRejected

    with pytest.raises(FrameRejected) as refused:
        codec.accept(**frame)
    assert refused.value.reason == reason


def test_the_receive_check_takes_a_good_frame_and_ignores_an_unknown_id(codec):
    assert codec.accept(0x200, b"\x02").signals["SyncRequest"] == 2
    assert codec.accept(0x7FF, b"\x00") is None  # nobody's frame
    longer = codec.accept(0x200, b"\x01\xff\xff")  # longer than the DBC's 1 byte: read to its length
    assert longer is not None and longer.signals["SyncRequest"] == 1


def test_messages_packed_without_cantools_are_bit_for_bit_cantools():
    """Every message but the diagnostic ones skips cantools' encode and decode for speed: every payload and
    every decoding must be cantools' own, at random values over each signal's range (whole numbers, and
    scaled physical values of any precision, signed and unsigned)."""
    import random

    from e2e import p01

    codec = Codec()
    assert set(codec._layouts) == {m.name for m in codec.db.messages} - codec.diagnostic
    rng = random.Random(7)
    for name in codec._layouts:
        message = codec.message(name)
        for k in range(500):
            values = {}
            for s in message.signals:
                lo = s.minimum if s.minimum is not None else s.conversion.raw_to_scaled(0, False)
                hi = (
                    s.maximum if s.maximum is not None else s.conversion.raw_to_scaled(2**s.length - 1, False)
                )
                whole = s.scale == 1 and s.offset == 0
                values[s.name] = rng.randint(int(lo), int(hi)) if whole or k % 2 else rng.uniform(lo, hi)
            if codec.is_protected(name):
                values.pop("CRC"), values.pop("AliveCounter")
                counter = rng.randrange(15)
                data = codec.encode(name, values, counter=counter)
                expected = bytearray(
                    message.encode({**values, "CRC": 0, "AliveCounter": counter}, strict=False)
                )
                from e2e import p01

                p01.e2e_p01_protect(expected, codec.data_id(name), increment_counter=False)
                assert data == bytes(expected), (name, values)
            else:
                data = codec.encode(name, values)
                assert data == message.encode(values, strict=False), (name, values)
            decoded = codec.decode(message.frame_id, data).signals
            assert decoded == message.decode(data, decode_choices=False), (name, values)
            assert all(
                type(decoded[n]) is type(v) for n, v in message.decode(data, decode_choices=False).items()
            )


def test_a_dbc_file_is_parsed_once_for_its_contents_and_again_when_they_change(tmp_path, monkeypatch, codec):
    parsed = []
    real = cantools.database.load_file

    def counting(*args, **kwargs):
        parsed.append(args[0])
        return real(*args, **kwargs)

    monkeypatch.setattr(cantools.database, "load_file", counting)
    path = tmp_path / "mine.dbc"
    text = codec.path.read_text()
    path.write_text(text)
    first, second = Codec(path), Codec(path)
    assert len(parsed) == 1 and first.db is second.db
    path.write_text(text.replace('"Baudrate" 500000', '"Baudrate" 250000'))  # same size, new contents
    assert Codec(path).bitrate() == 250000 and len(parsed) == 2


SLEEVE = " SG_ SleevePosition : 16|16@1- (0.001,0) [-20|20]"


@pytest.mark.parametrize(
    "old, new, needle",
    [
        (SLEEVE, " SG_ SleevePosition : 16|4@1- (0.001,0) [-20|20]", "4 signed bits cannot hold its range"),
        (SLEEVE, " SG_ SleevePosition : 16|16@1- (0.01,0) [-20|20]", "resolution 0.01"),
        (SLEEVE, " SG_ SleevePosition : 16|16@1- (0.001,0) [-10|10]", "range [-10"),
        (SLEEVE, " SG_ SleevePosition : 16|16@1+ (0.001,0) [-20|20]", "16 bits cannot hold its range"),
        (' 4 "Engaged"', ' 4 "Locked"', "TCU_SyncStatus.SyncState: a value table other than the contract's"),
        (" SG_ ExcitationEngage ", " SG_ ExcitationOn ", "message TCU_SyncCmd lacks signal ExcitationEngage"),
    ],
    ids=["4-bit sleeve", "resolution", "range", "unsigned", "value table", "signal renamed"],
)
def test_a_dbc_that_changes_what_a_contract_signal_means_is_refused_in_one_line(
    tmp_path, codec, old, new, needle
):
    text = codec.path.read_text()
    assert old in text
    path = tmp_path / "changed.dbc"
    path.write_text(text.replace(old, new))
    with pytest.raises(DbcError, match=re.escape(needle)):
        Codec(path)


def test_a_dbc_that_moves_messages_and_signals_is_taken(tmp_path, codec):
    """What another DBC may change: IDs, cycle times, where a signal's bits are."""
    text = codec.path.read_text().replace(" 768 ", " 770 ")  # the message, its comments and value tables
    text = text.replace(" SG_ Strategy : 32|2@1+", " SG_ Strategy : 56|2@1+")
    path = tmp_path / "moved.dbc"
    path.write_text(text)
    moved = Codec(path)
    signals = dict.fromkeys((s.name for s in moved.message("TCU_SyncStatus").signals), 0)
    signals.update(SyncState=4, EngagementTime=92.77, Strategy=1)
    data = moved.encode("TCU_SyncStatus", signals)
    assert moved.frame_id("TCU_SyncStatus") == 770
    decoded = moved.decode_message("TCU_SyncStatus", data).signals
    assert decoded["EngagementTime"] == pytest.approx(92.77) and decoded["Strategy"] == 1
    assert data != codec.encode("TCU_SyncStatus", signals)  # the same values, other bits


def test_a_4_bit_sleeve_dbc_is_refused_by_the_cli_before_anything_runs(tmp_path, codec):
    path = tmp_path / "bad.dbc"
    path.write_text(
        codec.path.read_text().replace(SLEEVE, " SG_ SleevePosition : 16|4@1- (0.001,0) [-20|20]")
    )
    scenario = ROOT / "scenarios" / "files" / "table3" / "wet_up_sleeve_override_a25.toml"
    one_line_exit_2(
        ["--dbc", str(path), "run", str(scenario), "--out", str(tmp_path / "o")],
        None,
        "cannot hold its range",
    )
    assert not (tmp_path / "o").exists()


def test_a_single_synchroniser_dbc_runs_the_single_synchroniser_and_refuses_the_gearbox(tmp_path, codec):
    from dctsim.dbc.contract import GEARBOX_MESSAGES
    from dctsim.scenarios.format import load_scenario
    from dctsim.scenarios.nodes.assembly import build_nodes

    text = codec.path.read_text()
    for name in GEARBOX_MESSAGES:
        text = text.replace(f" {name}:", f" {name}Elsewhere:")
    path = tmp_path / "single.dbc"
    path.write_text(text)
    single = Codec(path)
    build_nodes(load_scenario(ROOT / "scenarios/files/table3/wet_up_open_loop_a25.toml"), single)
    with pytest.raises(DbcError, match="lacks the whole gearbox's message TCU_RailCmd \\(and 4 more\\)"):
        build_nodes(load_scenario(ROOT / "scenarios/files/drive/launch.toml"), single)
