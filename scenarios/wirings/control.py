"""A node process's control pipes, for a rig that drives it over the bus (``dctsim.Rig``, ``--control``).

In: faults at run time, one JSON object per line on the node's stdin (the fields of
:class:`~scenarios.format.spec.Fault`; ``to_s`` null for good). They are read at every tick before the node
steps; the rig writes a fault before it sends the tick the fault starts at, so in lockstep it applies at
exactly that tick.
Out (the gearbox only): after every tick a fixed-size record of the plant's state on stdout
(:data:`SNAPSHOT`), written before the tick's ack, so the rig has the tick's record once it has the ack.
"""

from __future__ import annotations

import json
import math
import os
import struct
from dataclasses import asdict
from typing import Any

from dctsim.plant import state as st
from dctsim.plant.state import PHASE_NAMES
from dctsim.scenarios.format.spec import Fault

#: the plant's state after a tick: time s, sleeve travel mm (as its sensor reads it), sleeve speed mm/s,
#: cylinder pressures bar (1, 2), cone slip rad/s, the time the current engagement engaged s (NaN: not yet),
#: phase code, engaged — the fields of ``rig.plant``
SNAPSHOT = struct.Struct("<7dB?")


def fault_line(fault: Fault) -> bytes:
    """``fault`` as the line the node reads."""
    fields = asdict(fault)
    if math.isinf(fields["to_s"]):
        fields["to_s"] = None
    return (json.dumps(fields) + "\n").encode()


def snapshot(plant: Any) -> bytes:
    """The plant's state now as a :data:`SNAPSHOT` record."""
    s = plant.sensors()
    return SNAPSHOT.pack(
        plant.time,
        float(s.sleeve_position_mm),
        float(plant.S[st.VELOCITY] * 1e3),
        float(s.cylinder1_bar),
        float(s.cylinder2_bar),
        float(plant.S[st.SLIP]),
        float(plant.E[st.EV_ENGAGED]),
        PHASE_NAMES.index(plant.phase),
        bool(plant.engaged),
    )


def read_snapshot(record: bytes) -> dict[str, Any]:
    """A :data:`SNAPSHOT` record as the fields of :class:`~scenarios.wirings.rig.PlantState`."""
    t, sleeve, speed, p1, p2, slip, engaged_at, phase, engaged = SNAPSHOT.unpack(record)
    return {
        "time_s": t,
        "sleeve_mm": sleeve,
        "sleeve_speed_mm_s": speed,
        "cylinder1_bar": p1,
        "cylinder2_bar": p2,
        "slip_rad_s": slip,
        "engaged_at_s": None if math.isnan(engaged_at) else engaged_at,
        "phase": PHASE_NAMES[phase],
        "engaged": engaged,
    }


def snapshot_values(plant: Any) -> dict[str, Any]:
    """The plant's state now, exactly as a rig over the bus reads it from the record."""
    return read_snapshot(snapshot(plant))


class NodeControl:
    """The node side: faults from ``fd_in`` into the node's fault list, the plant's state to ``fd_out``."""

    def __init__(self, node: Any, fd_in: int = 0, fd_out: int = 1):
        self.node = node  # a FaultyNode (its ``faults`` list is where a fault goes)
        self.fd_in = fd_in
        self.fd_out = fd_out
        self.plant = getattr(node, "plant", None)
        os.set_blocking(fd_in, False)
        if self.plant is not None:
            os.set_blocking(fd_out, False)
        self._partial = b""
        self.closed = False

    def before_step(self) -> None:
        if self.closed:
            return
        try:
            chunk = os.read(self.fd_in, 1 << 16)
        except BlockingIOError:
            return
        if not chunk:  # the rig closed the pipe: no more faults come
            self.closed = True
            return
        lines = (self._partial + chunk).split(b"\n")
        self._partial = lines.pop()
        for line in lines:
            fields = json.loads(line)
            if fields.get("to_s") is None:
                fields["to_s"] = math.inf
            self.node.faults.append(Fault(**fields))

    def after_step(self) -> None:
        if self.plant is None:
            return
        try:  # non-blocking: a rig that is not reading (a test paused) never holds the node up
            os.write(self.fd_out, snapshot(self.plant))
        except BlockingIOError:
            pass  # that record is lost; the next one is the plant's state then
        except OSError:
            self.plant = None  # the rig has gone: no more records
