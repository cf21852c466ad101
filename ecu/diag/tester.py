"""What a tester needs to decode the data identifiers of either TCU — the single synchroniser's and the whole
gearbox's — in one table: their layouts (struct formats), the identification strings read whole (each TCU
has its own part number and software version, of its own length)."""

from __future__ import annotations

from typing import Any

from dctsim.ecu.diag import channel, gearbox

#: the identification data identifiers both TCUs serve, as ASCII of the TCU's own length
IDENTIFICATION = (0xF187, 0xF189)


def tester_data_identifiers() -> dict[int, Any]:
    """udsoncan's ``data_identifiers``: every DID of both TCUs (they share none but the identification)."""
    import udsoncan

    class WholeAscii(udsoncan.DidCodec):
        """An identification string: the rest of the response, as text."""

        def encode(self, value: Any) -> bytes:
            return str(value).encode()

        def decode(self, payload: bytes) -> str:
            return payload.decode(errors="replace")

        def __len__(self) -> int:
            raise udsoncan.DidCodec.ReadAllRemainingData

    table: dict[int, Any] = {**gearbox.DID_FORMATS, **channel.DID_FORMATS}
    table.update({did: WholeAscii() for did in IDENTIFICATION})
    return table
