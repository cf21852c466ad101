"""The checks a fault scenario makes of the rig's reaction: its ``[expect]`` against the node summaries."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import cast

from dctsim.dbc import Codec
from dctsim.scenarios.format.spec import Expect, Fault
from dctsim.scenarios.results.summaries import NodeSummaries


@dataclass
class Check:
    """One expectation of a fault scenario, checked: what was expected, whether it held, what was seen."""

    what: str
    ok: bool
    detail: str = ""

    def to_json(self) -> dict:
        return {"check": self.what, "ok": self.ok, "detail": self.detail}


def window(low: float | None, high: float) -> str:
    return f"within {high:g} ms" if low is None else f"within {low:g}–{high:g} ms"


def inside(took_ms: float, low: float | None, high: float) -> bool:
    """``took_ms`` at most ``high`` (and at least ``low``, if given), with 1 ns to spare for float times."""
    return took_ms <= high + 1e-6 and (low is None or took_ms >= low - 1e-6)


def check(
    expect: Expect | None,
    faults: tuple[Fault, ...],
    summaries: NodeSummaries,
    codec: Codec,
    clock_offsets: Mapping[str, float] | None = None,
) -> list[Check]:
    """The expectations of a fault scenario against the node summaries (a killed node has none).
    Times are mapped onto one clock by ``clock_offsets`` (node → its start minus the reference node's, s)."""
    if expect is None:
        return []
    offsets = clock_offsets or {}
    start = min((f.from_s + offsets.get(f.target(codec), 0.0) for f in faults), default=0.0)
    tcu, gbx, veh = (
        cast(dict, s) if s is not None else None for s in (summaries.tcu, summaries.gbx, summaries.veh)
    )
    checks = []
    checks += fault_checks(expect, (tcu or {}).get("fault_log", []), start)
    if expect.final_state is not None:
        want = expect.final_state
        got = (tcu or {}).get("sync_state")
        checks.append(Check(f"TCU ends in {expect.final_state}", got == want, f"ends in {got}"))
    if expect.final_fault is not None:
        got = (tcu or {}).get("fault_code")
        want = expect.final_fault
        checks.append(Check(f"TCU's fault at the end is {want}", got == want, f"it is {got}"))
    if expect.fault_sequence is not None:
        log = (tcu or {}).get("fault_log", [])
        seen = list(dict.fromkeys(e["fault"] for e in log))
        order = list(expect.fault_sequence)
        logged = ", ".join(f"{e['fault']} at {e['t'] * 1e3:.1f} ms" for e in log[:12])
        more = f" and {len(log) - 12} more" if len(log) > 12 else ""
        checks.append(
            Check(
                f"faults in order: {', '.join(order) or 'none'}",
                seen == order,
                f"logged {logged or 'none'}{more}",
            )
        )
    if expect.vented_within_ms is not None:
        checks.append(vent_check(expect, gbx, start, offsets.get("GBX", 0.0)))
    if expect.engaged is not None:
        steps = (veh or {}).get("steps", [])
        outcome = next((s.get("outcome") for s in steps if s["request"] == "engage"), None)
        engaged = outcome == "engaged"
        if veh is None and gbx is not None:  # the requester was the node killed: ask the plant
            engaged = any(e.get("engaged") is not None for e in gbx.get("episodes", []))
        checks.append(
            Check(
                "engaged" if expect.engaged else "not engaged",
                engaged == expect.engaged,
                f"first engagement: {outcome or ('engaged' if engaged else 'not engaged')}",
            )
        )
    checks += dtc_checks(expect, tcu)
    return checks


def vent_check(
    expect: Expect, gbx: Mapping | None, start: float, gbx_offset: float, cylinders: str = "both cylinders"
) -> Check:
    """``vented_within_ms``: the first loss of the command after the fault, and when the plant had vented
    (every cylinder < 10 % of supply), ``gbx_offset`` mapping the plant's clock onto the reference's."""
    assert expect.vented_within_ms is not None
    what = f"plant vents {window(expect.vented_after_ms, expect.vented_within_ms)}"
    vents = [
        v
        for v in (gbx or {}).get("vents", [])
        if v.get("vented_s") is not None and v["t"] + gbx_offset >= start - 1e-9
    ]  # a vent before the fault is not its answer
    if not vents:
        return Check(what, False, "did not vent")
    vented_s = vents[0]["vented_s"]
    took = (vented_s + gbx_offset - start) * 1e3
    loss = (vents[0]["t"] + gbx_offset - start) * 1e3
    return Check(
        what,
        inside(took, expect.vented_after_ms, expect.vented_within_ms),
        f"command lost ({vents[0]['reason']}) after {loss:.1f} ms, {cylinders} < 10 % supply after "
        f"{took:.1f} ms",
    )


def dtc_checks(expect: Expect, tcu: Mapping | None) -> list[Check]:
    """``dtc`` (each DTC with its status bits set) and ``dtc_absent`` (none of them failed) against the
    fault memory the TCU reported."""
    from dctsim.ecu.diag.dtc import CONFIRMED, PENDING, STATUS_BIT_NAMES, TEST_FAILED, TEST_FAILED_THIS_CYCLE

    checks = []
    statuses = (tcu or {}).get("dtcs", {})
    for code, bits in (expect.dtc or {}).items():
        status = statuses.get(code)
        if status is None:
            checks.append(Check(f"DTC {code}", False, "the TCU reported no fault memory"))
            continue
        missing = [b for b in bits if not status >> STATUS_BIT_NAMES.index(b) & 1]
        have = ", ".join(n for k, n in enumerate(STATUS_BIT_NAMES) if status >> k & 1) or "none"
        detail = f"status 0x{status:02X} ({have})" + (f"; lacks {', '.join(missing)}" if missing else "")
        checks.append(Check(f"DTC {code} {' '.join(bits)}", not missing, detail))
    failed_bits = TEST_FAILED | TEST_FAILED_THIS_CYCLE | PENDING | CONFIRMED
    for code in expect.dtc_absent or ():
        if tcu is None or "dtcs" not in tcu:
            checks.append(Check(f"DTC {code} absent", False, "the TCU reported no fault memory"))
            continue
        status = statuses.get(code, 0)
        checks.append(Check(f"DTC {code} absent", not status & failed_bits, f"status 0x{status:02X}"))
    return checks


def fault_checks(expect: Expect, log: list, start: float) -> list[Check]:
    """``fault_code`` (the TCU logs it after the fault started at ``start``, s) and
    ``detected_within_ms``, against the TCU's fault log (entries with ``t``, ``fault``, maybe ``where``)."""
    if expect.fault_code is None:
        return []
    name = expect.fault_code  # the summaries name faults as the DBC does
    hits = [e for e in log if e["fault"] == name and e["t"] >= start - 1e-9]
    if not hits:
        seen = sorted({e["fault"] for e in log})
        detail = f"not logged after {start * 1e3:.1f} ms (logged: {', '.join(seen) or 'none'})"
        return [Check(f"TCU reports {name}", False, detail)]
    first = hits[0]
    took = (first["t"] - start) * 1e3
    where = f" ({first['where']})" if first.get("where") else ""
    checks = [
        Check(
            f"TCU reports {name}", True, f"at {first['t'] * 1e3:.1f} ms{where}, {took:.1f} ms after the fault"
        )
    ]
    if expect.detected_within_ms is not None:
        checks.append(
            Check(
                f"detected {window(expect.detected_after_ms, expect.detected_within_ms)}",
                inside(took, expect.detected_after_ms, expect.detected_within_ms),
                f"{took:.1f} ms",
            )
        )
    return checks
