"""A plant at rest is not integrated: its state is held, its clock and trace go on.

Most of a run's simulated time is a gear engaged and the solenoids off (a test waits on the bus, a sequence
idles between shifts), and integrating it costs the same 200 steps a tick as an engagement. The plant is at
rest, and held, once a tick with every command off has left it

- exactly as it was (every state and mode but the clock: the step is a function of the state and the
  command only, so every later step would change nothing either), or
- engaged and settled: the splines interlocked, the sleeve stopped (|v| < :data:`REST_SLEEVE_SPEED` at the
  tick's end and moved less than :data:`REST_TRAVEL` over it), both cylinders and both solenoid outputs
  within :data:`REST_PRESSURE` of exhaust, the excitation tool (if fitted) still. What is left of the decay
  is below anything a sensor resolves (position 5 µm, pressure 0.01 bar on the bus) and moves nothing: the
  gear turns with the hub.

A held plant wakes when a command is energised, or anything changes its state from outside (the vehicle
side's speeds, a gearbox handing a sleeve over): the held copy no longer matches. Every wiring runs the same
plant, so lockstep and batch stay equal to the last digit; an engagement's events are never touched (they
happen before the rest).
"""

import math

from dctsim.plant import state as st
from dctsim.plant.jit import jit
from dctsim.plant.schema import TOOL_FITTED
from dctsim.plant.trace_row import record

REST_SLEEVE_SPEED = 1e-6  # m/s
REST_TRAVEL = 1e-9  # m over the tick
REST_PRESSURE = 1.0  # Pa from exhaust (1e-5 bar)
REST_TOOL_SPEED = 1e-6  # rad/s, the tool relative to the hub
REST_TOOL_DEFLECTION = 1e-6  # rad


@jit
def same(S, M, ref_S, ref_M):
    """``S``/``M`` equal ``ref_S``/``ref_M`` in every state and mode but the clock (time, step count)."""
    for i in range(1, st.N_STATE):  # index 0 is the clock
        if S[i] != ref_S[i]:
            return False
    for i in range(st.N_MODES):  # noqa: SIM110 (a loop numba compiles, not a generator)
        if i != st.STEP_COUNT and M[i] != ref_M[i]:
            return False
    return True


@jit
def settled(S, M, p, before_S, before_M):
    """The tick (from ``before_S``/``before_M`` to ``S``/``M``, every command off) left the plant at rest."""
    if same(S, M, before_S, before_M):
        return True
    if M[st.LOCKED] != 1 or math.isnan(S[st.POSITION]):
        return False
    if abs(S[st.VELOCITY]) >= REST_SLEEVE_SPEED or abs(S[st.POSITION] - before_S[st.POSITION]) >= REST_TRAVEL:
        return False
    for i in (st.P_ACTIVE, st.P_IDLE, st.PS_ACTIVE, st.PS_IDLE):
        if not abs(S[i] - p.exhaust_pressure) < REST_PRESSURE:
            return False
    if p.tool_fitted == TOOL_FITTED:
        return abs(S[st.TOOL_SPEED]) < REST_TOOL_SPEED and abs(S[st.TOOL_DEFLECTION]) < REST_TOOL_DEFLECTION
    return True


@jit
def hold(S, M, held_S, held_M, n_steps, dt, trace, row, trace_every):
    """``n_steps`` steps of ``dt`` (s) of a plant at rest: the clock and the trace only, as the step would
    write them. Returns the next free trace row, or −1 (nothing done) if the state is no longer the held
    one."""
    if not same(S, M, held_S, held_M):
        return -1
    for _ in range(n_steps):
        S[st.TIME] = S[st.TIME] + dt
        M[st.STEP_COUNT] += 1
        if trace_every > 0 and M[st.STEP_COUNT] % trace_every == 0 and row < trace.shape[0]:
            record(S, M, trace, row)
            row += 1
    return row
