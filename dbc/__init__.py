"""The bus contract of dctsim: the DBC file and the only code that packs or unpacks frames."""

from dbc.codec import DEFAULT_DBC, Codec, Decoded, DbcError, bus_load, frame_bits

__all__ = ["DEFAULT_DBC", "Codec", "Decoded", "DbcError", "bus_load", "frame_bits"]
