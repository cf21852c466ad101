"""A user's TCU written from the DBC alone: plain python-can (python-can-remote's own ``remote`` client),
cantools and autosar-e2e, no import of dctsim. What ``dctsim.Rig(ecu=[sys.executable, __file__, "{bus}"])``
runs as "a user's ECU".

    python dbc_only_tcu.py ws://127.0.0.1:PORT/ [--dbc FILE] [--realtime] [--timeout-ms N]

An open-loop synchroniser controller: on an Engage request it energises the active solenoid until the sleeve
has been at the engaged position for three frames, on Disengage the idle solenoid until the sleeve is back in
neutral. The sleeve position is checked (E2E profile 1 CRC, five missed 1 ms frames = timeout); either fault
is SafeState with both solenoids off. Lockstep (the default): it announces itself with ``TCU_TickAck``
Ready and runs on every ``SIM_Tick`` of phase 1 (Control); ``--realtime``: its own 1 ms clock.
"""

from __future__ import annotations

import argparse
import signal
import sys
import time
from pathlib import Path

import can
import cantools
from e2e import p01

ENGAGED_MM = 8.6
NEUTRAL_MM = 0.3
TIMEOUT_TICKS = 5
STATUS_EVERY = 10
STATE = {"Idle": 0, "Engaging": 1, "Engaged": 4, "Disengaging": 5, "SafeState": 7}
FAULT = {"None": 0, "SleeveSignalTimeout": 2, "SleeveSignalE2E": 3}
INPUT = {"Ok": 0, "Init": 1, "E2eError": 2, "Timeout": 3}


class Tcu:
    def __init__(self, db, timeout_ticks: int = TIMEOUT_TICKS):
        self.db = db
        self.timeout_ticks = timeout_ticks
        self.cmd = db.get_message_by_name("TCU_SyncCmd")
        self.status = db.get_message_by_name("TCU_SyncStatus")
        self.sleeve = db.get_message_by_name("GBX_SleevePosition")
        self.request = db.get_message_by_name("VEH_ShiftRequest")
        self.ids = {
            m: int(db.get_message_by_name(m).dbc.attributes["E2E_DataID"].value)
            for m in ("TCU_SyncCmd", "GBX_SleevePosition")
        }
        self.state, self.fault, self.served, self.occurrences = "Idle", "None", 0, 0
        self.position, self.input = None, "Init"
        self.last_request = 0
        self.since_sleeve = 0
        self.at_target = 0
        self.requested_at = 0.0
        self.engagement_ms = 0.0
        self.ticks = 0
        self.last_state = None

    def on_frame(self, msg: can.Message) -> None:
        if msg.arbitration_id == self.sleeve.frame_id and len(msg.data) >= self.sleeve.length:
            if not p01.e2e_p01_check(
                bytearray(msg.data[: self.sleeve.length]), self.ids["GBX_SleevePosition"]
            ):
                self.input = "E2eError"
                return
            self.position = self.sleeve.decode(msg.data)["SleevePosition"]
            self.since_sleeve, self.input = 0, "Ok"
        elif msg.arbitration_id == self.request.frame_id and len(msg.data) >= self.request.length:
            self.last_request = self.request.decode(msg.data, decode_choices=False)["SyncRequest"]

    def _fail(self, fault: str) -> None:
        if self.state != "SafeState":
            self.state, self.fault = "SafeState", fault
            self.occurrences += 1

    def step(self, t: float) -> list[can.Message]:
        self.ticks += 1
        self.since_sleeve += 1
        if self.input == "E2eError":
            self._fail("SleeveSignalE2E")
        elif self.since_sleeve > self.timeout_ticks and self.position is not None:
            self.input = "Timeout"
            self._fail("SleeveSignalTimeout")
        if self.state != "SafeState" and self.last_request != self.served and self.last_request:
            self.served = self.last_request
            self.state = "Engaging" if self.served == 1 else "Disengaging"
            self.requested_at, self.engagement_ms, self.at_target = t, 0.0, 0
        x = self.position if self.position is not None else 0.0
        if self.state == "Engaging":
            self.at_target = self.at_target + 1 if x >= ENGAGED_MM else 0
            if self.at_target >= 3:
                self.state, self.engagement_ms = "Engaged", (t - self.requested_at) * 1e3
        elif self.state == "Disengaging" and abs(x) <= NEUTRAL_MM:
            self.state = "Idle"
        active, idle = int(self.state == "Engaging"), int(self.state == "Disengaging")
        data = bytearray(
            self.cmd.encode(
                {
                    "CRC": 0,
                    "AliveCounter": (self.ticks - 1) % 15,
                    "ActiveSolenoid": active,
                    "IdleSolenoid": idle,
                    "ExcitationEngage": 0,
                }
            )
        )
        p01.e2e_p01_protect(data, self.ids["TCU_SyncCmd"], increment_counter=False)
        out = [can.Message(arbitration_id=self.cmd.frame_id, data=bytes(data), is_extended_id=False)]
        if (self.ticks - 1) % STATUS_EVERY == 0 or self.state != self.last_state:
            self.last_state = self.state
            status = {
                "SyncState": STATE[self.state],
                "OverrideCount": 0,
                "EngagementTime": min(self.engagement_ms, 655.35),
                "FaultCode": FAULT[self.fault],
                "Strategy": 0,
                "SleeveInputStatus": INPUT[self.input],
                "PressureInputStatus": 0,
                "RetryCount": 0,
                "ServedRequest": self.served,
                "FaultOccurrences": min(self.occurrences, 255),
            }
            out.append(
                can.Message(
                    arbitration_id=self.status.frame_id, data=self.status.encode(status), is_extended_id=False
                )
            )
        return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("bus")
    ap.add_argument("--dbc", default=str(Path(__file__).resolve().parents[2] / "dbc" / "dctsim.dbc"))
    ap.add_argument("--realtime", action="store_true")
    ap.add_argument("--timeout-ms", type=int, default=TIMEOUT_TICKS, help="sleeve signal timeout (default 5)")
    args = ap.parse_args(argv)
    db = cantools.database.load_file(args.dbc)
    tick, control, ack = (db.get_message_by_name(n) for n in ("SIM_Tick", "SIM_Control", "TCU_TickAck"))
    tcu = Tcu(db, args.timeout_ms)
    bus = can.Bus(args.bus, interface="remote")
    stop = []
    signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
    try:
        if args.realtime:
            t0 = time.perf_counter()
            k = 0
            while not stop:
                deadline = t0 + k * 1e-3
                while (remaining := deadline - time.perf_counter()) > 0:
                    msg = bus.recv(remaining)
                    if msg is None:
                        break
                    if (
                        msg.arbitration_id == control.frame_id
                        and control.decode(msg.data, decode_choices=False)["Command"] == 2
                    ):
                        return 0
                    tcu.on_frame(msg)
                for out in tcu.step(k * 1e-3):
                    bus.send(out)
                k += 1
            return 0
        announce = 0.0
        started = False
        while not stop:
            if not started and time.monotonic() >= announce:
                bus.send(
                    can.Message(
                        arbitration_id=ack.frame_id,
                        is_extended_id=False,
                        data=ack.encode({"TickCounter": 0, "Ready": 1, "Done": 0}),
                    )
                )
                announce = time.monotonic() + 0.2
            msg = bus.recv(0.05)
            if msg is None:
                continue
            if (
                msg.arbitration_id == control.frame_id
                and control.decode(msg.data, decode_choices=False)["Command"] == 2
            ):
                return 0
            if msg.arbitration_id == tick.frame_id:
                started = True
                signals = tick.decode(msg.data, decode_choices=False)
                if signals["Phase"] != 1:
                    continue
                for out in tcu.step(signals["SimTime"] * 1e-6):
                    bus.send(out)
                bus.send(
                    can.Message(
                        arbitration_id=ack.frame_id,
                        is_extended_id=False,
                        data=ack.encode({"TickCounter": signals["TickCounter"], "Ready": 0, "Done": 0}),
                    )
                )
            else:
                tcu.on_frame(msg)
        return 0
    finally:
        bus.shutdown()


if __name__ == "__main__":
    sys.exit(main())
