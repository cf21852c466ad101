"""The bus contract of dctsim: the DBC file, the only code that packs or unpacks frames (codec, E2E), and
the lockstep protocol's constants and node contract."""

from dctsim.dbc.busload import bus_load, frame_bits
from dctsim.dbc.codec import DEFAULT_DBC, Codec, Decoded
from dctsim.ground.errors import DbcError, FrameRejected

__all__ = ["DEFAULT_DBC", "Codec", "DbcError", "Decoded", "FrameRejected", "bus_load", "frame_bits"]
