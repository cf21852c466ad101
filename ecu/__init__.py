"""The virtual TCU: COM layer, synchroniser state machine, the three strategies, calibration, monitors,
diagnostics (``diag/``) — the single synchroniser's TCU (``single/``) and the whole gearbox's with its
pre-selection layer (``gearbox/``).

Knows the gearbox only through bus signals (``dbc``); never imports ``plant``.
"""

from dctsim.ecu.calibration import DEFAULT_CALIBRATION, SIL_TIMING, Calibration, load_calibration
from dctsim.ecu.single.tcu import Tcu
from dctsim.ecu.states import FaultCode, SyncRequest, SyncState
from dctsim.ecu.strategies import STRATEGIES
from dctsim.ground.errors import CalibrationError

__all__ = [
    "DEFAULT_CALIBRATION",
    "SIL_TIMING",
    "STRATEGIES",
    "Calibration",
    "CalibrationError",
    "FaultCode",
    "SyncRequest",
    "SyncState",
    "Tcu",
    "load_calibration",
]
