"""The gearbox's side of the bus contract: sensor values → signal dicts, TCU_SyncCmd signals → command.

No framing here: the ``dbc`` codec packs and unpacks. Message and signal names are the DBC's.
"""

from __future__ import annotations

from dctsim.ground.errors import DbcError
from dctsim.plant.model import Sensors

#: messages the gearbox sends, with the sensor fields behind each signal
SENSOR_MESSAGES = ("GBX_SleevePosition", "GBX_Pressures", "GBX_Speeds")


def sensor_signals(sensors: Sensors, message: str) -> dict:
    if message == "GBX_SleevePosition":
        return {"SleevePosition": sensors.sleeve_position_mm}
    if message == "GBX_Pressures":
        return {"Cylinder1Pressure": sensors.cylinder1_bar, "Cylinder2Pressure": sensors.cylinder2_bar}
    if message == "GBX_Speeds":
        return {
            "TargetGearSpeed": sensors.target_gear_rpm,
            "OutputShaftSpeed": sensors.output_shaft_rpm,
            "InputShaftSpeed": sensors.input_shaft_rpm,
        }
    raise DbcError(f"GBX sends no {message} (it sends {', '.join(SENSOR_MESSAGES)})")


def command_from_signals(signals: dict) -> tuple[bool, bool, bool]:
    """(active, idle, excitation) from decoded TCU_SyncCmd signals."""
    return (bool(signals["ActiveSolenoid"]), bool(signals["IdleSolenoid"]), bool(signals["ExcitationEngage"]))
