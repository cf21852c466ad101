"""``dctsim.Rig``: the rig driven tick by tick from a test — send a frame, step, wait for a signal, look at
the plant, inject a fault at a chosen moment.

The test plays the vehicle (``VEH``): the rig keeps sending ``VEH_ShiftRequest`` and ``VEH_DriveState``
at their DBC cycle times with the signals the test last gave (counters and CRCs filled in by the codec), as a
node's COM layer would. The gearbox (``GBX``) and the ECU run with it:

- ``clock="inprocess"``: all in this process, exchanging encoded frames through the codec in the lockstep
  order (the batch wiring): deterministic, an engagement in well under its own duration.

``ecu`` is our TCU (``"tcu"``, the default, with the scenario's strategy and calibration), any object with
the node interface of :mod:`dctsim.dbc.lockstep` (``name``, ``phase``, ``receives``, ``on_frame``, ``step``),
or ``None``: the test plays the ECU too, sending ``TCU_SyncCmd`` itself (sent once a cycle like the
vehicle's messages). Choices are given and read by their DBC names (``SyncRequest="Engage"``,
``SyncState`` reads ``"Engaged"``).
"""

from __future__ import annotations

import itertools
import math
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from dctsim.dbc import Codec
from dctsim.dbc.codec import FrameRejected
from dctsim.dbc.lockstep import Node
from dctsim.errors import UserError
from dctsim.plant import state as st
from dctsim.plant.model import RPM
from dctsim.scenarios.format.scenario import Scenario, load_scenario
from dctsim.scenarios.format.spec import Fault
from dctsim.scenarios.nodes.assembly import build_nodes
from dctsim.scenarios.nodes.faults import FaultyNode

#: the frames of each message the rig keeps for :meth:`Rig.frames` (a minute of a 1 ms message)
HISTORY = 60_000
#: the nodes' own notion of the run's length (s): a rig runs as long as its test steps it
RIG_MAX_S = 3600.0
#: a traced rig keeps the plant's trace of the last this many seconds (≈ 4 MB of rows a second)
TRACE_KEPT_S = 10
#: the messages the test plays as the vehicle, sent from t = 0 with these signals until changed
VEHICLE = ("VEH_ShiftRequest", "VEH_DriveState")


class RigError(UserError, ValueError):
    """A message, signal or choice the DBC does not have, or an option the rig does not take."""


class WaitTimeout(AssertionError):
    """:meth:`Rig.wait_for` did not see what it waited for; the message shows the signal's last values."""


@dataclass(frozen=True)
class Frame:
    """A frame on the rig's bus: simulated time (s), message name, signals (choices by their DBC names)."""

    t: float
    name: str
    signals: Mapping[str, Any]


@dataclass(frozen=True)
class PlantState:
    """The plant now, read only: sleeve travel (mm) and speed (mm/s), cylinder pressures (bar), cone slip
    (rad/s), the phase's name, engaged."""

    time_s: float
    sleeve_mm: float
    sleeve_speed_mm_s: float
    cylinder1_bar: float
    cylinder2_bar: float
    slip_rad_s: float
    phase: str
    engaged: bool


class Rig:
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
        clock: str = "inprocess",
        max_s: float = 600.0,
        trace: bool = False,
    ):
        if clock != "inprocess":
            raise RigError(f"Rig(clock={clock!r}): this rig runs in process (clock='inprocess')")
        #: the time bound (simulated s): a test that steps past it fails instead of running on
        self.max_s = max_s
        sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario) if scenario else None
        sc = (sc or Scenario(name="rig")).with_(steps=(), max_s=RIG_MAX_S)
        changes: dict[str, Any] = {
            k: v
            for k, v in (
                ("clutch", clutch),
                ("shift", shift),
                ("alignment", alignment),
                ("strategy", strategy),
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
        self.codec = Codec()
        # the nodes see a one-second run: the plant's trace starts that small and is taken once a second
        rig = build_nodes(self.scenario.with_(max_s=1.0), self.codec, trace=trace)
        self._trace_chunks: deque[dict] = deque(maxlen=TRACE_KEPT_S)
        self.period = rig.period_s
        self.gearbox = rig.gearbox
        gbx = rig.gbx if isinstance(rig.gbx, FaultyNode) else FaultyNode(rig.gbx, [], self.codec)
        nodes: list[Node] = [gbx]
        self.ecu: Node | None = None
        if ecu == "tcu":
            tcu = rig.tcu if isinstance(rig.tcu, FaultyNode) else FaultyNode(rig.tcu, [], self.codec)
            self.ecu = tcu
            nodes.append(tcu)
        elif ecu is not None:
            if isinstance(ecu, str):
                raise RigError(f"Rig(ecu={ecu!r}): 'tcu', None, or an object with the node interface")
            self.ecu = ecu
            nodes.append(ecu)
        self.nodes = nodes
        self._phases = sorted({n.phase for n in nodes} | {0})  # the test's own frames go out in phase 0
        self._ids = {m.name: m.frame_id for m in self.codec.db.messages}
        self._receivers = {m.name: [n for n in nodes if m.name in n.receives] for m in self.codec.db.messages}
        self._played = VEHICLE + (() if self.ecu is not None else ("TCU_SyncCmd",))
        params_now = rig.gearbox.params
        self._held: dict[str, dict[str, Any]] = {
            "VEH_ShiftRequest": {"SyncRequest": 0, "TargetGear": 4},
            "VEH_DriveState": {
                "OutputShaftSpeed": params_now.output_speed * RPM,
                "EngagedGear": 3 if self.scenario.shift == "up" else 5,
            },
        }
        if self.ecu is None:
            self._held["TCU_SyncCmd"] = {"ActiveSolenoid": 0, "IdleSolenoid": 0, "ExcitationEngage": 0}
        self._counters = dict.fromkeys(self._held, 0)
        self._every = {n: max(1, round(self.codec.period_s(n) / self.period)) for n in self._held}
        #: per message: (time, decoded signals) of the last HISTORY frames, and how many were ever seen
        self._history: dict[str, deque[tuple[float, dict]]] = {}
        self._count: dict[str, int] = {}
        self._choice_names: dict[str, dict[str, dict[int, str]]] = {}
        self._raw: deque[tuple[float, int, bytes]] = deque(maxlen=20 * HISTORY)  # for write_log
        self.tick = -1  # the first step runs t = 0, as a batch run does
        self.now = 0.0
        self.rejected = 0

    # -- context ---------------------------------------------------------------------------------------
    def __enter__(self) -> Rig:
        return self

    def __exit__(self, *exc: object) -> None:
        return None

    # -- inputs ------------------------------------------------------------------------------------------
    def send(self, message: str, **signals: Any) -> None:
        """Change the signals of a message the test plays (the vehicle's; ``TCU_SyncCmd`` with ``ecu=None``):
        sent from the next tick on, once a cycle. Choices by their DBC names or raw values."""
        if message not in self._held:
            raise RigError(f"send({message!r}): the test plays {', '.join(self._held)}")
        db = self.codec.message(message)
        known = {s.name for s in db.signals} - {"CRC", "AliveCounter"}
        for name, value in signals.items():
            if name not in known:
                raise RigError(f"send({message!r}): no signal {name!r} (it has {', '.join(sorted(known))})")
            if isinstance(value, str):
                try:
                    value = self.codec.choice_value(message, name, value)
                except Exception:
                    names = ", ".join(self.codec.choices(message, name).values()) or "none"
                    raise RigError(f"send({message!r}): {name} = {value!r} is not one of {names}") from None
            self._held[message][name] = value

    def inject(self, kind: str, message: str, *, for_ms: float = math.inf, **options: Any) -> None:
        """A fault of the scenario files' kinds (drop, delay, corrupt, freeze_counter, skip_counter, stuck,
        out_of_range) on ``message`` from now, for ``for_ms`` (ms; default: for good). ``options``: the
        kind's parameters — ``delay_ms``, ``byte``, ``signal``, ``value``, ``skip``."""
        sender = self.codec.sender(message)
        node = next((n for n in self.nodes if n.name == sender and isinstance(n, FaultyNode)), None)
        if node is None:
            raise RigError(
                f"inject({kind!r}, {message!r}): its sender {sender} is not one of the rig's nodes"
            )
        delay_ms = options.pop("delay_ms", 0.0)
        fault = Fault(
            kind=kind,
            message=message,
            from_s=self.now + self.period,
            to_s=self.now + self.period + for_ms * 1e-3,
            delay_s=delay_ms * 1e-3,
            **options,
        )
        node.faults.append(fault)

    # -- time --------------------------------------------------------------------------------------------
    def step(self, ms: float = 1.0) -> None:
        """Advance ``ms`` milliseconds (whole ticks)."""
        for _ in range(max(1, round(ms * 1e-3 / self.period))):
            self._tick()

    def _tick(self) -> None:
        self.tick += 1
        t = round(self.tick * self.period * 1e6) * 1e-6
        if t > self.max_s + 1e-9:
            raise RigError(f"the rig passed its time bound of {self.max_s:g} s (Rig(max_s=…))")
        if self.tick % round(1.0 / self.period) == 0 and self.gearbox.plant.traced:
            self._trace_chunks.append(self.gearbox.plant.take_trace())
        self.now = t
        for phase in self._phases:
            out: list[tuple[str, bytes]] = []
            if phase == 0:
                out += self._played_frames()
            for node in self.nodes:
                if node.phase == phase:
                    out += [(name, data) for name, data in node.step(t)]
            for name, data in out:
                self._deliver(name, data, t)

    def _played_frames(self) -> list[tuple[str, bytes]]:
        out = []
        for name, signals in self._held.items():
            if self.tick % self._every[name]:
                continue
            counter = self._counters[name] % 15 if self.codec.is_protected(name) else None
            self._counters[name] += 1
            out.append((name, self.codec.encode(name, signals, counter)))
        return out

    def _deliver(self, name: str, data: bytes, t: float) -> None:
        frame_id = self._ids[name]
        try:
            decoded = self.codec.accept(frame_id, data)
        except FrameRejected:
            self.rejected += 1
            return
        if decoded is None:
            return
        for node in self._receivers[name]:
            node.on_frame(decoded, t)
        self._history.setdefault(name, deque(maxlen=HISTORY)).append((t, decoded.signals))
        self._count[name] = self._count.get(name, 0) + 1
        self._raw.append((t, frame_id, data))

    def _names(self, message: str) -> dict[str, dict[int, str]]:
        """The signals of ``message`` that have DBC choice names (looked up once per message)."""
        names = self._choice_names.get(message)
        if names is None:
            db = self.codec.message(message)
            names = {s.name: self.codec.choices(message, s.name) for s in db.signals if s.choices}
            self._choice_names[message] = names
        return names

    def _value(self, message: str, signal: str, raw: Any) -> Any:
        names = self._names(message).get(signal)
        return names.get(int(raw), raw) if names else raw

    def _frame(self, message: str, t: float, raw: dict) -> Frame:
        return Frame(t, message, {k: self._value(message, k, v) for k, v in raw.items()})

    def _since(self, message: str, seen: int) -> list[tuple[float, dict]]:
        """The frames of ``message`` after the first ``seen`` ever (those still kept)."""
        history = self._history.get(message, deque())
        new = min(self._count.get(message, 0) - seen, len(history))
        return list(itertools.islice(reversed(history), new))[::-1]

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

    # -- outputs ---------------------------------------------------------------------------------------
    def _split(self, signal: str) -> tuple[str, str]:
        message, _, name = signal.partition(".")
        try:
            db = self.codec.message(message)
        except Exception:
            raise RigError(f"{signal!r}: no message {message!r} in the DBC") from None
        if name not in {s.name for s in db.signals}:
            raise RigError(f"{signal!r}: {message} has no signal {name!r}")
        return message, name

    def _changes(self, message: str, name: str, last: int = 8) -> str:
        changes: list[tuple[float, Any]] = []
        for t, raw in self._history.get(message, ()):
            value = self._value(message, name, raw[name])
            if not changes or changes[-1][1] != value:
                changes.append((t, value))
        if not changes:
            return f"none: no {message} frame was seen"
        return ", ".join(f"{v!r} from {t * 1e3:.1f} ms" for t, v in changes[-last:])

    def last_frames(self, n: int = 6) -> list[Frame]:
        """The last ``n`` frames of each message seen, in time order (what a failing test's report shows)."""
        frames = [
            self._frame(message, t, raw)
            for message, history in self._history.items()
            for t, raw in list(itertools.islice(reversed(history), n))
        ]
        return sorted(frames, key=lambda f: f.t)[-4 * n :]

    def signal(self, signal: str) -> Any:
        """The last value of ``Message.Signal`` on the bus (a choice by its DBC name); None if not seen."""
        message, name = self._split(signal)
        history = self._history.get(message)
        return self._value(message, name, history[-1][1][name]) if history else None

    def frames(self, message: str) -> list[Frame]:
        """The frames of ``message`` seen so far (the last :data:`HISTORY`), decoded, simulated times."""
        self._split(f"{message}.{self.codec.message(message).signals[0].name}")
        return [self._frame(message, t, raw) for t, raw in self._history.get(message, ())]

    def trace(self) -> dict[str, Any]:
        """The plant's internal trace of the last :data:`TRACE_KEPT_S` seconds (SI columns; needs
        ``trace=True``)."""
        import numpy as np

        chunks = [*self._trace_chunks, self.gearbox.plant.trace()]
        return {k: np.concatenate([c[k] for c in chunks]) for k in chunks[-1]}

    def write_log(self, path: str | Path) -> Path:
        """The frames of the rig's bus so far (the last 1.2 M) as a log any python-can tool reads (format by
        suffix), simulated time stamps."""
        import can

        from dctsim.scenarios.wirings.buslog import open_writer

        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        writer = open_writer(path)
        for t, frame_id, data in self._raw:
            writer.on_message_received(
                can.Message(timestamp=t, arbitration_id=frame_id, data=data, is_extended_id=False)
            )
        writer.stop()
        return path

    @property
    def plant(self) -> PlantState:
        p = self.gearbox.plant
        s = p.sensors()
        return PlantState(
            time_s=p.time,
            sleeve_mm=float(s.sleeve_position_mm),
            sleeve_speed_mm_s=float(p.S[st.VELOCITY] * 1e3),
            cylinder1_bar=float(s.cylinder1_bar),
            cylinder2_bar=float(s.cylinder2_bar),
            slip_rad_s=float(p.S[st.SLIP]),
            phase=p.phase,
            engaged=p.engaged,
        )
