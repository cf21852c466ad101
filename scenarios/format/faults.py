"""The faults of a scenario file (``[[fault]]``) and of a rig's ``inject``: one set of checks for both."""

from __future__ import annotations

import functools
from typing import Any

from dctsim.dbc import Codec
from dctsim.dbc.busload import configuration as bus_configuration
from dctsim.dbc.layout import RAILS
from dctsim.scenarios.format.checks import fail, field, known, nonneg, one_of, take
from dctsim.scenarios.format.spec import FAULT_KINDS, Fault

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
CONFIGURATION_NAMES = {"single": "the single synchroniser", "gearbox": "the whole gearbox"}


@functools.cache
def codec_of_the_contract() -> Codec:
    """The DBC the fault and expectation fields are checked against (loaded once)."""
    return Codec()


def parse_faults(doc, path, configuration: str = "single") -> tuple[Fault, ...]:
    raw = doc.get("fault", [])
    if not isinstance(raw, list) or not all(isinstance(f, dict) for f in raw):
        fail(path, "fault", "expected [[fault]] tables")
    return tuple(parse_fault(item, path, f"fault[{i}]", configuration) for i, item in enumerate(raw))


def parse_fault(item: dict, path: Any, where: str, configuration: str = "single") -> Fault:
    """One fault table (a scenario file's ``[[fault]]``, or a rig's ``inject``), checked field by field:
    a ScenarioError names ``path`` and the field (``where.key``)."""
    codec = codec_of_the_contract()
    known(item, FAULT_FIELDS, path, where)
    if "kind" not in item:
        fail(path, field(where, "kind"), f"missing ({', '.join(FAULT_KINDS)})")
    kind = take(item, "kind", str, path, where, check=one_of(FAULT_KINDS))
    from_s = take(item, "from_ms", float, path, where, 0.0, nonneg) * 1e-3
    to_s = take(item, "to_ms", float, path, where, float("inf"), nonneg) * 1e-3
    if to_s <= from_s:
        fail(path, field(where, "to_ms"), "must be after from_ms")
    node: str | None = None
    message: str | None = None
    signal: str | None = None
    value: float | None = None
    rail: str | None = None
    if kind == "kill":
        node = take(item, "node", str, path, where, None, one_of(("GBX", "TCU", "VEH")))
        if node is None:
            fail(path, field(where, "node"), "a kill needs the node (GBX, TCU or VEH)")
    elif kind == "seize":
        if configuration != "gearbox":
            fail(path, field(where, "kind"), "a seized rail is the whole gearbox's fault ([gearbox])")
        rail = take(item, "rail", str, path, where, None, one_of(tuple(RAILS)))
        if rail is None:
            fail(path, field(where, "rail"), f"a seize needs the rail ({', '.join(RAILS)})")
    else:
        message = take(item, "message", str, path, where)
        if message is None:
            fail(path, field(where, "message"), "missing (the message the fault acts on)")
        try:
            msg = codec.message(message)
        except Exception:
            fail(path, field(where, "message"), f"no message {message!r} in the DBC")
        if message.startswith("SIM_") or message.endswith("_TickAck"):
            fail(path, field(where, "message"), "the simulation clock frames cannot be faulted")
        if bus_configuration(msg) not in (configuration, "both"):
            fail(
                path,
                field(where, "message"),
                f"{message} is not on {CONFIGURATION_NAMES[configuration]}'s bus",
            )
        if kind in ("freeze_counter", "skip_counter") and not codec.is_protected(message):
            fail(path, field(where, "kind"), f"{message} has no alive counter")
        if kind in ("stuck", "out_of_range"):
            signal = take(item, "signal", str, path, where)
            names = [sg.name for sg in msg.signals if sg.name not in ("CRC", "AliveCounter")]
            if signal is None:
                fail(path, field(where, "signal"), f"missing (the signal to force: {', '.join(names)})")
            if signal not in names:
                fail(
                    path,
                    field(where, "signal"),
                    f"{signal!r} is not a signal of {message} ({', '.join(names)})",
                )
        if kind == "out_of_range":
            value = take(item, "value", float, path, where)
            if value is None:
                fail(path, field(where, "value"), "missing (the value to force)")
            assert signal is not None  # checked just above
            sg = msg.get_signal_by_name(signal)
            bits = 2 ** (sg.length - 1) if sg.is_signed else 2**sg.length
            lo = sg.offset + sg.scale * (-bits if sg.is_signed else 0)
            hi = sg.offset + sg.scale * (bits - 1)
            if not lo <= value <= hi:
                fail(
                    path,
                    field(where, "value"),
                    f"{value} does not fit the signal's {sg.length} bits ([{lo:g}, {hi:g}])",
                )
    byte = take(item, "byte", int, path, where, 2)
    if kind == "corrupt" and message is not None and not 0 <= byte < codec.message(message).length:
        fail(path, field(where, "byte"), f"must be 0…{codec.message(message).length - 1}")
    return Fault(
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
