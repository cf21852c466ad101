"""States of the synchroniser state machine; their numbers are the DBC choices of TCU_SyncStatus.SyncState."""

from enum import IntEnum


class SyncState(IntEnum):
    IDLE = 0  # neutral, nothing requested
    ENGAGING = 1  # active cylinder pressurised, sleeve on its way
    HUB_ZONE = 2  # sleeve in the hub-contact zone: indexing (override armed, tool triggered)
    OVERRIDE_RETRACT = 3  # override: idle cylinder pushes the sleeve back clear of the hub
    ENGAGED = 4  # sleeve at full travel
    DISENGAGING = 5  # sleeve driven back to neutral
    FAILED = 6  # engagement gave up (timeout, retries exhausted); both solenoids off
    SAFE_STATE = 7  # input lost or implausible; both solenoids off


class FaultCode(IntEnum):
    NONE = 0
    ENGAGEMENT_TIMEOUT = 1
    SLEEVE_SIGNAL_TIMEOUT = 2
    SLEEVE_SIGNAL_E2E = 3
    SLEEVE_IMPLAUSIBLE = 4
    OVERRIDE_RETRIES_EXHAUSTED = 5
    DISENGAGEMENT_TIMEOUT = 6
    PRESSURE_IMPLAUSIBLE = 7
    PRESSURE_SIGNAL_TIMEOUT = 8
    REQUEST_TIMEOUT = 9
    SLEEVE_POSITION_STUCK = 10


class SyncRequest(IntEnum):
    NONE = 0
    ENGAGE = 1
    DISENGAGE = 2
