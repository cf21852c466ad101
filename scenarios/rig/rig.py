"""``dctsim.Rig``: the rig driven tick by tick from a test — send a frame, step, wait for a signal, look at
the plant, inject a fault at a chosen moment.

The rig runs either configuration: the single synchroniser (the default) or the whole gearbox
(``configuration="gearbox"``, ``start_gear=…`` and the like, or a ``[gearbox]`` scenario). The test plays the
vehicle (``VEH``): the rig keeps sending ``VEH_ShiftRequest`` and ``VEH_DriveState`` (the whole gearbox:
``VEH_GearboxDrive``) at their DBC cycle times with the signals the test last gave (counters and CRCs
filled in by the codec), as a node's COM layer would. The gearbox (``GBX``) and the ECU run with it
(:mod:`scenarios.rig.engines`):

- ``clock="inprocess"`` (the default): all in this process, exchanging encoded frames through the codec in
  the lockstep order (the batch wiring): deterministic, an engagement in well under its own duration;
- ``clock="lockstep"``: the local bus server, the gearbox and the ECU as processes, this process the time
  master (what ``dctsim run`` does): the same frames as in process, over a real bus;
- ``clock="realtime"``: the same processes on their own clocks, the test's steps paced by the wall clock.

``ecu`` is our TCU (``"tcu"``, the default, with the scenario's strategy and calibration), any object with
the node interface of :mod:`dctsim.dbc.lockstep` (``name``, ``phase``, ``receives``, ``on_frame``, ``step``;
in process), a command that starts a user's ECU on the bus (a string or a list; ``{bus}`` is replaced by the
bus URL, ``{dbc}`` by the DBC's path, and ``$DCTSIM_BUS`` is set: in lockstep, the default, it must announce
itself with ``TCU_TickAck`` Ready within ``ecu_ready_s`` and answer ``SIM_Tick``; an ECU on its own clock
runs with ``clock="realtime"`` — the rig never changes the clock it was given), or ``None``: the test plays
the ECU too, sending ``TCU_SyncCmd`` itself (sent once a cycle like the vehicle's messages). ``timing="sil"``
runs the TCU's and gearbox's tolerant timeouts (real time on a desktop OS; docs/calibration.md). Choices
are given and read by their DBC names (``SyncRequest="Engage"``, ``SyncState`` reads ``"Engaged"``).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from dctsim.dbc import Codec
from dctsim.ground.errors import RigError, RigInvalid, RigSetupError, WaitTimeout
from dctsim.scenarios.format.scenario import Scenario, load_scenario
from dctsim.scenarios.nodes.assembly import played_messages, scenario_calibration
from dctsim.scenarios.nodes.faults import FaultyNode
from dctsim.scenarios.rig.engines import ECU_READY_S, InProcess, OverTheBus
from dctsim.scenarios.rig.here import GearboxHere
from dctsim.scenarios.rig.history import BusHistory
from dctsim.scenarios.rig.options import PlayedNode, check_overrides, configured, injected_fault, sent_signals
from dctsim.scenarios.rig.records import Frame, GearboxState, PlantState

#: the nodes' own notion of the run's length (s): a rig runs as long as its test steps it
RIG_MAX_S = 3600.0
#: a traced rig keeps the plant's trace of the last this many seconds (≈ 4 MB of rows a second)
TRACE_KEPT_S = 10
#: Rig(clock=…): None picks "inprocess", or "lockstep" for an ECU command
CLOCKS = (None, "inprocess", "lockstep", "realtime")
#: Rig(timing=…): the TCU's and gearbox's timeouts, production or the SIL profile (docs/calibration.md)
TIMINGS = (None, "production", "sil")
#: what a test sends as bytes (a diagnostic tester's ISO-TP frames)
DIAGNOSTIC_REQUESTS = ("TST_DiagRequest", "TST_DiagFunctional")


class Rig(BusHistory):
    """See the module's description. Use as a context manager; ``step``/``wait_for`` advance the time."""

    def __init__(
        self,
        scenario: str | Path | Scenario | None = None,
        *,
        clutch: str | None = None,
        shift: str | None = None,
        alignment: float | None = None,
        strategy: str | None = None,
        params: str | Path | None = None,
        set: Mapping[str, Any] | None = None,  # the CLI's --set, by its name
        calibration: str | Path | None = None,
        cal: Mapping[str, Any] | None = None,
        ecu: Any = "tcu",
        clock: str | None = None,
        max_s: float = 600.0,
        trace: bool = False,
        log: str | Path | None = None,
        nvm: str | Path | None = None,
        configuration: str | None = None,
        start_gear: str | None = None,
        start_rpm: float | None = None,
        preselected: tuple[str, ...] | list[str] | None = None,
        strategies: Mapping[str, str] | None = None,
        timing: str | None = None,
        ecu_ready_s: float = ECU_READY_S,
    ):
        if clock not in CLOCKS:
            raise RigError(f"Rig(clock={clock!r}): one of {', '.join(repr(c) for c in CLOCKS if c)}")
        if timing not in TIMINGS:
            raise RigError(f"Rig(timing={timing!r}): one of {', '.join(repr(c) for c in TIMINGS if c)}")
        if not (isinstance(ecu_ready_s, int | float) and math.isfinite(ecu_ready_s) and ecu_ready_s > 0):
            raise RigError(f"Rig(ecu_ready_s={ecu_ready_s!r}): a time in s, > 0")
        external = isinstance(ecu, str | list | tuple) and ecu != "tcu"
        if clock is None:
            clock = "lockstep" if external else "inprocess"
        if clock == "inprocess" and external:
            raise RigError(f"Rig(ecu={ecu!r}): a command runs on a bus (clock='lockstep' or 'realtime')")
        if trace and clock != "inprocess":
            raise RigError("Rig(trace=True): the plant's trace is kept in process (clock='inprocess')")
        if not (isinstance(max_s, int | float) and math.isfinite(max_s) and max_s > 0):
            raise RigError(f"Rig(max_s={max_s!r}): a time bound in s, > 0")
        if clock != "inprocess" and max_s > RIG_MAX_S:
            raise RigError(f"Rig(max_s={max_s!r}): over a bus a rig runs at most {RIG_MAX_S:g} s")
        for name, given in (("set", set), ("cal", cal)):
            if given is not None and not isinstance(given, Mapping):
                raise RigError(f"Rig({name}={given!r}): a mapping of key → value")
        #: the time bound (simulated s): a test that steps past it fails instead of running on
        self.max_s = max_s
        self.log_path = Path(log) if log is not None else None
        sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario) if scenario else None
        sc = (sc or Scenario(name="rig")).with_(steps=(), max_s=RIG_MAX_S)
        sc = configured(sc, configuration, start_gear, start_rpm, preselected, strategies)
        changes: dict[str, Any] = {
            k: v
            for k, v in (
                ("clutch", clutch),
                ("shift", shift),
                ("alignment", alignment),
                ("strategy", strategy),
                ("timing", timing),
            )
            if v is not None
        }
        if params is not None:
            changes["params"] = Path(params)
        if set:
            changes["param_set"] = {**sc.param_set, **set}
        if calibration is not None:
            changes["calibration"] = Path(calibration)
        if cal:
            changes["calibration_set"] = {**sc.calibration_set, **cal}
        self.scenario = sc.with_(**changes)
        check_overrides(self.scenario, bool(cal))
        BusHistory.__init__(self, Codec())
        self._trace_chunks: deque[dict] = deque(maxlen=TRACE_KEPT_S)
        sc = self.scenario
        nvm_path = Path(nvm).resolve() if nvm is not None else None  # our TCU's fault memory (a file)
        self.period = scenario_calibration(sc).fast_period_ms * 1e-3
        self.configuration = sc.configuration
        held = played_messages(sc, with_ecu=ecu is not None)
        try:
            if clock == "inprocess":
                self.engine: InProcess | OverTheBus = InProcess(sc, self.codec, ecu, trace, nvm_path)
            else:
                here = ecu == "tcu" and clock == "lockstep"  # our TCU: the gearbox here, the bus between
                if here:
                    self.engine = GearboxHere(sc, self.codec, ecu=ecu, clock=clock, nvm=nvm_path)
                else:
                    self.engine = OverTheBus(
                        sc, self.codec, ecu=ecu, clock=clock, nvm=nvm_path, ecu_ready_s=ecu_ready_s
                    )
        except RigSetupError as exc:
            raise RigError(str(exc)) from None
        #: the clock the rig runs: the one it was given (None: "inprocess", or "lockstep" for an ECU command)
        self.clock = self.engine.clock
        self.ecu = ecu
        #: the messages the test plays (the vehicle's; the solenoid command without an ECU) and their signals
        self._held: dict[str, dict[str, Any]] = dict(held)
        self._counters = dict.fromkeys(self._held, 0)
        self._every = {n: max(1, round(self.codec.period_s(n) / self.period)) for n in self._held}
        self._once: list[tuple[str, bytes]] = []  # frames to send once, with the next tick (send_frame)
        #: the test's own frames go out through the faults on them (the scenario's, and inject's)
        self._player = FaultyNode(PlayedNode(), [f for f in sc.faults if f.message in self._held], self.codec)
        #: the messages a fault acts on (the scenario's, inject's): their silence is the test's
        self._silenced = {f.message for f in sc.faults if f.message}
        self._diag: Any = None
        #: the signals ``wait_for`` was asked for, in order (a failing test's report plots them)
        self.waited: list[str] = []
        self.tick = -1  # the first step runs t = 0, as a batch run does
        self.now = 0.0
        self.closed = False

    # -- context ---------------------------------------------------------------------------------------
    def __enter__(self) -> Rig:
        return self

    def __exit__(self, exc_type: object, exc: BaseException | None, tb: object) -> None:
        errors = self.close()
        invalid = self.invalid
        if exc is not None:  # the test's own error goes on, told that the run was not valid
            if invalid:
                exc.add_note(f"INVALID: {invalid}")
            return
        if errors:
            raise RigError("; ".join(errors))
        if invalid:
            raise RigInvalid(f"INVALID: {invalid}")

    def close(self) -> list[str]:
        """Stop the rig (over the bus: its processes); the bus log to ``log=`` if given. What went wrong.
        In real time :attr:`invalid` and :attr:`realtime` then cover the whole run."""
        if self.closed:
            return []
        self.closed = True
        if self.log_path is not None:
            self.write_log(self.log_path)
        return self.engine.close()

    @property
    def invalid(self) -> str | None:
        """Real time: why this test cannot be judged — frames the timeouts under test watch (the rig's own
        too) fell silent beyond the receiver's timeout plus a cycle, no fault of the test on them: the host
        could not keep real time; else None. ``with Rig(…)`` then raises :class:`RigInvalid`."""
        return self.engine.invalid(self._silenced) if isinstance(self.engine, OverTheBus) else None

    @property
    def realtime(self) -> dict[str, Any]:
        """Real time: the rig's lateness, silences past a timeout, the nodes' clock figures (after close)."""
        return self.engine.figures() if isinstance(self.engine, OverTheBus) else {}

    @property
    def gearbox(self) -> Any:
        """The gearbox node itself (in process, and in lockstep with our TCU, where the rig steps it;
        otherwise it is another process's)."""
        if not isinstance(self.engine, InProcess | GearboxHere):
            raise RigError("rig.gearbox: the gearbox runs in another process (read rig.plant)")
        return self.engine.gearbox

    @property
    def traced(self) -> bool:
        """The rig keeps the plant's trace (the single synchroniser's, in process)."""
        gearbox = self.engine.gearbox if isinstance(self.engine, InProcess) else None
        return gearbox is not None and hasattr(gearbox, "plant") and gearbox.plant.traced

    @property
    def rejected(self) -> int:
        """Frames the rig's nodes sent that the DBC refuses (in process; they never arrive)."""
        return getattr(self.engine, "rejected", 0)

    # -- inputs ------------------------------------------------------------------------------------------
    def send(self, message: str, **signals: Any) -> None:
        """Change the signals of a message the test plays (the vehicle's; ``TCU_SyncCmd`` with ``ecu=None``):
        sent from the next tick on, once a cycle. Choices by their DBC names or raw values."""
        if message not in self._held:
            raise RigError(f"send({message!r}): the test plays {', '.join(self._held)}")
        self._held[message].update(sent_signals(self.codec, message, signals))

    def inject(
        self, kind: str, message: str | None = None, *, for_ms: float = math.inf, **options: Any
    ) -> float:
        """A fault of the scenario files' kinds (drop, delay, corrupt, freeze_counter, skip_counter, stuck,
        out_of_range) on ``message`` from the next tick, for ``for_ms`` (ms; default: for good). ``options``:
        the kind's parameters — ``delay_ms``, ``byte``, ``signal``, ``value``, ``skip``. On the frames of our
        gearbox and TCU (over the bus too), not on those of a user's ECU. The whole gearbox: ``seize``
        with ``rail="6/R"`` (no message) seizes that rail's fork where it is. Checked at the call as a
        scenario file's ``[[fault]]`` is (the same checks): a RigError names what is wrong. Returns the time
        (simulated s) the fault begins: :meth:`latency_ms` measures a detection from it."""
        fault = injected_fault(kind, message, for_ms, options, self.now + self.period, self.configuration)
        if message is not None:
            self._silenced.add(message)
        if message is not None and message in self._held:  # one of the test's own messages
            self._player.faults.append(fault)
            return fault.from_s
        try:
            self.engine.inject(fault, "GBX" if kind == "seize" else self.codec.sender(str(message)))
        except RigSetupError as exc:
            raise RigError(str(exc)) from None
        return fault.from_s

    # -- time --------------------------------------------------------------------------------------------
    def step(self, ms: float = 1.0) -> None:
        """Advance ``ms`` milliseconds: a whole number of ticks (of :attr:`period`; 0 advances nothing)."""
        ticks = ms * 1e-3 / self.period if isinstance(ms, int | float) and not isinstance(ms, bool) else None
        if ticks is None or not math.isfinite(ticks) or ticks < -1e-9 or abs(ticks - round(ticks)) > 1e-6:
            raise RigError(
                f"rig.step({ms!r}): a duration in ms, a whole number of ticks of {self.period * 1e3:g} ms"
            )
        for _ in range(round(ticks)):
            self._tick()

    def _tick(self) -> None:
        if self.closed:
            raise RigError("the rig is closed")
        self.tick += 1
        t = round(self.tick * self.period * 1e6) * 1e-6
        if t > self.max_s + 1e-9:
            raise RigError(f"the rig passed its time bound of {self.max_s:g} s (Rig(max_s=…))")
        if self.traced and self.tick % round(1.0 / self.period) == 0:
            self._trace_chunks.append(self.gearbox.plant.take_trace())
        self.now = t
        try:
            frames = self.engine.tick(self.tick, t, self._played_frames())
        except RigSetupError as exc:
            raise RigError(str(exc)) from None
        self.record(frames)

    def send_frame(self, message: str, data: bytes) -> None:
        """Send one frame of ``message`` as it is (no codec: a tester's ISO-TP frame), with the next tick."""
        if message not in DIAGNOSTIC_REQUESTS:
            raise RigError(
                f"send_frame({message!r}): the test sends {', '.join(DIAGNOSTIC_REQUESTS)} as bytes"
            )
        self._once.append((message, bytes(data)))

    @property
    def diag(self) -> Any:
        """A udsoncan client on the rig's bus, a tester of the TCU (its requests step the rig)."""
        if self._diag is None:
            from dctsim.scenarios.rig.diag import rig_client

            self._diag = rig_client(self)
        return self._diag

    def _played_frames(self) -> list[tuple[str, bytes]]:
        out = self._player.step_with(self.now, self._cyclic_frames())
        out, self._once = self._once + out, []
        return out

    def _cyclic_frames(self) -> list[tuple[str, bytes]]:
        out = []
        for name, signals in self._held.items():
            if self.tick % self._every[name]:
                continue
            counter = self._counters[name] % 15 if self.codec.is_protected(name) else None
            self._counters[name] += 1
            out.append((name, self.codec.encode(name, signals, counter)))
        return out

    def wait_for(
        self,
        signal: str,
        expected: Any = None,
        *,
        within_ms: float,
        predicate: Callable[[Any], bool] | None = None,
    ) -> Frame:
        """Step until ``Message.Signal`` equals ``expected`` (a DBC choice name or a number) or satisfies
        ``predicate``, at most ``within_ms``; return the frame that showed it. Raises :class:`WaitTimeout`
        with the signal's last values."""
        message, name = self._split(signal)
        if signal not in self.waited:
            self.waited.append(signal)
        call = f"rig.wait_for({signal!r}, {expected!r})"
        if not (isinstance(within_ms, int | float) and math.isfinite(within_ms) and within_ms >= 0):
            raise RigError(f"{call}: within_ms = {within_ms!r}: a duration in ms, ≥ 0")
        choices = self.codec.choices(message, name)
        if isinstance(expected, str) and expected not in choices.values():
            names = ", ".join(choices.values()) or f"none: {name} is a number"
            raise RigError(f"{call}: {expected!r} is not a value {name} can take ({names})")
        test = predicate or (lambda v: v == expected)
        seen = self._count.get(message, 0)
        deadline = self.now + within_ms * 1e-3
        while True:
            for t, raw in self._since(message, seen):
                if test(self._value(message, name, raw[name])):
                    return self._frame(message, t, raw)
            seen = self._count.get(message, 0)
            if self.now >= deadline - 1e-9:
                break
            self._tick()
        what = f"{expected!r}" if predicate is None else "the predicate"
        raise WaitTimeout(
            f"{signal} did not become {what} within {within_ms:g} ms (t = {self.now * 1e3:.1f} ms); "
            f"its last values: {self._changes(message, name)}"
        )

    def latency_ms(
        self,
        signal: str,
        expected: Any = None,
        *,
        since_s: float,
        within_ms: float,
        predicate: Callable[[Any], bool] | None = None,
    ) -> float:
        """Step until ``Message.Signal`` shows ``expected`` (as :meth:`wait_for`) and give the time from
        ``since_s`` (simulated s: what :meth:`inject` returned, or :attr:`t`) to that frame, ms."""
        frame = self.wait_for(signal, expected, within_ms=within_ms, predicate=predicate)
        return (frame.t - since_s) * 1e3

    @property
    def t(self) -> float:
        """The rig's simulated now, s: the time of the tick stepped last (−1 tick before the first)."""
        return self.now

    # -- outputs ---------------------------------------------------------------------------------------
    def trace(self) -> dict[str, Any]:
        """The plant's internal trace of the last :data:`TRACE_KEPT_S` seconds (SI columns; needs
        ``trace=True``, in process)."""
        import numpy as np

        if not self.traced:
            raise RigError("rig.trace(): the rig keeps no trace (Rig(trace=True), in process)")
        chunks = [*self._trace_chunks, self.gearbox.plant.trace()]
        return {k: np.concatenate([c[k] for c in chunks]) for k in chunks[-1]}

    @property
    def plant(self) -> PlantState | GearboxState:
        """The plant's state after the last tick (over the bus: the record its process wrote then): a
        :class:`PlantState` of the single synchroniser, a :class:`GearboxState` of the whole gearbox."""
        try:
            values = self.engine.plant_state()
        except RigSetupError as exc:
            raise RigError(str(exc)) from None
        return GearboxState(**values) if self.configuration == "gearbox" else PlantState(**values)
