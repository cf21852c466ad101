"""The bus session of a run with node processes: the bus (the local bus server, an existing bus, or a rig's
lockstep hub), the node processes (:class:`~.supervisor.Supervisor`), the time master — this process's one
bus connection (:class:`~.timemaster.TimeMaster`) — and the bus log (:class:`~.buslog.BusLog`), started,
made ready and stopped in one place. ``dctsim run`` (either configuration, lockstep or real time), the rig
over the bus and a replay all run on it."""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable
from pathlib import Path
from typing import cast

import can

from dctsim.dbc import Codec
from dctsim.dbc.lockstep import CONTROL_STOP
from dctsim.ground.errors import BusError, RunError
from dctsim.scenarios.run.buslog import BusLog
from dctsim.scenarios.run.supervisor import Supervisor
from dctsim.scenarios.run.timemaster import TimeMaster
from dctsim.scenarios.transport.bus import open_bus, parse_bus
from dctsim.scenarios.transport.hub import Hub

#: how long a stop drains what real-time nodes still send before they exit, s at most
DRAIN_S = 10.0
PROMPT_DRAIN_S = 1.0  # a run stopped early: the nodes that saw Stop have stopped by then


class BusSession:
    """One bus session (see the module): ``nodes`` are those started as processes (their files in ``out``),
    ``expected_kills`` those a scenario kills on purpose."""

    def __init__(
        self,
        out: Path,
        nodes: tuple[str, ...],
        codec: Codec,
        *,
        expected_kills: set[str] | None = None,
        progress: Callable[[str], None] | None = None,
    ):
        self.out = Path(out)
        self.codec = codec
        self.progress = progress or (lambda text: None)
        self.supervisor = Supervisor(self.out, nodes, expected_kills or set(), self.progress)
        self.url = ""
        self.bus: can.BusABC | None = None
        self.log: BusLog | None = None
        self.master: TimeMaster | None = None

    # -- set-up ---------------------------------------------------------------------------------------
    def open(self, bus: str = "local") -> str:
        """Open the bus: ``local`` (start the local bus server), ``hub`` (a lockstep hub of this process, for
        our own nodes), or any ``--bus`` value; the URL the nodes get. A bus that cannot be opened raises
        :class:`BusError` (the user's) or :class:`RunError`, with nothing left running."""
        try:
            if bus == "hub":
                hub = Hub(self.out / "bus.sock")
                self.url, self.bus = hub.spec, cast(can.BusABC, hub)
                return self.url
            if bus == "local":
                self.url = self.supervisor.start_server()
            else:
                if parse_bus(bus)["interface"] == "virtual":
                    raise BusError(
                        f"--bus {bus}: python-can's virtual bus is in-process only; nodes in separate "
                        f"processes need the local bus (--bus local), a ws:// URL or socketcan"
                    )
                self.url = bus
            self.bus = open_bus(self.url)
        except (BusError, RunError):
            self.supervisor.stop_server()
            raise
        return self.url

    def begin(
        self,
        log_path: Path | None,
        *,
        clock: str,
        period_s: float = 1e-3,
        node_timeout_s: float = 30.0,
    ) -> TimeMaster:
        """The bus log (to ``log_path``; None: kept by the observers only) and the time master; the master."""
        assert self.bus is not None  # opened first
        self.log = BusLog(log_path, self.codec)
        self.master = TimeMaster(
            self.bus,
            self.codec,
            self.log,
            self.supervisor,
            clock=clock,
            period_s=period_s,
            node_timeout_s=node_timeout_s,
            progress=self.progress,
        )
        return self.master

    def start_node(self, name: str, args: list[str], control: bool = False) -> None:
        """One of our nodes as ``python -m dctsim plant|ecu|veh args…`` (see :class:`Supervisor`)."""
        self.supervisor.start_node(name, args, control)

    def start_command(self, name: str, argv: list[str], env: dict[str, str] | None = None) -> None:
        """A user's program as node ``name``."""
        self.supervisor.start_command(name, argv, env=env)

    def ready(self, timeout_s: float) -> None:
        """Wait until every live node has announced itself; the log records from then on."""
        assert self.master is not None and self.log is not None  # begun first
        self.master.wait_ready(timeout_s)
        self.log.started = True

    # -- the end ----------------------------------------------------------------------------------------
    def stop(self, drain: bool = True, interrupted: bool = False) -> list[str]:
        """Stop the run: SIM_Control Stop (in lockstep at the last tick's time); with ``drain``, the bus read
        while the nodes stop (bounded; in real time what they still send goes to the log); every node waited
        for (terminated, then killed, if it does not stop), the log closed, the bus shut and the server
        stopped. ``interrupted`` (a signal stopped the run) or nodes never all ready: Stop may find a node
        not yet listening, so the nodes still running after a short drain are sent SIGTERM. What went wrong,
        one line each."""
        errors: list[str] = []
        master, bus = self.master, self.bus
        if bus is not None and master is not None:
            with contextlib.suppress(RunError):  # the bus may be gone already
                lockstep = master.clock == "lockstep"
                master.send(
                    "SIM_Control", {"Command": CONTROL_STOP}, master.final_time_s if lockstep else None
                )
        prompt = interrupted or self.log is None or not self.log.started
        if bus is not None and master is not None:
            end = time.monotonic() + (PROMPT_DRAIN_S if prompt else DRAIN_S)
            while drain and time.monotonic() < end and self.supervisor.any_running():
                try:
                    msg = bus.recv(0.05)
                except can.CanError:
                    break
                if msg is not None and master.clock == "realtime" and self.log is not None:
                    self.log.record(msg, None)
        errors += self.supervisor.wait_all(terminate=prompt)
        if self.log is not None:
            self.log.close()
        if bus is not None:
            bus.shutdown()
        self.supervisor.stop_server()
        return errors
