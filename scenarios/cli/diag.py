"""``dctsim diag``: a diagnostic tester of the TCU on any bus — udsoncan over can-isotp, a thin client.

dctsim diag --bus ws://127.0.0.1:PORT/ dtc [--mask 0xFF]     the DTCs, their status bits decoded
dctsim diag --bus … snapshot P1712                            a DTC's freeze frames
dctsim diag --bus … read 0xF189 0x0101                        data identifiers
dctsim diag --bus … clear                                     ClearDiagnosticInformation (all DTCs)
dctsim diag --bus … session extended                          DiagnosticSessionControl
dctsim diag --bus … write override.stop_speed_mm_s 20         a calibration value (applies at the next reset)
dctsim diag --bus … reset                                     ECUReset (the TCU restarts)
dctsim diag --bus … routine engage                            RoutineControl: start, then its results

``write`` and ``routine`` open the extended session and unlock security first, as a workshop tester does.
"""

from __future__ import annotations

import argparse
import logging
import struct
import sys
from typing import Any

from dctsim.ground.errors import DiagError, UserError
from dctsim.scenarios.cli.common import bus_default


def _number(text: str) -> int:
    try:
        return int(text, 0)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number (0x… or decimal)") from None


def add(sub: Any) -> None:
    p = sub.add_parser("diag", help="a UDS tester of the TCU (udsoncan over ISO-TP) on a bus")
    p.add_argument("--bus", metavar="BUS", help="the bus the TCU is on (default: $DCTSIM_BUS)")
    p.add_argument("--timeout", type=float, default=2.0, metavar="S", help="per request (default 2 s)")
    what = p.add_subparsers(dest="what", required=True)
    dtc = what.add_parser("dtc", help="the DTCs whose status has a bit of MASK")
    dtc.add_argument("--mask", type=_number, default=0xFF)
    snap = what.add_parser("snapshot", help="a DTC's snapshot records (freeze frames)")
    snap.add_argument("dtc", help="P1712 or 0x171200")
    read = what.add_parser("read", help="data identifiers")
    read.add_argument("dids", nargs="+", type=_number)
    what.add_parser("clear", help="clear every DTC")
    session = what.add_parser("session", help="change the diagnostic session")
    session.add_argument("session", choices=("default", "extended"))
    write = what.add_parser("write", help="a calibration value (key or DID), in the key's unit")
    write.add_argument("key", help="e.g. override.stop_speed_mm_s or 0x0302")
    write.add_argument("value", type=float)
    what.add_parser("reset", help="ECUReset: the TCU restarts with the calibration values written")
    routine = what.add_parser("routine", help="start a routine, then read its results")
    routine.add_argument("routine", choices=sorted(ROUTINES))
    p.set_defaults(func=run_diag)


#: the TCU's routines by name (RoutineControl identifiers)
ROUTINES = {"engage": 0x0201, "disengage": 0x0202, "learn": 0x0203}


def _calibration_did(text: str):
    """The writable DID named by a calibration key or a number."""
    from dctsim.ecu.diag.caldids import CALIBRATION_DIDS

    for d in CALIBRATION_DIDS.values():
        if text == d.key:
            return d
    try:
        return CALIBRATION_DIDS[int(text, 0)]
    except (ValueError, KeyError):
        known = ", ".join(f"{d.key} (0x{d.did:04X})" for d in CALIBRATION_DIDS.values())
        raise UserError(
            f"diag write {text!r}: not a writable calibration value (these are {known})"
        ) from None


def _dtc_number(text: str) -> int:
    from dctsim.ecu.diag.dtc import DtcDefinition

    if text[:1].upper() in "PCBU" and len(text) == 5:
        return DtcDefinition(text.upper(), "", "").number
    try:
        return int(text, 0)
    except ValueError:
        raise UserError(f"diag snapshot {text!r}: a DTC is P1712 or 0x171200") from None


def _code(number: int) -> str:
    from dctsim.ecu.diag.dtc import BY_NUMBER

    known = BY_NUMBER.get(number)
    if known is not None:
        return f"{known.code} ({known.fault})"
    return f"0x{number:06X}"


def run_diag(args: argparse.Namespace) -> int:
    import isotp
    import udsoncan
    from udsoncan.client import Client
    from udsoncan.connections import PythonIsoTpConnection
    from udsoncan.exceptions import (
        InvalidResponseException,
        NegativeResponseException,
        TimeoutException,
        UnexpectedResponseException,
    )

    from dctsim.ecu.diag import security_key
    from dctsim.ecu.diag.tester import tester_data_identifiers
    from dctsim.scenarios.transport.bus import open_bus

    for name in ("UdsClient", "Connection", "isotp"):  # their log lines would repeat ours: one line only
        logging.getLogger(name).disabled = True
    bus = open_bus(bus_default(args))
    address = isotp.Address(isotp.AddressingMode.Normal_11bits, txid=0x7E1, rxid=0x7E9)
    stack = isotp.CanStack(bus, address=address, params={"tx_padding": 0xCC, "tx_data_min_length": 8})
    config: Any = dict(udsoncan.configs.default_client_config)
    config.update(
        data_identifiers=tester_data_identifiers(),
        request_timeout=args.timeout,
        p2_timeout=args.timeout,
        use_server_timing=False,
        dtc_snapshot_did_size=2,
        security_algo=lambda level, seed, params=None: security_key(int.from_bytes(seed, "big")).to_bytes(
            4, "big"
        ),
    )
    try:
        with Client(PythonIsoTpConnection(stack), config=config) as client:
            return _ask(client, args)
    except NegativeResponseException as exc:
        raise DiagError(f"the TCU refused: {exc.response.code_name} (0x{exc.response.code:02X})") from None
    except TimeoutException:
        where = args.bus or "the bus"
        raise DiagError(f"no answer from the TCU within {args.timeout:g} s (is it on {where}?)") from None
    except (InvalidResponseException, UnexpectedResponseException) as exc:
        raise DiagError(f"the TCU's answer is not one to the request: {_first_line(exc)}") from None
    except (ValueError, IndexError, KeyError, TypeError, struct.error) as exc:  # an answer udsoncan took
        raise DiagError(f"cannot read the TCU's answer: {type(exc).__name__}: {_first_line(exc)}") from None
    finally:
        bus.shutdown()


def _first_line(exc: Exception) -> str:
    text = str(exc).strip()
    return text.splitlines()[0][:200] if text else type(exc).__name__


def _ask(client: Any, args: argparse.Namespace) -> int:
    from dctsim.ecu.diag.dtc import STATUS_BIT_NAMES

    if args.what == "dtc":
        dtcs = client.get_dtc_by_status_mask(args.mask).service_data.dtcs
        for dtc in dtcs:
            status = dtc.status.get_byte_as_int()
            bits = ", ".join(name for i, name in enumerate(STATUS_BIT_NAMES) if status >> i & 1)
            print(f"{_code(dtc.id):32s} status 0x{status:02X}: {bits or '-'}")
        if not dtcs:
            print(f"no DTC with a status bit of 0x{args.mask:02X}")
    elif args.what == "snapshot":
        number = _dtc_number(args.dtc)
        (dtc,) = client.get_dtc_snapshot_by_dtc_number(number, record_number=0xFF).service_data.dtcs or (
            None,
        )
        if dtc is None or not dtc.snapshots:
            print(f"{_code(number)}: no snapshot (not failed since the last clear)")
        for snap in dtc.snapshots if dtc is not None else ():
            print(f"record {snap.record_number}  0x{snap.did:04X} = {snap.data[0]}")
    elif args.what == "read":
        from dctsim.ecu.diag.tester import tester_data_identifiers

        served = tester_data_identifiers()  # either TCU's: the single synchroniser's, the whole gearbox's
        unknown = [f"0x{d:04X}" for d in args.dids if d not in served]
        if unknown:
            known = ", ".join(f"0x{d:04X}" for d in sorted(served))
            raise UserError(f"diag read {', '.join(unknown)}: not a data identifier of a TCU ({known})")
        values = client.read_data_by_identifier(args.dids).service_data.values
        from dctsim.ecu.diag.caldids import CALIBRATION_DIDS

        for did, value in values.items():
            if isinstance(value, str):  # an identification string
                shown = value
            elif isinstance(value[0], bytes):
                shown = value[0].decode(errors="replace")
            else:  # a struct's fields, one or more numbers
                shown = " ".join(str(v) for v in value)
            cal = CALIBRATION_DIDS.get(did)
            unit = f"  ({cal.key} = {value[0] / cal.scale:g})" if cal is not None else ""
            print(f"0x{did:04X} = {shown}{unit}")
    elif args.what == "clear":
        client.clear_dtc(0xFFFFFF)
        print("DTCs cleared")
    elif args.what == "session":
        client.change_session(1 if args.session == "default" else 3)
        print(f"{args.session} session")
    elif args.what == "reset":
        client.ecu_reset(1)
        print("the TCU restarted")
    elif args.what in ("write", "routine"):
        client.change_session(3)
        client.unlock_security_access(1)
        _write(client, args) if args.what == "write" else _routine(client, args)
    sys.stdout.flush()
    return 0


def _write(client: Any, args: argparse.Namespace) -> None:
    d = _calibration_did(args.key)
    raw = round(args.value * d.scale)
    client.write_data_by_identifier(d.did, raw)
    print(f"{d.key} = {raw / d.scale:g} written (0x{d.did:04X}); it applies at the next reset or start")


def _routine(client: Any, args: argparse.Namespace) -> None:
    """Start the routine, then read its results until it has ended (at most ``--timeout`` × 5)."""
    import time

    from udsoncan.services import RoutineControl

    rid = ROUTINES[args.routine]
    client.routine_control(rid, RoutineControl.ControlType.startRoutine)
    print(f"routine {args.routine} (0x{rid:04X}) started")
    deadline = time.monotonic() + 5 * args.timeout
    while True:
        record = client.routine_control(rid, RoutineControl.ControlType.requestRoutineResults)
        status = record.service_data.routine_status_record
        if _ended(args.routine, status) or time.monotonic() > deadline:
            break
        time.sleep(0.05)
    print(f"results: {_results(args.routine, status)}")


def _ended(routine: str, status: bytes) -> bool:
    from dctsim.ecu.learn import RUNNING
    from dctsim.ecu.states import SyncState

    if routine == "learn":
        return bool(status) and status[0] != RUNNING
    at_rest = (
        SyncState.ENGAGED if routine == "engage" else SyncState.IDLE,
        SyncState.FAILED,
        SyncState.SAFE_STATE,
    )
    return bool(status) and status[0] in at_rest


def _results(routine: str, status: bytes) -> str:
    from dctsim.ecu.learn import NOT_FOUND, REASONS
    from dctsim.ecu.states import SyncState

    if routine != "learn" or len(status) != 6:
        state = SyncState(status[0]).name if status and status[0] in set(SyncState) else "?"
        time_ms = int.from_bytes(status[1:3], "big") / 100 if len(status) >= 3 else 0.0
        return f"state {state}, engagement time {time_ms:g} ms"
    ring, hub = int.from_bytes(status[1:3], "big"), int.from_bytes(status[3:5], "big")
    words = {1: "running", 2: "completed", 3: "aborted"}.get(status[0], "?")
    reason = {v: k for k, v in REASONS.items()}.get(status[5], "?")

    def mm(raw: int) -> str:
        return "not found" if raw == NOT_FOUND else f"{raw / 1e3:.3f} mm"

    return f"{words}{' (' + reason + ')' if reason else ''}; ring contact {mm(ring)}, hub contact {mm(hub)}"
