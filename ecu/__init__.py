"""The virtual TCU: COM layer, synchroniser state machine, the three strategies, calibration.

Knows the gearbox only through bus signals (``dbc``); never imports ``plant``.
"""

from ecu.calibration import DEFAULT_CALIBRATION, Calibration, CalibrationError, load_calibration
from ecu.states import FaultCode, SyncRequest, SyncState
from ecu.strategies import STRATEGIES
from ecu.tcu import Tcu

__all__ = ["DEFAULT_CALIBRATION", "Calibration", "CalibrationError", "FaultCode", "STRATEGIES", "SyncRequest",
           "SyncState", "Tcu", "load_calibration"]
