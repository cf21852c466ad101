"""The sections of a single synchroniser's scenario file — its sequence — and the faults and expectations
of either configuration's. :mod:`scenarios.format.scenario` reads the file; the format is documented there."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from dctsim.scenarios.format.checks import fail, known, listed, nonneg, one_of, take
from dctsim.scenarios.format.faults import CONFIGURATION_NAMES, codec_of_the_contract
from dctsim.scenarios.format.gearbox import GEARBOX_EXPECT_FIELDS, parse_gearbox_expect
from dctsim.scenarios.format.spec import Expect, Step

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


#: the [expect] fields of both configurations, and those of the single synchroniser only
EXPECT_FIELDS = {"fault_code", "detected_within_ms", "vented_within_ms", "dtc", "dtc_absent"}
SINGLE_EXPECT_FIELDS = {"final_state", "final_fault", "engaged", "fault_sequence"}
#: where each configuration's TCU names its faults (the [expect] fault_code's choices)
FAULT_SIGNAL = {"single": ("TCU_SyncStatus", "FaultCode"), "gearbox": ("TCU_GearboxStatus", "Fault")}


def parse_expect(doc, path, configuration: str = "single") -> Expect | None:
    raw = doc.get("expect")
    if raw is None:
        return None
    if not isinstance(raw, dict):
        fail(path, "expect", "expected an [expect] table")
    gearbox = configuration == "gearbox"
    known(raw, EXPECT_FIELDS | (GEARBOX_EXPECT_FIELDS if gearbox else SINGLE_EXPECT_FIELDS), path, "expect")
    codec = codec_of_the_contract()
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
    final_fault = take(
        raw,
        "final_fault",
        str,
        path,
        "expect",
        None,
        one_of(tuple(codec.choices(*FAULT_SIGNAL[configuration]).values())),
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
        final_fault=final_fault,
        fault_sequence=(
            listed(
                raw,
                "fault_sequence",
                one_of(tuple(codec.choices(*FAULT_SIGNAL[configuration]).values())),
                path,
            )
            if "fault_sequence" in raw and not gearbox
            else None
        ),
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
