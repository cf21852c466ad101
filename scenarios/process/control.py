"""A node process's control pipes, for a rig that drives it over the bus (``dctsim.Rig``, ``--control``).

In: faults at run time, one JSON object per line on the node's stdin (the fields of
:class:`~scenarios.format.spec.Fault`; ``to_s`` null for good). They are read at every tick before the node
steps; the rig writes a fault before it sends the tick the fault starts at, so in lockstep it applies at
exactly that tick. ``{"reset": PATH}``: the scenario the node is built afresh from at the next
``SIM_Control`` Reset (a rig that keeps the process for its next test writes it before the Reset).
Out (the gearbox only): after every tick a fixed-size record of its state on stdout (its configuration's,
:mod:`scenarios.nodes.snapshots`), written before the tick's ack, so the rig has the tick's record once it
has the ack.
"""

from __future__ import annotations

import json
import math
import os
import select
import time
from dataclasses import asdict
from typing import Any

from dctsim.scenarios.format.spec import Fault
from dctsim.scenarios.nodes.snapshots import snapshot


def reset_line(scenario_path: str) -> bytes:
    """The line that names the scenario of the node's next Reset."""
    return (json.dumps({"reset": scenario_path}) + "\n").encode()


def fault_line(fault: Fault) -> bytes:
    """``fault`` as the line the node reads."""
    fields = asdict(fault)
    if math.isinf(fields["to_s"]):
        fields["to_s"] = None
    return (json.dumps(fields) + "\n").encode()


class NodeControl:
    """The node side: faults from ``fd_in`` into the node's fault list, the gearbox's state to ``fd_out``."""

    def __init__(self, node: Any, fd_in: int = 0, fd_out: int = 1):
        self.node = node  # a FaultyNode (its ``faults`` list is where a fault goes)
        self.fd_in = fd_in
        self.fd_out = fd_out
        #: the gearbox node whose state goes out (None: this node is not the gearbox, or the rig has gone)
        self.gearbox: Any = node if node.name == "GBX" else None
        os.set_blocking(fd_in, False)
        if self.gearbox is not None:
            os.set_blocking(fd_out, False)
        self._partial = b""
        self.closed = False
        self.reset_to: str | None = None  # the scenario of the next Reset, once its line has come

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
            if "reset" in fields:
                self.reset_to = str(fields["reset"])
                continue
            if fields.get("to_s") is None:
                fields["to_s"] = math.inf
            self.node.faults.append(Fault(**fields))

    def reset_scenario(self, timeout_s: float) -> str | None:
        """At a Reset: the scenario path its line names, read (waiting up to ``timeout_s``); None if none
        comes (the rig has gone)."""
        deadline = time.monotonic() + timeout_s
        while self.reset_to is None and not self.closed:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return None
            select.select([self.fd_in], [], [], remaining)
            self.before_step()
        path, self.reset_to = self.reset_to, None
        return path

    def after_step(self) -> None:
        if self.gearbox is None:
            return
        try:  # non-blocking: a rig that is not reading (a test paused) never holds the node up
            os.write(self.fd_out, snapshot(self.gearbox))
        except BlockingIOError:
            pass  # that record is lost; the next one is the gearbox's state then
        except OSError:
            self.gearbox = None  # the rig has gone: no more records
