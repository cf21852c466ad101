"""The whole gearbox's TCU's diagnostics: its fault memory (:data:`~ecu.diag.dtc.GEARBOX_DTCS`) fed with the
pre-selection layer's faults and each rail's position signal every tick, the UDS server of the single
TCU (sessions, security, DTC services, data identifiers) over the same ISO-TP transport.

Test results: a pre-selection fault fails its DTC when the layer reports it (and passes when the layer
goes on without it for a tick); a rail's position DTC fails while that rail's signal is lost or
implausible and passes while it is good. Snapshot records: the time, the four rails' travel and the
pre-selection target.
"""

from __future__ import annotations

import struct
from collections.abc import Callable, Mapping
from pathlib import Path

from dctsim.dbc import Decoded
from dctsim.dbc.layout import CODE_OF_GEAR, POSITION_SIGNAL
from dctsim.ecu.diag.dtc import GEARBOX_DTCS, DtcMemory
from dctsim.ecu.diag.transport import IsoTpServer
from dctsim.ecu.diag.uds import UdsServer, encode_value
from dctsim.ecu.states import FaultCode

PART_NUMBER = b"DCTSIM-TCU-7DCT"
SOFTWARE_VERSION = b"dctsim-tcu-7dct 1.0"
#: live data identifiers: each rail's travel (µm, int16), the target and the engaged gears (codes)
RAIL_DIDS = {0x0110: "1/3", 0x0111: "5/7", 0x0112: "2/4", 0x0113: "6/R"}
DID_FORMATS = {
    0xF187: f"{len(PART_NUMBER)}s",
    0xF189: f"{len(SOFTWARE_VERSION)}s",
    **dict.fromkeys(RAIL_DIDS, ">h"),
    0x0114: ">B",
}


class GearboxDiag:
    """Fault memory, UDS and ISO-TP for one :class:`~ecu.gearbox_tcu.GearboxTcuNode`."""

    def __init__(self, node, nvm: Path | None = None, random_seeds: bool = False):
        self.node = node
        self.memory = DtcMemory(nvm, definitions=GEARBOX_DTCS)
        if nvm is not None and nvm.exists() and self.memory.problem is None:
            self.memory.new_operation_cycle()
        self.uds = UdsServer(self.memory, self._dids(), random_seeds=random_seeds)
        self.transport = IsoTpServer(self.uds.handle)
        self._positions: Mapping[str, float | None] = {}
        self._last: dict[str, bool] = {}
        self._seen_faults = 0
        self._faults_before: Mapping[str, FaultCode | None] | None = None  # the last tick's input faults

    def _dids(self) -> dict[int, Callable[[], bytes]]:
        def travel(rail: str) -> Callable[[], bytes]:
            return lambda: encode_value(">h", 1e3, self._positions.get(rail) or 0.0)

        return {
            0xF187: lambda: PART_NUMBER,
            0xF189: lambda: SOFTWARE_VERSION,
            **{did: travel(rail) for did, rail in RAIL_DIDS.items()},
            0x0114: lambda: struct.pack(">B", CODE_OF_GEAR.get(self.node.manager.target or "", 0)),
        }

    def receive(self, frame: Decoded) -> None:
        self.transport.receive(frame)

    def _snapshot(self, t: float) -> dict[str, float]:
        # the snapshot's layout is the single TCU's (time, sleeve …): time and the 2/4 rail, whose
        # sleeve is the paper's; the other rails' travel is live in 0x0110 … 0x0113
        return {"time_s": t, "sleeve_mm": float(self._positions.get("2/4") or 0.0)}

    def _report(self, name: str, failed: bool, t: float) -> None:
        if self._last.get(name) is failed:
            return
        self._last[name] = failed
        self.memory.report(name, failed, self._snapshot(t) if failed else None)

    def step(
        self, t: float, positions: Mapping[str, float | None], faults: Mapping[str, FaultCode | None]
    ) -> list[tuple[str, bytes]]:
        """The tick's test results, then the requests complete at ``t``; the frames to send."""
        self.uds.expire(t)  # S3 runs on the TCU's clock: a session (and DTC setting off) ends on its own
        self._positions = positions
        if faults != self._faults_before:  # (the same input faults as last tick: nothing to report)
            self._faults_before = faults
            for rail, name in POSITION_SIGNAL.items():  # each rail's DTC is named as its position signal
                self._report(name, faults.get(rail) is not None, t)
        if self.node.manager.faults.total == self._seen_faults:
            return self.transport.step(t)
        new = self.node.manager.faults.since(self._seen_faults)
        self._seen_faults = self.node.manager.faults.total
        reported = {name for _, name, _ in new}
        for fault in reported:
            self._last.pop(_dtc_name(fault), None)
            self._report(_dtc_name(fault), True, t)
        return self.transport.step(t)


def _dtc_name(fault: str) -> str:
    """PRESELECT_ON_DRIVEN_SHAFT → PreselectOnDrivenShaft (the DTC table's names)."""
    return "".join(word.capitalize() for word in fault.split("_"))
