"""One row of the plant's internal trace written from its state (the columns of
:data:`plant.state.TRACE_COLUMNS`), compiled like the step that calls it."""

from dctsim.plant import state as st
from dctsim.plant.jit import jit


@jit
def record(S, M, trace, row):
    """Write the trace row ``row`` (the columns of :data:`plant.state.TRACE_COLUMNS`) from the state."""
    trace[row, 0] = S[st.TIME]
    trace[row, 1] = S[st.POSITION]
    trace[row, 2] = S[st.VELOCITY]
    trace[row, 3] = S[st.P_ACTIVE]
    trace[row, 4] = S[st.P_IDLE]
    trace[row, 5] = S[st.PS_ACTIVE]
    trace[row, 6] = S[st.PS_IDLE]
    trace[row, 7] = S[st.SLIP]
    trace[row, 8] = S[st.OFFSET]
    trace[row, 9] = S[st.RING_FORCE]
    trace[row, 10] = S[st.HUB_FORCE]
    trace[row, 11] = S[st.CONE_TORQUE]
    trace[row, 12] = S[st.INDEXING_TORQUE]
    trace[row, 13] = S[st.DRAG_TORQUE]
    trace[row, 14] = M[st.PHASE]
    trace[row, 15] = S[st.TOOL_DEFLECTION]
    trace[row, 16] = S[st.HYDRAULIC_FORCE]
