"""The TCU's diagnostics: the fault memory (DTCs with their ISO 14229 status, snapshots, NVM) and the UDS
server that reads and clears it."""

from dctsim.ecu.diag.dtc import DTCS, DtcDefinition, DtcMemory
from dctsim.ecu.diag.uds import UdsServer, security_key

__all__ = ["DTCS", "DtcDefinition", "DtcMemory", "UdsServer", "security_key"]
