"""The plant as the rest of dctsim sees it: actuator command in, sensor values out, time passed in.

>>> from plant import Plant, load_params
>>> plant = Plant(load_params(clutch="wet"), shift="up", alignment=0.25)
>>> plant.command(active=True)
>>> plant.advance_to(0.001)
>>> round(plant.sensors().sleeve_position_mm, 3) >= 0
True
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from plant import dynamics as dyn
from plant.params import PlantParams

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
        raise ValueError(f"shift must be one of {SHIFTS}, not {shift!r}")
    hub = p.output_speed
    engaged = p.upshift_ratio if shift == "up" else p.downshift_ratio
    engine = engaged * hub
    return hub, engine, engine / p.target_ratio


class Plant:
    """Synchroniser, solenoids, cylinders, drag and excitation tool, stepped with explicit time.

    ``alignment`` F = θ_H/δ ∈ [0, 1): the chamfer alignment when the sleeve first reaches X_C
    (0.5 is tip-on-tip). ``trace``: keep the internal trace (every ``numerics.trace_interval_us``).
    """

    def __init__(self, params: PlantParams, shift: str = "up", alignment: float = 0.25, trace: bool = True,
                 trace_capacity_s: float = 0.05):
        if not (0.0 <= alignment < 1.0):
            raise ValueError(f"alignment must be in [0, 1), not {alignment}")
        self.params = params
        self.shift = shift
        self.alignment = alignment
        self.S, self.M, self.E = dyn.new_state()
        hub, engine, gear = initial_speeds(params, shift)
        self.S[dyn.HUB_SPEED] = hub
        self.S[dyn.ENGINE_SPEED] = engine
        self.S[dyn.SLIP] = gear - hub
        self.S[dyn.TOOL_SPEED] = gear - hub  # the tool turns with the gear, spring unwound
        self.S[dyn.P_ACTIVE] = self.S[dyn.P_IDLE] = params.exhaust_pressure
        self.S[dyn.PS_ACTIVE] = self.S[dyn.PS_IDLE] = params.exhaust_pressure
        self.S[dyn.INITIAL_OFFSET] = (alignment - 0.5) * params.chamfer_pitch  # ψ₀ = θ_H − δ/2
        self.dt = params.step
        self._trace_every = max(1, int(round(params.trace_interval / params.step))) if trace else 0
        # preallocated for the expected run length: growing (a copy) mid-run would stall a real-time tick
        rows = int(trace_capacity_s / params.trace_interval) + 16 if trace else 1
        self._trace = np.zeros((max(rows, 1024) if trace else 1, dyn.N_TRACE))
        self._trace.fill(0.0)  # touch the pages now, not as page faults during the run
        self._rows = 0
        self._steps = 0
        self._active = self._idle = self._excite = 0.0
        if trace:
            dyn._record(self.S, self.M, self._trace, 0)
            self._rows = 1

    # -- inputs --------------------------------------------------------------------------------------
    def command(self, active: bool = False, idle: bool = False, excitation: bool = False) -> None:
        """Set the actuator command (held until changed): the two solenoids and the excitation tool."""
        self._active = 1.0 if active else 0.0
        self._idle = 1.0 if idle else 0.0
        self._excite = 1.0 if excitation else 0.0

    def advance_to(self, t_end: float) -> None:
        """Integrate from the current time to ``t_end`` (s) with the current command held."""
        n = int(round(t_end / self.dt)) - self._steps
        if n <= 0:
            return
        if self._trace_every:
            need = self._rows + n // self._trace_every + 2
            if need > self._trace.shape[0]:
                grown = np.zeros((max(need, 2 * self._trace.shape[0]), dyn.N_TRACE))
                grown[: self._rows] = self._trace[: self._rows]
                self._trace = grown
        self._rows = dyn.advance(self.S, self.M, self.E, self.params, self._active, self._idle, self._excite,
                                 n, self.dt, self._trace, self._rows, self._trace_every)
        self._steps += n
        # the time is the step count times dt, not a running sum, so ticks stay exact
        self.S[dyn.TIME] = self._steps * self.dt

    # -- outputs -------------------------------------------------------------------------------------
    @property
    def time(self) -> float:
        return self._steps * self.dt

    def sensors(self) -> Sensors:
        S = self.S
        hub = S[dyn.HUB_SPEED]
        gear = hub + S[dyn.SLIP]
        return Sensors(
            sleeve_position_mm=S[dyn.POSITION] * 1e3,
            target_gear_rpm=gear * RPM,
            output_shaft_rpm=hub * RPM,
            input_shaft_rpm=self.params.target_ratio * gear * RPM,
            cylinder1_bar=S[dyn.P_ACTIVE] / 1e5,
            cylinder2_bar=S[dyn.P_IDLE] / 1e5,
        )

    @property
    def phase(self) -> str:
        return dyn.PHASE_NAMES[int(self.M[dyn.PHASE])]

    @property
    def engaged(self) -> bool:
        return not math.isnan(self.E[dyn.EV_ENGAGED])

    def events(self) -> dict:
        """Phase event times in s (None if not reached) and the slip at hub contact in rad/s."""
        E = self.E

        def val(i):
            return None if math.isnan(E[i]) else float(E[i])

        return {
            "cone_contact": val(dyn.EV_CONE_CONTACT),
            "synchronised": val(dyn.EV_SYNCHRONISED),
            "unblocked": val(dyn.EV_UNBLOCKED),
            "hub_contact": val(dyn.EV_HUB_CONTACT),
            "interlocked": val(dyn.EV_INTERLOCKED),
            "engaged": val(dyn.EV_ENGAGED),
            "slip_at_hub_contact_rad_s": val(dyn.EV_SLIP_AT_HUB),
        }

    def trace(self) -> dict[str, np.ndarray]:
        """The internal trace as columns (SI units, see plant.dynamics.TRACE_COLUMNS)."""
        data = self._trace[: self._rows]
        return {name: data[:, i].copy() for i, name in enumerate(dyn.TRACE_COLUMNS)}
