"""The plant's state as flat arrays: state S (floats), modes M (integers), phase event times E.

Flat arrays indexed by the constants below let the step compile to plain machine code. Units: SI
throughout (m, m/s, Pa, rad, rad/s, N, N·m, s). Speeds and angles of the gear are *relative to the hub*,
which turns at ω_H (SEED §2).
"""

import numpy as np

# --- state vector S --------------------------------------------------------------------------------
TIME = 0  # s
POSITION = 1  # sleeve travel x, m, + towards the target gear
VELOCITY = 2  # m/s
P_ACTIVE = 3  # cylinder 1 (pushes +x), Pa gauge
P_IDLE = 4  # cylinder 2 (pushes −x), Pa gauge
PS_ACTIVE = 5  # solenoid 1 output, Pa
PS_IDLE = 6  # solenoid 2 output, Pa
SLIP = 7  # cone slip s = ω_G − ω_H, rad/s
GEAR_ANGLE = 8  # ∫s dt, rad (unwrapped)
OFFSET = 9  # ψ: gear tooth tip − sleeve tooth tip, rad, wrapped to [−δ/2, δ/2)
TOOL_DEFLECTION = 10  # θ_C − θ_gear, rad
TOOL_SPEED = 11  # θ̇_C relative to the hub, rad/s
RING_FORCE = 12  # axial ring chamfer contact force, N (diagnostic)
HUB_FORCE = 13  # axial hub chamfer contact force, N (diagnostic)
CONE_TORQUE = 14  # on the gear, N·m (diagnostic)
INDEXING_TORQUE = 15  # on the gear, N·m (diagnostic)
DRAG_TORQUE = 16  # on the gear, N·m (diagnostic)
ANGLE_AT_UNBLOCK = 17  # gear angle when the ring began to turn back, rad
BLOCKING_SIGN = 18  # side the ring blocked on, sgn(s) at cone contact
INITIAL_OFFSET = 19  # ψ₀ = θ_H − δ/2, taken when the sleeve first reaches X_C (model-notes §1.9.6)
HUB_SPEED = 20  # ω_H, rad/s
ENGINE_SPEED = 21  # ω_e, clutch drum, rad/s
HYDRAULIC_FORCE = 22  # N (diagnostic)
VOID_ACTIVE = (
    23  # vapour cavity in cylinder 1, m³ (0 unless it cavitated): refilled before the pressure rises
)
VOID_IDLE = 24  # vapour cavity in cylinder 2, m³
LOAD_AT_UNBLOCK = 25  # the ring's axial load on the cone when it began to turn back, N (option A)
N_STATE = 26

# --- modes M ---------------------------------------------------------------------------------------
RING = 0  # RING_FREE / RING_BLOCKING / RING_UNBLOCKING / RING_PASSED
CONE_STUCK = 1  # 1 while the pressed cone sticks (eq. 1, lines 3–4)
OFFSET_SET = 2  # 1 once ψ has been initialised at X_C
LOCKED = 3  # 1 once the splines interlock: gear turns with the hub
PHASE = 4
STEP_COUNT = 5
EPISODES = 6  # engagement episodes ended so far (sleeve withdrawn behind the cone, model-notes §1.9.4)
TAKE_ALIGNMENT = 7  # 1: set ψ from INITIAL_OFFSET at the next X_C crossing; 0: keep the physical ψ
TOOL_STEPPED = 8  # 1 while the tool's inertia step ΔI is switched in (eq. 13)
OVERRIDING = 9  # 1 from the idle solenoid's first command in an unfinished engagement until interlock
# (or until the episode ends, the sleeve back behind the cone: it cannot tell a retreat from an abort)
N_MODES = 10

RING_FREE, RING_BLOCKING, RING_UNBLOCKING, RING_PASSED = 0, 1, 2, 3

# phases, as the trace and reports name them
PRESYNC, SYNCHRONISING, UNBLOCKING, SECONDARY, INDEXING, FINAL_TRAVEL, ENGAGED, WITHDRAWING = range(8)
PHASE_NAMES = (
    "presync",
    "synchronising",
    "unblocking",
    "secondary",
    "indexing",
    "final_travel",
    "engaged",
    "withdrawing",
)

# --- events E (first occurrence, s; NaN until it happens) -----------------------------------------
EV_CONE_CONTACT = 0
EV_SYNCHRONISED = 1
EV_UNBLOCKED = 2
EV_HUB_CONTACT = 3
EV_INTERLOCKED = 4
EV_ENGAGED = 5
EV_SLIP_AT_HUB = 6  # value, rad/s: the regenerated slip when the sleeve reaches X_C
EV_CLASH_ENERGY = 7  # value, J: ½·I·s² of the slip the splines' interlock zeroes (the dog clash)
N_EVENTS = 8
# E holds two sets: [0, N_EVENTS) the current episode, [N_EVENTS, 2·N_EVENTS) the last one that ended

# --- trace columns ---------------------------------------------------------------------------------
TRACE_COLUMNS = (
    "time_s",
    "position_m",
    "velocity_m_s",
    "p_active_pa",
    "p_idle_pa",
    "ps_active_pa",
    "ps_idle_pa",
    "slip_rad_s",
    "offset_rad",
    "ring_force_n",
    "hub_force_n",
    "cone_torque_nm",
    "indexing_torque_nm",
    "drag_torque_nm",
    "phase",
    "tool_deflection_rad",
    "hydraulic_force_n",
)
N_TRACE = len(TRACE_COLUMNS)


def new_state():
    """Fresh (S, M, E) arrays; the caller fills the initial conditions."""
    S = np.zeros(N_STATE)
    M = np.zeros(N_MODES, dtype=np.int64)
    E = np.full(2 * N_EVENTS, np.nan)
    return S, M, E
