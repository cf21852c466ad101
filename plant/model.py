"""The plant as the rest of dctsim sees it: actuator command in, sensor values out, time passed in.

>>> from dctsim.plant import Plant, load_params
>>> plant = Plant(load_params(clutch="wet"), shift="up", alignment=0.25)
>>> plant.command(active=True)
>>> plant.advance_to(0.001)
>>> round(plant.sensors().sleeve_position_mm, 3) >= 0
True
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TypedDict

import numpy as np

from dctsim.ground.errors import ParamError, PlantDiverged
from dctsim.plant import dynamics, rest
from dctsim.plant import state as st
from dctsim.plant.jit import direct
from dctsim.plant.params import PlantParams
from dctsim.plant.trace_row import record

RPM = 60.0 / (2.0 * math.pi)
SHIFTS = ("up", "down")


@dataclass(frozen=True)
class Sensors:
    """What the gearbox's sensors measure (units as on the bus)."""

    sleeve_position_mm: float
    target_gear_rpm: float
    output_shaft_rpm: float
    input_shaft_rpm: float
    cylinder1_bar: float
    cylinder2_bar: float


def initial_speeds(p: PlantParams, shift: str) -> tuple[float, float, float]:
    """(ω_H, ω_e, ω_G(0)) in rad/s for an up-shift (3rd engaged) or down-shift (5th engaged).

    model-notes §1.9.7 / §2.5: hub at the output speed; engine (clutch drum) held at the engaged
    gear's speed ω_e = γ_engaged·ω_H; the open clutch has dragged the even input shaft to drum speed,
    so Δω_CL(0) = 0 and ω_G(0) = ω_e/γ₄.
    """
    if shift not in SHIFTS:
        raise ParamError(f"shift must be one of {SHIFTS}, not {shift!r}")
    hub = p.output_speed
    engaged = p.upshift_ratio if shift == "up" else p.downshift_ratio
    engine = engaged * hub
    return hub, engine, engine / p.target_ratio


class Episode(TypedDict):
    """One engagement episode's phase event times (s from the plant's t = 0, None if not reached) and the
    regenerated slip at hub contact (rad/s)."""

    cone_contact: float | None
    synchronised: float | None
    unblocked: float | None
    hub_contact: float | None
    interlocked: float | None
    engaged: float | None
    slip_at_hub_contact_rad_s: float | None
    clash_energy_J: float | None  # ½·I·s² of the slip the interlock zeroed


class Plant:
    """Synchroniser, solenoids, cylinders, drag and excitation tool, stepped with explicit time.

    ``alignment`` F = θ_H/δ ∈ [0, 1): the chamfer alignment when the sleeve first reaches X_C
    (0.5 is tip-on-tip). ``later_alignments``: the alignment for the 2nd, 3rd, … engagement of a sequence
    (None = whatever the slip has turned the gear to since). ``trace``: keep the internal trace (every
    ``numerics.trace_interval_us``).

    One *episode* runs from the sleeve leaving neutral to its return behind the cone (disengagement):
    :meth:`episodes` gives the phase events of each.

    ``hold_at_rest``: a plant at rest is held rather than integrated (:mod:`plant.rest`; off only to compare).
    """

    def __init__(
        self,
        params: PlantParams,
        shift: str = "up",
        alignment: float = 0.25,
        trace: bool = True,
        trace_capacity_s: float = 0.05,
        later_alignments: tuple = (),
        hold_at_rest: bool = True,
    ):
        for value in (alignment, *later_alignments):
            if value is not None and not (0.0 <= value < 1.0):
                raise ParamError(f"alignment must be in [0, 1), not {value}")
        self.params = params
        self.shift = shift
        self.alignment = alignment
        self.S, self.M, self.E = st.new_state()
        hub, engine, gear = initial_speeds(params, shift)
        self.S[st.HUB_SPEED] = hub
        self.S[st.ENGINE_SPEED] = engine
        self.S[st.SLIP] = gear - hub
        self.S[st.TOOL_SPEED] = gear - hub  # the tool turns with the gear, spring unwound
        self.S[st.P_ACTIVE] = self.S[st.P_IDLE] = params.exhaust_pressure
        self.S[st.PS_ACTIVE] = self.S[st.PS_IDLE] = params.exhaust_pressure
        self.alignments = (alignment, *later_alignments)
        self._engagements = 0  # episodes ended, less the override retreats
        self._set_alignment(alignment)
        self._episodes: list[Episode] = []
        self.engine_ratio = params.upshift_ratio if shift == "up" else params.downshift_ratio
        self.dt = params.step
        self._trace_every = max(1, round(params.trace_interval / params.step)) if trace else 0
        # preallocated for the expected run length: growing (a copy) mid-run would stall a real-time tick
        rows = int(trace_capacity_s / params.trace_interval) + 16 if trace else 1
        self._trace = np.zeros((max(rows, 1024) if trace else 1, st.N_TRACE))
        self._trace.fill(0.0)  # touch the pages now, not as page faults during the run
        self._rows = 0
        self._steps = 0
        self._active = self._idle = self._excite = False
        self._tool_armed = True  # the tool may step in (once per engagement)
        self.tool_switch_ins_refused = 0
        self._advance: Callable[..., int] | None = None  # the compiled step loop, resolved on first use
        self._hold: Callable[..., int] | None = None  # plant.rest's, resolved on first use
        self._finite: Callable[..., bool] | None = None  # the range check's, resolved on first use
        self._settled: Callable[..., bool] | None = None
        self._before = (self.S.copy(), self.M.copy())  # the state a tick began from (commands off)
        self._held = (self.S.copy(), self.M.copy())  # the state held at rest
        self.resting = False  # at rest (plant.rest): held, not integrated
        self._may_rest = hold_at_rest
        if trace:
            record(self.S, self.M, self._trace, 0)
            self._rows = 1

    def _set_alignment(self, alignment: float | None) -> None:
        """ψ₀ for the next arrival at X_C; None keeps the physical ψ (model-notes §1.9.6)."""
        if alignment is None:
            self.M[st.TAKE_ALIGNMENT] = 0
        else:
            self.M[st.TAKE_ALIGNMENT] = 1
            self.S[st.INITIAL_OFFSET] = (alignment - 0.5) * self.params.chamfer_pitch  # ψ₀ = θ_H − δ/2

    # -- inputs --------------------------------------------------------------------------------------
    def set_drive(self, hub_speed: float, engine_ratio: float | None) -> None:
        """The vehicle side changes: output shaft (hub) speed ``hub_speed`` in rad/s and the ratio of the gear
        engaged on the other input shaft (None: neutral there, the drum keeps its speed).

        The free gear keeps its absolute speed (its inertia), so the slip s = ω_G − ω_H takes the step;
        an interlocked gear, or a gear held by a stuck cone, turns with the hub (s stays 0).
        """
        S, M = self.S, self.M
        step = hub_speed - S[st.HUB_SPEED]
        held = M[st.LOCKED] == 1 or (M[st.RING] == st.RING_BLOCKING and M[st.CONE_STUCK] == 1)
        if not held:
            S[st.SLIP] -= step
        S[st.TOOL_SPEED] -= step if not held else 0.0
        S[st.HUB_SPEED] = hub_speed
        if engine_ratio is not None:
            self.engine_ratio = engine_ratio
            S[st.ENGINE_SPEED] = engine_ratio * hub_speed

    def command(self, active: bool = False, idle: bool = False, excitation: bool = False) -> None:
        """Set the actuator command (held until changed): the two solenoids and the excitation tool.

        The tool steps in once per engagement (eq. 13: I_C0 before the trigger, I_C after), as the TCU
        commands it; switching it out is always taken. A second switch-in before the engagement has ended
        (the sleeve back behind the cone, or the next engagement of a sequence) is refused and counted in
        :attr:`tool_switch_ins_refused`: no ECU toggles the coupling mid-engagement."""
        self._active = bool(active)
        self._idle = bool(idle)
        excite = bool(excitation)
        if excite and not self._excite:
            if self._tool_armed:
                self._tool_armed = False
            else:
                excite = False
                self.tool_switch_ins_refused += 1
        self._excite = excite

    @property
    def excitation(self) -> bool:
        """The excitation tool is switched in (the command as taken)."""
        return self._excite

    def start_engaged(self) -> None:
        """Begin with the gear engaged: the sleeve at full travel, its teeth between the gear's (the splines
        interlocked, the ring passed), the gear turning with the hub — a gearbox that starts in a gear."""
        S, M = self.S, self.M
        S[st.POSITION] = self.params.full_travel
        S[st.VELOCITY] = 0.0
        S[st.SLIP] = S[st.TOOL_SPEED] = 0.0
        S[st.OFFSET] = -0.5 * self.params.chamfer_pitch  # a tooth gap in front of each tooth
        M[st.RING] = st.RING_PASSED
        M[st.CONE_STUCK] = 0
        M[st.OFFSET_SET] = 1
        M[st.LOCKED] = 1
        M[st.TAKE_ALIGNMENT] = 0

    def resume(self, t: float) -> None:
        """Go on from time ``t`` (s) with the state as it is: a plant left unintegrated while at rest (a
        gearbox's idle rail) is brought to now without integrating the time between."""
        self._steps = round(t / self.dt)
        self.S[st.TIME] = self._steps * self.dt

    def advance_to(self, t_end: float) -> None:
        """Integrate from the current time to ``t_end`` (s) with the current command held."""
        n = round(t_end / self.dt) - self._steps
        if n <= 0:
            return
        if self._trace_every:
            need = self._rows + n // self._trace_every + 2
            if need > self._trace.shape[0]:
                grown = np.zeros((max(need, 2 * self._trace.shape[0]), st.N_TRACE))
                grown[: self._rows] = self._trace[: self._rows]
                self._trace = grown
        quiet = self._may_rest and not (self._active or self._idle or self._excite)
        if quiet and self.resting and self._hold_for(n):
            return
        args = self._step_args(n)
        self.resting = False
        if quiet:
            np.copyto(self._before[0], self.S)
            np.copyto(self._before[1], self.M)
        if self._advance is None:
            self.load_kernels()
        advance = self._advance
        assert advance is not None
        self._rows = advance(*args)
        self._steps += n
        if quiet:
            self._settle()
        if self.M[st.EPISODES] > len(self._episodes):  # an episode ended: keep its events, aim the next
            ended = self._events(st.N_EVENTS)
            self._episodes.append(ended)
            if ended["hub_contact"] is not None and ended["engaged"] is None:
                # pulled back from the hub behind the cone (an override's retreat): the same engagement goes
                # on, and the gear keeps the angle the slip has turned it to
                self._set_alignment(None)
            else:  # the next engagement takes the next given alignment
                self._engagements += 1
                self._tool_armed = True
                k = self._engagements
                self._set_alignment(self.alignments[k] if k < len(self.alignments) else None)
        # the time is the step count times dt, not a running sum, so ticks stay exact
        self.S[st.TIME] = self._steps * self.dt
        self._check_range()

    def _step_args(self, n: int) -> tuple:
        return (
            self.S,
            self.M,
            self.E,
            self.params,
            self._active,
            self._idle,
            self._excite,
            n,
            self.dt,
            self._trace,
            self._rows,
            self._trace_every,
        )

    def load_kernels(self) -> None:
        """Resolve the compiled step, hold and rest check now: the first use in a process loads each from
        numba's cache (tens of ms), which a real-time tick must not pay. Every later call has the same
        argument types."""
        self._advance = direct(dynamics.advance, *self._step_args(1))
        self._hold = direct(rest.hold, self.S, self.M, *self._held, 1, self.dt, self._trace, 0, 1)
        self._settled = direct(rest.settled, self.S, self.M, self.params, *self._before)
        self._finite = direct(dynamics.all_finite, self.S)

    def _hold_for(self, n: int) -> bool:
        """Pass ``n`` steps at rest (the clock and the trace only); False if the state has been changed from
        outside since it was held (then it is integrated again)."""
        if self._hold is None:
            self.load_kernels()
        assert self._hold is not None
        rows = self._hold(self.S, self.M, *self._held, n, self.dt, self._trace, self._rows, self._trace_every)
        if rows < 0:
            return False
        self._rows = rows
        self._steps += n
        self.S[st.TIME] = self._steps * self.dt
        return True

    def _settle(self) -> None:
        """After a tick with every command off: hold the plant from now on if it is at rest (plant.rest)."""
        if self._settled is None:
            self.load_kernels()
        assert self._settled is not None
        if self._settled(self.S, self.M, self.params, *self._before):
            np.copyto(self._held[0], self.S)
            np.copyto(self._held[1], self.M)
            self.resting = True

    def _check_range(self) -> None:
        """Raise PlantDiverged once the state is not finite, or |slip| or the tool's speed relative to the hub
        exceeds ten times the shaft speeds (hub, and gear as the drum would drive it) plus 100 rad/s, rad/s:
        drag and the cone only pull the gear towards the hub or the drum, so a real run stays well inside."""
        S = self.S
        slip, tool = float(S[st.SLIP]), float(S[st.TOOL_SPEED])
        bound = 10.0 * (abs(S[st.HUB_SPEED]) + abs(S[st.ENGINE_SPEED] / self.params.target_ratio) + 100.0)
        if self._finite is None:
            self.load_kernels()
        assert self._finite is not None
        if abs(slip) < bound and abs(tool) < bound and self._finite(S):
            return
        raise PlantDiverged(
            f"plant diverged at t = {self.time * 1e3:.1f} ms: slip {slip:.4g} rad/s, tool {tool:.4g} rad/s "
            f"(physical bound {bound:.0f} rad/s); an excitation command switched in and out while the tool "
            f"swings pumps it (eq. 13's inertia step), else check the parameters"
        )

    # -- outputs -------------------------------------------------------------------------------------
    @property
    def traced(self) -> bool:
        """The plant keeps its internal trace (see :meth:`trace`)."""
        return self._trace_every > 0

    @property
    def hub_speed(self) -> float:
        """ω_H, rad/s."""
        return float(self.S[st.HUB_SPEED])

    @property
    def time(self) -> float:
        return self._steps * self.dt

    def sensors(self) -> Sensors:
        S = self.S
        hub = S[st.HUB_SPEED]
        gear = hub + S[st.SLIP]
        return Sensors(
            sleeve_position_mm=S[st.POSITION] * 1e3,
            target_gear_rpm=gear * RPM,
            output_shaft_rpm=hub * RPM,
            input_shaft_rpm=self.params.target_ratio * gear * RPM,
            cylinder1_bar=S[st.P_ACTIVE] / 1e5,
            cylinder2_bar=S[st.P_IDLE] / 1e5,
        )

    @property
    def phase(self) -> str:
        return st.PHASE_NAMES[int(self.M[st.PHASE])]

    @property
    def engaged(self) -> bool:
        """The sleeve is in the gear now (interlocked, full travel reached)."""
        return bool(self.M[st.LOCKED] == 1) and not math.isnan(self.E[st.EV_ENGAGED])

    def events(self) -> Episode:
        """The current episode's phase event times in s (None if not reached), slip at hub contact in
        rad/s."""
        return self._events(0)

    def episodes(self) -> list[Episode]:
        """The events of every episode so far, the current one last (if the sleeve has left neutral)."""
        current = self.events()
        return self._episodes + ([current] if any(v is not None for v in current.values()) else [])

    def _events(self, base: int) -> Episode:
        E = self.E

        def val(i):
            return None if math.isnan(E[base + i]) else float(E[base + i])

        return {
            "cone_contact": val(st.EV_CONE_CONTACT),
            "synchronised": val(st.EV_SYNCHRONISED),
            "unblocked": val(st.EV_UNBLOCKED),
            "hub_contact": val(st.EV_HUB_CONTACT),
            "interlocked": val(st.EV_INTERLOCKED),
            "engaged": val(st.EV_ENGAGED),
            "slip_at_hub_contact_rad_s": val(st.EV_SLIP_AT_HUB),
            "clash_energy_J": val(st.EV_CLASH_ENERGY),
        }

    def trace(self) -> dict[str, np.ndarray]:
        """The internal trace as columns (SI units, see plant.state.TRACE_COLUMNS): every row recorded since
        the start, or since the last :meth:`take_trace`."""
        data = self._trace[: self._rows]
        return {name: data[:, i].copy() for i, name in enumerate(st.TRACE_COLUMNS)}

    def take_trace(self) -> dict[str, np.ndarray]:
        """The rows recorded since the last take (or the start), handed over and dropped from the plant: a
        node streams its trace to disk this way, so a long run holds about one take's rows in memory."""
        rows = self.trace()
        self._rows = 0
        return rows
