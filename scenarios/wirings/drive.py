"""Drive sequences of the whole gearbox: its gearbox, TCU and vehicle nodes in batch (one process, the
lockstep order) or in lockstep over the local bus (three processes and the time master), the bus log and
the nodes' summaries written to the output folder.

The log of a lockstep run is the same byte for byte run to run (the time master's order, simulated
timestamps); batch gives the same sequence of frames.
"""

from __future__ import annotations

import contextlib
import json
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can

from dctsim.dbc import Codec
from dctsim.dbc.lockstep import CONTROL_STOP
from dctsim.ecu.calibration import SIL_CALIBRATION, load_calibration
from dctsim.ecu.gearbox_tcu import GearboxTcuNode
from dctsim.ecu.preselect import RAILS, RATIOS, SHAFT_OF_GEAR
from dctsim.ecu.strategies import STRATEGIES
from dctsim.ground.errors import RunError, UserError
from dctsim.ground.files import write_atomic
from dctsim.plant.gearbox_node import WholeGearboxNode
from dctsim.plant.model import RPM
from dctsim.plant.node import COMMAND_TIMEOUT_CYCLES, SIL_COMMAND_TIMEOUT_CYCLES
from dctsim.scenarios.format.drive import load_drive
from dctsim.scenarios.nodes.drive import SEQUENCES, DriveSequence, DriveVehicle
from dctsim.scenarios.wirings.batch import run_direct
from dctsim.scenarios.wirings.bus import open_bus
from dctsim.scenarios.wirings.buslog import BusLog, open_writer
from dctsim.scenarios.wirings.supervisor import Supervisor
from dctsim.scenarios.wirings.timemaster import TimeMaster

ROLES = ("GBX", "VEH", "TCU")
CLUTCHES = ("wet", "dry")


def sequence_named(name: str | Path | DriveSequence) -> DriveSequence:
    """A shipped drive sequence by name, or a drive-sequence file (``….toml``, scenarios.format.drive)."""
    if isinstance(name, DriveSequence):
        return name
    if str(name) in SEQUENCES:
        return SEQUENCES[str(name)]
    if str(name).endswith(".toml") or Path(name).exists():
        return load_drive(name)
    raise UserError(
        f"drive {str(name)!r}: no such drive sequence (there are {', '.join(SEQUENCES)}; or a .toml file)"
    )


def strategies_of(assignments: list[str] | None) -> dict[str, str]:
    """``["2/4=sleeve-override", …]`` → rail → strategy (every rail open loop unless given)."""
    out = {}
    for text in assignments or ():
        rail, _, strategy = text.partition("=")
        if rail not in RAILS:
            raise UserError(f"--strategy {text!r}: no rail {rail!r} (the rails are {', '.join(RAILS)})")
        if strategy not in STRATEGIES:
            raise UserError(f"--strategy {text!r}: the strategies are {', '.join(STRATEGIES)}")
        out[rail] = strategy
    return out


def build(
    role: str,
    sequence: DriveSequence,
    clutch: str,
    codec: Codec,
    realtime: bool = False,
    strategies: dict[str, str] | None = None,
):
    """The node ``role`` (GBX, VEH, TCU) of the whole gearbox for ``sequence``; ``realtime``: with the SIL
    timing profile's input timeouts (a desktop OS's deadlines, docs/calibration.md); ``strategies``: rail →
    its synchroniser strategy (open loop where none is given)."""
    engaged = (sequence.start_gear, *sequence.preselected)
    if role == "GBX":
        output = sequence.start_rpm / RPM
        drive = (output, RATIOS[sequence.start_gear] * output, SHAFT_OF_GEAR[sequence.start_gear])
        timeout = SIL_COMMAND_TIMEOUT_CYCLES if realtime else COMMAND_TIMEOUT_CYCLES
        return WholeGearboxNode(codec, clutch, engaged, drive, command_timeout_cycles=timeout)
    if role == "TCU":
        cal = load_calibration(SIL_CALIBRATION if realtime else None)
        return GearboxTcuNode(cal, codec, strategies, engaged=engaged)
    return DriveVehicle(codec, sequence)


@dataclass
class DriveResult:
    sequence: str
    clutch: str
    clock: str
    shifts: list[dict[str, Any]]
    faults: list[dict[str, Any]]
    engagements: dict[str, list[dict[str, Any]]]  # rail → its engage requests (state, time, …)
    log_path: Path | None
    summaries: dict[str, dict[str, Any]] = field(default_factory=dict)


def _result(
    sequence: DriveSequence, clutch: str, clock: str, summaries: dict, log: Path | None
) -> DriveResult:
    tcu = summaries["TCU"]
    return DriveResult(
        sequence.name,
        clutch,
        clock,
        summaries["VEH"]["shifts"],
        tcu["faults"],
        {
            rail: [r for r in body["requests"] if r["request"] == "engage"]
            for rail, body in tcu["rails"].items()
        },
        log,
        summaries,
    )


def run_drive(
    name: str | Path | DriveSequence,
    clutch: str = "wet",
    clock: str = "batch",
    out: Path | None = None,
    strategies: dict[str, str] | None = None,
) -> DriveResult:
    """Run the drive sequence ``name`` (shipped, a file, or a :class:`DriveSequence`); ``out``: where the log
    (``bus.log``, candump with simulated timestamps) and the summaries go."""
    sequence = sequence_named(name)
    if clutch not in CLUTCHES:
        raise UserError(f"--clutch {clutch!r}: must be wet or dry")
    if clock not in ("batch", "lockstep", "realtime"):
        raise UserError(f"--clock {clock!r}: a drive sequence runs in batch, lockstep or realtime")
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
    log_path = out / "bus.log" if out is not None else None  # candump: no wall-clock header
    if clock == "batch":
        codec = Codec()
        nodes = {role: build(role, sequence, clutch, codec, strategies=strategies) for role in ROLES}
        frames: list[tuple[float, int, bytes]] = []
        sink = (lambda *f: frames.append(f)) if log_path is not None else None
        run_direct(tuple(nodes.values()), codec, 1e-3, sequence.duration_s, sink=sink)
        summaries = {role: node.summary() for role, node in nodes.items()}
        if log_path is not None:
            writer = open_writer(log_path)
            for t, frame_id, data in frames:
                writer.on_message_received(
                    can.Message(timestamp=t, arbitration_id=frame_id, data=data, is_extended_id=False)
                )
            writer.stop()
    else:
        if out is None:
            raise UserError(f"a {clock} drive needs --out (its nodes write their summaries there)")
        summaries = _processes(sequence, clutch, out, log_path, clock, strategies or {})
    if out is not None:
        for role, summary in summaries.items():
            write_atomic(out / f"{role}.json", json.dumps(summary, indent=1, default=str))
    return _result(sequence, clutch, clock, summaries, log_path)


def _processes(
    sequence: DriveSequence,
    clutch: str,
    out: Path,
    log_path: Path | None,
    clock: str,
    strategies: dict[str, str],
) -> dict[str, dict]:
    """The three nodes as processes on the local bus, the time master here (lockstep), or their own clocks
    started together (real time, until the vehicle's sequence is done)."""
    codec = Codec()
    supervisor = Supervisor(out, ROLES, set())
    url = supervisor.start_server()
    bus = open_bus(url)
    buslog = BusLog(log_path, codec)
    master = TimeMaster(bus, codec, buslog, supervisor, clock=clock)
    errors: list[str] = []
    try:
        for role in ROLES:
            source = sequence.name if SEQUENCES.get(sequence.name) is sequence else sequence.path
            if source is None:
                raise UserError(f"drive {sequence.name!r}: made in code, it runs in batch (on a bus: a file)")
            argv = [sys.executable, "-m", "dctsim", "drive-node", role.lower(), "--sequence", str(source)]
            argv += ["--clutch", clutch, "--bus", url, "--summary", str(out / f"{role}.json")]
            argv += [arg for rail, name in strategies.items() for arg in ("--strategy", f"{rail}={name}")]
            supervisor.start_command(role, [*argv, "--clock", clock])
        master.wait_ready(60)
        buslog.started = True
        if clock == "lockstep":
            master.run_lockstep(round(sequence.duration_s * 1e3) + 2, lambda tick, t, done: done)
        else:
            master.start_realtime()
            master.acks["VEH"] = (0, False, False)
            master.pump(lambda: master.acks["VEH"][2], "VEH to finish", None, sequence.duration_s + 10)
    except RunError as exc:
        errors.append(str(exc))
    finally:
        with contextlib.suppress(RunError):  # the bus may be gone already
            stop_at = master.final_time_s if clock == "lockstep" else None
            master.send("SIM_Control", {"Command": CONTROL_STOP}, stop_at)
        errors += supervisor.wait_all()
        buslog.close()
        bus.shutdown()
        supervisor.stop_server()
    if errors:
        raise RunError("; ".join(errors))
    if buslog.error is not None:
        raise RunError(buslog.error)
    summaries = {}
    for role in ROLES:
        path = out / f"{role}.json"
        try:
            summaries[role] = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            raise RunError(f"node {role} left no summary ({path}: {exc})") from None
    return summaries
