"""The sections of a single synchroniser's scenario file — its sequence — and the faults and expectations
of either configuration's. :mod:`scenarios.format.scenario` reads the file; the format is documented there."""

from __future__ import annotations

import functools
from pathlib import Path
from typing import Any

from dctsim.dbc import Codec
from dctsim.dbc.busload import configuration as bus_configuration
from dctsim.dbc.layout import RAILS
from dctsim.scenarios.format.checks import fail, known, nonneg, one_of, take
from dctsim.scenarios.format.gearbox import GEARBOX_EXPECT_FIELDS, parse_gearbox_expect
from dctsim.scenarios.format.spec import FAULT_KINDS, Expect, Fault, Step

STEP_REQUESTS = ("engage", "disengage", "none")
STEP_FIELDS = {"request", "gear", "at_ms", "after_ms", "alignment", "output_rpm", "ramp_ms", "engaged_gear"}


def parse_steps(doc, path) -> tuple[Step, ...]:
    raw = doc.get("sequence")
    if raw is None:
        return (Step("engage"),)
    if not isinstance(raw, list) or not raw or not all(isinstance(s, dict) for s in raw):
        fail(path, "sequence", "expected one or more [[sequence]] tables")
    steps = []
    for i, item in enumerate(raw):
        where = f"sequence[{i}]"
        known(item, STEP_FIELDS, path, where)
        if "request" not in item:
            fail(path, f"{where}.request", f"missing ({', '.join(STEP_REQUESTS)})")
        request = take(item, "request", str, path, where, check=one_of(STEP_REQUESTS))
        gear = take(item, "gear", int, path, where, 4, lambda v: None if 1 <= v <= 7 else "must be 1…7")
        at_ms = take(item, "at_ms", float, path, where, 0.0, nonneg)
        after_ms = take(item, "after_ms", float, path, where, 0.0, nonneg)
        alignment = take(
            item,
            "alignment",
            float,
            path,
            where,
            None,
            lambda v: None if 0 <= v < 1 else f"{v} is outside [0, 1) (θ_H/δ)",
        )
        if alignment is not None and request != "engage":
            fail(path, f"{where}.alignment", "only an engage step has an alignment")
        output_rpm = take(
            item,
            "output_rpm",
            float,
            path,
            where,
            None,
            lambda v: None if 0 <= v <= 16000 else "must be in [0, 16000] rpm",
        )
        ramp_ms = take(item, "ramp_ms", float, path, where, 0.0, nonneg)
        if ramp_ms and output_rpm is None:
            fail(path, f"{where}.ramp_ms", "needs output_rpm (the speed to ramp to)")
        engaged_gear = take(
            item,
            "engaged_gear",
            int,
            path,
            where,
            None,
            lambda v: None if v in (0, 3, 5) else "must be 3, 5 (the ratios the plant knows) or 0",
        )
        steps.append(
            Step(
                request,
                gear,
                at_ms * 1e-3,
                after_ms * 1e-3,
                output_rpm,
                engaged_gear,
                ramp_ms * 1e-3,
                alignment,
            )
        )
    return tuple(steps)


@functools.cache
def _codec() -> Codec:
    """The DBC the fault and expectation fields are checked against (loaded once)."""
    return Codec()


FAULT_FIELDS = {
    "kind",
    "message",
    "node",
    "from_ms",
    "to_ms",
    "delay_ms",
    "byte",
    "signal",
    "value",
    "skip",
    "rail",
}
#: the [expect] fields of both configurations, and those of the single synchroniser only
EXPECT_FIELDS = {"fault_code", "detected_within_ms", "vented_within_ms", "dtc", "dtc_absent"}
SINGLE_EXPECT_FIELDS = {"final_state", "engaged"}
#: where each configuration's TCU names its faults (the [expect] fault_code's choices)
FAULT_SIGNAL = {"single": ("TCU_SyncStatus", "FaultCode"), "gearbox": ("TCU_GearboxStatus", "Fault")}
CONFIGURATION_NAMES = {"single": "the single synchroniser", "gearbox": "the whole gearbox"}


def parse_faults(doc, path, configuration: str = "single") -> tuple[Fault, ...]:
    raw = doc.get("fault", [])
    if not isinstance(raw, list) or not all(isinstance(f, dict) for f in raw):
        fail(path, "fault", "expected [[fault]] tables")
    codec = _codec()
    out = []
    for i, item in enumerate(raw):
        where = f"fault[{i}]"
        known(item, FAULT_FIELDS, path, where)
        if "kind" not in item:
            fail(path, f"{where}.kind", f"missing ({', '.join(FAULT_KINDS)})")
        kind = take(item, "kind", str, path, where, check=one_of(FAULT_KINDS))
        from_s = take(item, "from_ms", float, path, where, 0.0, nonneg) * 1e-3
        to_s = take(item, "to_ms", float, path, where, float("inf"), nonneg) * 1e-3
        if to_s <= from_s:
            fail(path, f"{where}.to_ms", "must be after from_ms")
        node: str | None = None
        message: str | None = None
        signal: str | None = None
        value: float | None = None
        rail: str | None = None
        if kind == "kill":
            node = take(item, "node", str, path, where, None, one_of(("GBX", "TCU", "VEH")))
            if node is None:
                fail(path, f"{where}.node", "a kill needs the node (GBX, TCU or VEH)")
        elif kind == "seize":
            if configuration != "gearbox":
                fail(
                    path, f"{where}.kind", "a seized rail is the whole gearbox's fault (a [gearbox] scenario)"
                )
            rail = take(item, "rail", str, path, where, None, one_of(tuple(RAILS)))
            if rail is None:
                fail(path, f"{where}.rail", f"a seize needs the rail ({', '.join(RAILS)})")
        else:
            message = take(item, "message", str, path, where)
            if message is None:
                fail(path, f"{where}.message", "missing (the message the fault acts on)")
            try:
                msg = codec.message(message)
            except Exception:
                fail(path, f"{where}.message", f"no message {message!r} in the DBC")
            if message.startswith("SIM_") or message.endswith("_TickAck"):
                fail(path, f"{where}.message", "the simulation clock frames cannot be faulted")
            if bus_configuration(msg) not in (configuration, "both"):
                fail(
                    path,
                    f"{where}.message",
                    f"{message} is not on {CONFIGURATION_NAMES[configuration]}'s bus",
                )
            if kind in ("freeze_counter", "skip_counter") and not codec.is_protected(message):
                fail(path, f"{where}.kind", f"{message} has no alive counter")
            if kind in ("stuck", "out_of_range"):
                signal = take(item, "signal", str, path, where)
                names = [sg.name for sg in msg.signals if sg.name not in ("CRC", "AliveCounter")]
                if signal not in names:
                    fail(
                        path,
                        f"{where}.signal",
                        f"{signal!r} is not a signal of {message} ({', '.join(names)})",
                    )
            if kind == "out_of_range":
                value = take(item, "value", float, path, where)
                if value is None:
                    fail(path, f"{where}.value", "missing (the value to force)")
                assert signal is not None  # checked just above
                sg = msg.get_signal_by_name(signal)
                bits = 2 ** (sg.length - 1) if sg.is_signed else 2**sg.length
                lo = sg.offset + sg.scale * (-bits if sg.is_signed else 0)
                hi = sg.offset + sg.scale * (bits - 1)
                if not lo <= value <= hi:
                    fail(
                        path,
                        f"{where}.value",
                        f"{value} does not fit the signal's {sg.length} bits ([{lo:g}, {hi:g}])",
                    )
        byte = take(item, "byte", int, path, where, 2)
        if kind == "corrupt" and message is not None and not 0 <= byte < codec.message(message).length:
            fail(path, f"{where}.byte", f"must be 0…{codec.message(message).length - 1}")
        out.append(
            Fault(
                kind,
                message,
                node,
                from_s,
                to_s,
                take(item, "delay_ms", float, path, where, 0.0, nonneg) * 1e-3,
                byte,
                signal,
                value,
                take(item, "skip", int, path, where, 3, lambda v: None if 1 <= v <= 13 else "must be 1…13"),
                rail,
            )
        )
    return tuple(out)


def parse_expect(doc, path, configuration: str = "single") -> Expect | None:
    raw = doc.get("expect")
    if raw is None:
        return None
    if not isinstance(raw, dict):
        fail(path, "expect", "expected an [expect] table")
    gearbox = configuration == "gearbox"
    known(raw, EXPECT_FIELDS | (GEARBOX_EXPECT_FIELDS if gearbox else SINGLE_EXPECT_FIELDS), path, "expect")
    codec = _codec()
    fault_code = take(
        raw,
        "fault_code",
        str,
        path,
        "expect",
        None,
        one_of(tuple(codec.choices(*FAULT_SIGNAL[configuration]).values())),
    )
    final_state = take(
        raw,
        "final_state",
        str,
        path,
        "expect",
        None,
        one_of(tuple(codec.choices("TCU_SyncStatus", "SyncState").values())),
    )
    dtc = _expected_dtcs(raw.get("dtc"), path, configuration)
    absent = raw.get("dtc_absent")
    if absent is not None:
        if not isinstance(absent, list):
            fail(path, "expect.dtc_absent", f"expected a list of DTCs, got {absent!r}")
        _expected_dtcs({code: [] for code in absent}, path, configuration, "expect.dtc_absent")
        absent = tuple(absent)
    detected_after, detected_within = _window(raw, "detected_within_ms", path)
    vented_after, vented_within = _window(raw, "vented_within_ms", path)
    return Expect(
        fault_code,
        detected_within,
        final_state,
        vented_within,
        take(raw, "engaged", bool, path, "expect", None),
        detected_after,
        vented_after,
        dtc,
        absent,
        **(parse_gearbox_expect(raw, path, codec) if gearbox else {}),
    )


def _expected_dtcs(
    value: Any, path: Path, configuration: str, where: str = "expect.dtc"
) -> dict[str, tuple[str, ...]] | None:
    """``dtc = { P1712 = ["confirmedDTC", …], … }``: each DTC and the status bits it must have set."""
    from dctsim.ecu.diag.dtc import DTCS, GEARBOX_DTCS, STATUS_BIT_NAMES

    if value is None:
        return None
    if not isinstance(value, dict):
        fail(path, where, f"expected a table of DTC = [status bits], got {value!r}")
    codes = [d.code for d in (GEARBOX_DTCS if configuration == "gearbox" else DTCS)]
    out = {}
    for code, bits in value.items():
        if code not in codes:
            fail(
                path,
                f"{where}.{code}",
                f"not a DTC of {CONFIGURATION_NAMES[configuration]}'s TCU ({', '.join(codes)})",
            )
        if not isinstance(bits, list) or not all(isinstance(b, str) for b in bits):
            fail(path, f"expect.dtc.{code}", f"expected a list of status bit names, got {bits!r}")
        unknown = [b for b in bits if b not in STATUS_BIT_NAMES]
        if unknown:
            fail(
                path,
                f"expect.dtc.{code}",
                f"{', '.join(unknown)}: not a status bit ({', '.join(STATUS_BIT_NAMES)})",
            )
        out[code] = tuple(bits)
    return out


def _window(raw: dict, key: str, path: Path) -> tuple[float | None, float | None]:
    """``key = HIGH`` (at most HIGH ms) or ``key = [LOW, HIGH]`` (between them): (LOW or None, HIGH or
    None)."""
    value = raw.get(key)
    if value is None:
        return None, None
    if isinstance(value, list):
        if len(value) != 2 or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
            fail(path, f"expect.{key}", f"expected a number or [low, high], got {value!r}")
        low, high = float(value[0]), float(value[1])
        if not 0 <= low <= high:
            fail(path, f"expect.{key}", f"[{low:g}, {high:g}]: needs 0 ≤ low ≤ high")
        return low, high
    return None, take(raw, key, float, path, "expect", None, nonneg)
