"""Faults: receive-side protection in TCU and gearbox, fault reactions, fault injection scenarios."""

from __future__ import annotations

import json
from concurrent.futures import ThreadPoolExecutor

import pytest

from dctsim.dbc import Codec
from dctsim.dbc.e2e import (
    INIT,
    INVALID,
    OK,
    OK_SOME_LOST,
    REPEATED,
    VALID,
    WRONG_CRC,
    WRONG_SEQUENCE,
    E2EReceiver,
)
from dctsim.ground.errors import ScenarioError
from dctsim.plant import load_params
from dctsim.plant.single.node import SynchroniserPlantNode
from dctsim.scenarios.format import load_scenario, shipped_scenarios
from dctsim.scenarios.run import run
from dctsim.scenarios.run.batch import run_sequence, scenario_checks

CODEC = Codec()
FAULTS = shipped_scenarios("faults")


def _frame(counter, position=1.0, corrupt=False):
    data = bytearray(CODEC.encode("GBX_SleevePosition", {"SleevePosition": position}, counter=counter))
    if corrupt:
        data[2] ^= 0xFF
    return CODEC.decode(CODEC.frame_id("GBX_SleevePosition"), bytes(data))


def test_e2e_check_status_of_each_frame_and_debounced_state():
    rx = E2EReceiver(max_delta=2, error_debounce=3, ok_debounce=3)
    assert rx.state == INIT
    assert rx.receive(_frame(0)) and rx.state == VALID
    assert [rx.classify(_frame(c)) for c in (1, 2, 3, 0)] == [OK, OK_SOME_LOST, WRONG_SEQUENCE, REPEATED]
    assert rx.classify(_frame(1, corrupt=True)) == WRONG_CRC
    assert rx.receive(_frame(2))  # one frame lost: accepted
    assert not rx.receive(_frame(2)) and rx.state == VALID  # repeated: discarded, not yet a fault
    assert not rx.receive(_frame(3, corrupt=True)) and rx.state == VALID
    assert (
        not rx.receive(_frame(9)) and rx.state == INVALID
    )  # third bad frame in a row (re-synchronised on 9)
    assert not rx.receive(_frame(10)) and not rx.receive(_frame(11)) and rx.state == INVALID
    assert rx.receive(_frame(12)) and rx.state == VALID  # third good frame in a row: healed
    assert rx.counts == {OK: 4, OK_SOME_LOST: 1, REPEATED: 1, WRONG_SEQUENCE: 1, WRONG_CRC: 1}
    # wraps at 15: 14 → 0 is the next counter
    rx2 = E2EReceiver()
    rx2.receive(_frame(14))
    assert rx2.classify(_frame(0)) == OK


def test_the_gearbox_vents_when_the_command_stops_and_takes_it_again_when_it_returns():
    params = load_params(clutch="wet")
    gbx = SynchroniserPlantNode(params, "up", 0.25, CODEC)
    cmd = CODEC.frame_id("TCU_SyncCmd")

    def send(k, t):
        gbx.on_frame(
            CODEC.decode(
                cmd,
                CODEC.encode(
                    "TCU_SyncCmd", {"ActiveSolenoid": 1, "IdleSolenoid": 0, "ExcitationEngage": 0}, counter=k
                ),
            ),
            t,
        )

    for k in range(20):
        send(k, k * 1e-3)
        gbx.step(k * 1e-3 + 1e-3)
    assert gbx.command_status == "OK" and gbx.plant.sensors().cylinder1_bar > 5
    low = []  # ticks at which both cylinders read below 10 % of the supply
    supply_bar = params.supply_pressure / 1e5
    for k in range(20, 80):  # nothing more from the TCU
        gbx.step(k * 1e-3 + 1e-3)
        sensors = gbx.plant.sensors()
        if max(sensors.cylinder1_bar, sensors.cylinder2_bar) < 0.1 * supply_bar:
            low.append(k * 1e-3 + 1e-3)
    vent = gbx.vents[0]
    assert vent["reason"] == "Timeout" and vent["t"] == pytest.approx(0.025)  # last frame at 19 ms + 5 cycles
    assert vent["vented_s"] == pytest.approx(low[0]) and vent["vented_s"] - vent["t"] < 0.030
    status = [f for f in gbx.step(0.080) if f[0] == "GBX_Status"]
    assert CODEC.decode(CODEC.frame_id("GBX_Status"), status[0][1]).signals["Vented"] == 1
    for k in range(80, 90):
        send(k, k * 1e-3)
        gbx.step(k * 1e-3 + 1e-3)
    assert gbx.command_status == "OK" and gbx.vents[0]["recovered_s"] == pytest.approx(0.081)


@pytest.mark.slow
def test_every_fault_scenario_detects_and_reacts_as_expected_in_lockstep(tmp_path):
    assert len(FAULTS) >= 12

    def one(path):
        sc = load_scenario(path)
        return sc, run(sc, out=tmp_path / sc.name)

    with ThreadPoolExecutor(2) as pool:
        results = list(pool.map(one, FAULTS))
    failures = []
    for sc, result in results:
        assert sc.expect is not None and sc.faults, sc.name
        assert result.checks, sc.name
        if not (result.ok and all(c.ok for c in result.checks)):
            failures.append((sc.name, result.errors, [c for c in result.checks if not c.ok]))
        kills = [f.node for f in sc.faults if f.kind == "kill"]
        assert result.killed == kills, sc.name  # a killed node is expected, not an error
    assert not failures, failures


def test_fault_scenarios_in_batch_give_the_same_verdicts():
    for path in FAULTS:
        sc = load_scenario(path)
        _, nodes = run_sequence(sc)
        checks = scenario_checks(sc, nodes, CODEC)
        assert checks and all(c.ok for c in checks), (path.name, [c.to_json() for c in checks if not c.ok])


def test_without_the_fault_the_same_scenario_engages_normally():
    sc = load_scenario(next(p for p in FAULTS if p.stem == "sleeve_frames_dropped"))
    results, (gbx, _veh, tcu) = run_sequence(sc.with_(faults=(), expect=None))
    assert results[0].engaged and tcu.tcu.fault_log == [] and gbx.vents == []


@pytest.mark.parametrize(
    "fault, needle",
    [
        ('kind = "melt"\nmessage = "TCU_SyncCmd"', "'melt' is not one of drop, delay"),
        ('kind = "drop"\nmessage = "NoSuchFrame"', "no message 'NoSuchFrame' in the DBC"),
        ('kind = "drop"', "fault[0].message: missing"),
        ('kind = "kill"', "a kill needs the node"),
        ('kind = "freeze_counter"\nmessage = "GBX_Pressures"', "GBX_Pressures has no alive counter"),
        (
            'kind = "stuck"\nmessage = "GBX_Pressures"\nsignal = "Nope"',
            "'Nope' is not a signal of GBX_Pressures",
        ),
        (
            'kind = "out_of_range"\nmessage = "GBX_SleevePosition"\nsignal = "SleevePosition"\nvalue = 99.0',
            "does not fit the signal's 16 bits",
        ),
        ('kind = "drop"\nmessage = "SIM_Tick"', "clock frames cannot be faulted"),
        ('kind = "drop"\nmessage = "TCU_SyncCmd"\nfrom_ms = 50\nto_ms = 40', "to_ms: must be after from_ms"),
        ('kind = "corrupt"\nmessage = "TCU_SyncCmd"\nbyte = 2', "fault[0].byte: must be 0…1"),
    ],
)
def test_bad_fault_specs_are_named(tmp_path, fault, needle):
    path = tmp_path / "f.toml"
    path.write_text(f'[plant]\nclutch = "wet"\n[[fault]]\n{fault}\n')
    with pytest.raises(ScenarioError) as err:
        load_scenario(path)
    assert str(path) in str(err.value) and needle in str(err.value)


def test_bad_expectations_are_named(tmp_path):
    path = tmp_path / "e.toml"
    path.write_text('[plant]\nclutch = "wet"\n[expect]\nfault_code = "Gremlins"\n')
    with pytest.raises(
        ScenarioError, match=r"expect\.fault_code: 'Gremlins' is not one of None, EngagementTimeout"
    ):
        load_scenario(path)


def test_no_fault_is_detected_in_any_fault_free_shipped_scenario():
    """The monitoring must not cry wolf: Table 3, the realistic cases and the sequences run clean (but for a
    case whose [expect] names the fault it must find: the cold start's EngagementTimeout)."""
    paths = shipped_scenarios("table3") + shipped_scenarios("realistic") + shipped_scenarios("sequences")
    for path in paths:
        sc = load_scenario(path)
        if sc.expect is not None and sc.expect.fault_code is not None:
            continue
        _, (gbx, _veh, tcu) = run_sequence(sc)
        assert tcu.tcu.fault_log == [] and gbx.vents == [], (path.name, tcu.tcu.fault_log, gbx.vents)
        assert tcu.tcu.sleeve_status == "OK"


def test_a_gearbox_process_whose_plant_diverges_exits_1_with_the_line_and_its_summary(tmp_path, capsys):
    from dctsim.ground.errors import PlantDiverged
    from dctsim.scenarios.process.serve import serve

    gbx = SynchroniserPlantNode(load_params(clutch="wet"), "up", 0.25, CODEC)

    def diverge(t):
        raise PlantDiverged(f"plant diverged at t = {t * 1e3:.1f} ms: slip nan rad/s, tool nan rad/s")

    gbx.plant.advance_to = diverge  # the first tick's integration fails
    summary = tmp_path / "GBX.json"
    rc = serve(
        gbx,
        CODEC,
        bus_spec="virtual:dctsim-diverge-test",
        clock="realtime",
        wait_start=False,
        period_s=1e-3,
        summary_path=str(summary),
    )
    assert rc == 1
    assert (
        capsys.readouterr().err.strip().splitlines()[-1]
        == "dctsim GBX: error: plant diverged at t = 0.0 ms: slip nan rad/s, tool nan rad/s"
    )
    assert "plant diverged" in json.loads(summary.read_text())["clock"]["error"]


def _cli(*args, timeout=180):
    import subprocess
    import sys

    return subprocess.run(
        [sys.executable, "-m", "dctsim", *args], capture_output=True, text=True, timeout=timeout
    )


@pytest.mark.slow
def test_dctsim_run_exits_0_when_every_expectation_holds_and_1_when_one_fails(tmp_path):
    path = next(p for p in FAULTS if p.stem == "sleeve_crc_corrupt")
    ok = _cli("run", str(path), "--out", str(tmp_path / "ok"), "--quiet")
    assert ok.returncode == 0, ok.stderr
    assert "PASS  detected within 1.5–4 ms: 2.0 ms" in ok.stdout and "FAIL" not in ok.stdout
    # the same fault with an expectation it cannot meet: found too late for a 1 ms bound, and too early for
    # a window that starts at 3 ms
    for window, shown in (("1", "within 1 ms"), ("[3, 4]", "within 3–4 ms")):
        strict = tmp_path / f"strict{len(window)}.toml"
        strict.write_text(
            path.read_text().replace("detected_within_ms = [1.5, 4]", f"detected_within_ms = {window}")
        )
        bad = _cli("run", str(strict), "--out", str(tmp_path / strict.stem), "--quiet")
        assert bad.returncode == 1, bad.stderr
        assert f"FAIL  detected {shown}: 2.0 ms" in bad.stdout


@pytest.mark.slow
def test_a_fault_file_runs_in_real_time_with_the_same_reaction(tmp_path):
    """The one bounded real-time fault test: the same file, the same detection and reaction (the times come
    later in real time, so only the verdicts are checked). The input timeout is widened so that a stall of
    this loaded machine is not taken for the fault."""
    sc = load_scenario(next(p for p in FAULTS if p.stem == "sleeve_crc_corrupt"))
    sc = sc.with_(calibration_set={"monitoring.input_timeout_cycles": 200})
    result = run(sc, clock="realtime", out=tmp_path)
    assert result.clock == "realtime" and not result.errors, result.errors
    verdicts = {c.what: c for c in result.checks}
    for what in ("TCU reports SleeveSignalE2E", "TCU ends in SafeState", "not engaged"):
        assert verdicts[what].ok, verdicts[what]
    took = float(verdicts["detected within 1.5–4 ms"].detail.split()[0])
    assert took >= 1.5  # never sooner than in lockstep


def test_the_gearbox_accepts_one_lost_command_frame_and_rejects_two():
    """The gearbox's own E2E protection of TCU_SyncCmd (a smart actuator's, AUTOSAR's defaults): a counter
    jump of 2 is accepted, of 3 is a wrong sequence; three bad frames in a row and it vents."""
    from dctsim.dbc.e2e import OK_SOME_LOST

    gbx = SynchroniserPlantNode(load_params(clutch="wet"), "up", 0.25, CODEC)
    cmd = CODEC.frame_id("TCU_SyncCmd")

    def send(counter, t):
        data = CODEC.encode(
            "TCU_SyncCmd", {"ActiveSolenoid": 1, "IdleSolenoid": 0, "ExcitationEngage": 0}, counter=counter
        )
        gbx.on_frame(CODEC.decode(cmd, data), t)
        gbx.step(t)

    for k in range(4):
        send(k, k * 1e-3)
    send(5, 4e-3)  # 3 → 5: one frame lost
    send(8, 5e-3)  # 5 → 8: two lost
    counts = gbx.summary()["command_e2e"]
    assert counts[OK_SOME_LOST] == 1 and counts[WRONG_SEQUENCE] == 1 and gbx.command_status == "OK"
    send(8, 6e-3)
    send(8, 7e-3)  # repeated twice more: three bad frames in a row
    assert gbx.command_status == "E2E_ERROR" and gbx.vents and gbx.vents[-1]["reason"] == "E2eError"
    # README: three good frames in a row heal it; the gearbox takes the command again on the third
    send(9, 8e-3)
    send(10, 9e-3)
    assert gbx.command_status == "E2E_ERROR"
    send(11, 10e-3)
    assert gbx.command_status == "OK" and gbx.vents[-1]["recovered_s"] is not None


def test_an_e2e_receiver_is_valid_exactly_while_its_state_is():
    rx = E2EReceiver()
    assert not rx.valid  # INIT: nothing good yet
    rx.receive(_frame(0))
    assert rx.valid
    for c in (0, 0, 0):  # repeated three times
        rx.receive(_frame(c))
    assert not rx.valid and rx.state == INVALID
