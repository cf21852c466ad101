"""An ECU written from the DBC alone: plain python-can + cantools + autosar-e2e, no import of dctsim.

It is the lockstep time master and a simple TCU at once: each 1 ms it sends SIM_Tick (phase 0), waits for
GBX_TickAck, reads the sleeve position (checking the E2E profile 1 CRC), and energises the active solenoid
until the sleeve reaches the engaged position. Returns the positions it saw.
"""

from __future__ import annotations

import time

import can
import cantools
from e2e import p01

ENGAGED_MM = 8.6


def drive(bus: can.BusABC, dbc_path: str, max_ticks: int = 400, timeout_s: float = 30.0) -> list[float]:
    db = cantools.database.load_file(dbc_path)
    tick = db.get_message_by_name("SIM_Tick")
    control = db.get_message_by_name("SIM_Control")
    ack = db.get_message_by_name("GBX_TickAck")
    sleeve = db.get_message_by_name("GBX_SleevePosition")
    cmd = db.get_message_by_name("TCU_SyncCmd")
    sleeve_id = int(sleeve.dbc.attributes["E2E_DataID"].value)
    cmd_id = int(cmd.dbc.attributes["E2E_DataID"].value)

    def wait_for(pred, what):
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            msg = bus.recv(0.1)
            if msg is not None and pred(msg):
                return msg
        raise TimeoutError(f"no {what} within {timeout_s} s")

    def is_ready(m):
        return m.arbitration_id == ack.frame_id and ack.decode(m.data)["Ready"] == 1

    wait_for(is_ready, "GBX Ready")
    positions = []
    engaged_ticks = 0
    for k in range(max_ticks):
        bus.send(
            can.Message(
                arbitration_id=tick.frame_id,
                is_extended_id=False,
                data=tick.encode({"SimTime": k * 1000, "TickCounter": k, "Phase": 0}),
            )
        )
        position = None
        while True:
            msg = wait_for(lambda m: True, f"GBX frames of tick {k}")
            if msg.arbitration_id == sleeve.frame_id and p01.e2e_p01_check(bytearray(msg.data), sleeve_id):
                position = sleeve.decode(msg.data)["SleevePosition"]
            if (
                msg.arbitration_id == ack.frame_id
                and ack.decode(msg.data)["TickCounter"] == k
                and ack.decode(msg.data)["Ready"] == 0
            ):
                break
        positions.append(position)
        engaged_ticks = engaged_ticks + 1 if position is not None and position >= ENGAGED_MM else 0
        active = int(engaged_ticks == 0)
        data = bytearray(
            cmd.encode(
                {
                    "CRC": 0,
                    "AliveCounter": k % 15,
                    "ActiveSolenoid": active,
                    "IdleSolenoid": 0,
                    "ExcitationEngage": 0,
                }
            )
        )
        p01.e2e_p01_protect(data, cmd_id, increment_counter=False)
        bus.send(can.Message(arbitration_id=cmd.frame_id, is_extended_id=False, data=bytes(data)))
        if engaged_ticks >= 10:
            break
    bus.send(
        can.Message(
            arbitration_id=control.frame_id, is_extended_id=False, data=control.encode({"Command": 2})
        )
    )
    return positions
