"""The TCU's UDS server (ISO 14229-1): a request's bytes in, the response's bytes out (None: no response),
with the sessions, security and negative response codes a production ECU gives. Time is the TCU's own (s), so
the session timeout and the security delay are simulated time in lockstep.

Services: DiagnosticSessionControl (0x10: default, extended; P2 50 ms, P2* 5000 ms), ECUReset (0x11: hard
reset — the TCU restarts, a new operation cycle; conditions not correct while the sleeve moves),
ClearDiagnosticInformation (0x14), ReadDTCInformation (0x19: sub-functions 0x01, 0x02, 0x04, 0x06),
ReadDataByIdentifier (0x22), WriteDataByIdentifier (0x2E: extended session and security), SecurityAccess
(0x27: level 1, seed 0x01 / key 0x02, the key algorithm in :func:`security_key`, locked for 10 s after 3
invalid keys; the seeds differ at every start in real time, a fixed sequence in deterministic runs),
TesterPresent (0x3E), RoutineControl (0x31: start and results, extended session and security),
ControlDTCSetting (0x85: on, off; extended session). A sub-function's bit 7 suppresses the positive response
where ISO 14229 allows it."""

from __future__ import annotations

import math
import secrets
import struct
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

from dctsim.ecu.diag.dtc import AVAILABILITY_MASK, DtcMemory

# negative response codes (ISO 14229-1 Annex A.1)
SERVICE_NOT_SUPPORTED = 0x11
SUB_FUNCTION_NOT_SUPPORTED = 0x12
INCORRECT_LENGTH = 0x13
CONDITIONS_NOT_CORRECT = 0x22
REQUEST_SEQUENCE_ERROR = 0x24
REQUEST_OUT_OF_RANGE = 0x31
SECURITY_ACCESS_DENIED = 0x33
INVALID_KEY = 0x35
GENERAL_PROGRAMMING_FAILURE = 0x72
EXCEEDED_ATTEMPTS = 0x36
TIME_DELAY_NOT_EXPIRED = 0x37
SUB_FUNCTION_NOT_SUPPORTED_IN_SESSION = 0x7E
SERVICE_NOT_SUPPORTED_IN_SESSION = 0x7F

DEFAULT_SESSION, EXTENDED_SESSION = 0x01, 0x03
P2_S, P2_STAR_S = 0.050, 5.0
#: a non-default session falls back to default after this long without a request (S3server), s
S3_S = 5.0
MAX_ATTEMPTS = 3
LOCKOUT_S = 10.0
SEED_LEVEL, KEY_LEVEL = 0x01, 0x02
START_ROUTINE, ROUTINE_RESULTS = 0x01, 0x03
#: ReadDTCInformation's DTC format identifier: ISO 14229-1 DTC format
DTC_FORMAT_14229 = 0x01


#: the seeds' generator state at start when they are a fixed sequence (deterministic runs)
FIXED_SEED_STATE = 0x2545F491


def security_key(seed: int) -> int:
    """SecurityAccess level 1: the key for a 4-byte ``seed`` — rotate left by 7 bits, XOR 0x5A3C96E1, add
    0x1234567 (all modulo 2³²). Documented so that any tester can compute it; not a secret."""
    rotated = ((seed << 7) | (seed >> 25)) & 0xFFFFFFFF
    return ((rotated ^ 0x5A3C96E1) + 0x1234567) & 0xFFFFFFFF


class Negative(Exception):
    """A request answered with a negative response ``code``."""

    def __init__(self, code: int):
        super().__init__(code)
        self.code = code


@dataclass
class UdsServer:
    """The server's state: session, security, the DTC memory and where the data identifiers' values come
    from (``dids``: identifier → a function giving its bytes now)."""

    dtcs: DtcMemory
    dids: Mapping[int, Callable[[], bytes]]
    #: ECUReset: what the ECU does on a hard reset (it raises Negative when it may not reset now); the
    #: server then resets itself and starts a new operation cycle
    on_reset: Callable[[], None] = lambda: None
    #: WriteDataByIdentifier: identifier → a function taking the data record (it raises Negative for a
    #: wrong length, a value out of range, a failed write)
    writers: Mapping[int, Callable[[bytes], None]] = field(default_factory=dict)
    #: RoutineControl: routine identifier → a function of (sub-function, option bytes) giving the status
    #: record (start 0x01, results 0x03; it raises Negative for conditions not correct)
    routines: Mapping[int, Callable[[int, bytes], bytes]] = field(default_factory=dict)
    session: int = DEFAULT_SESSION
    unlocked: bool = False
    seed: int | None = None
    failed_keys: int = 0
    locked_until: float = -1.0
    last_request: float = 0.0
    #: SecurityAccess seeds that differ at every start (a recorded seed/key pair never opens it again); off
    #: (the default): a fixed sequence, so lockstep and batch runs with a tester give the same frames
    random_seeds: bool = False
    counts: dict[int, int] = field(default_factory=dict)  # requests per service
    #: the seeds' generator state (xorshift32: never zero)
    _seed_state: int = FIXED_SEED_STATE

    def __post_init__(self) -> None:
        if self.random_seeds:
            self._seed_state = secrets.randbits(32) or FIXED_SEED_STATE

    def handle(self, request: bytes, now: float) -> bytes | None:
        """The response to ``request`` at TCU time ``now`` (s); None when the positive response is
        suppressed."""
        if not request:
            return None
        sid = request[0]
        self.counts[sid] = self.counts.get(sid, 0) + 1
        self.expire(now)
        self.last_request = now
        handler = SERVICES.get(sid)
        if handler is None:
            return bytes([0x7F, sid, SERVICE_NOT_SUPPORTED])
        try:
            positive = handler(self, request, now)
        except Negative as nrc:
            return bytes([0x7F, sid, nrc.code])
        if positive is None:
            return None
        return bytes([sid + 0x40]) + positive

    def expire(self, now: float) -> None:
        """S3server: a non-default session with no request for S3_S falls back to default (locked)."""
        if self.session != DEFAULT_SESSION and now - self.last_request > S3_S:
            self._enter(DEFAULT_SESSION)

    def _enter(self, session: int) -> None:
        self.session = session
        self.unlocked = False
        self.seed = None
        if session == DEFAULT_SESSION:
            self.dtcs.recording = True  # ControlDTCSetting off does not outlive the session

    # -- services ------------------------------------------------------------------------------------------
    def session_control(self, request: bytes, now: float) -> bytes | None:
        sub, suppress = _sub_function(request, 2)
        if sub not in (DEFAULT_SESSION, EXTENDED_SESSION):
            raise Negative(SUB_FUNCTION_NOT_SUPPORTED)
        self._enter(sub)
        timing = struct.pack(">HH", round(P2_S * 1e3), round(P2_STAR_S * 1e2))
        return None if suppress else bytes([sub]) + timing

    def ecu_reset(self, request: bytes, now: float) -> bytes | None:
        sub, suppress = _sub_function(request, 2)
        if sub != 0x01:  # hardReset only
            raise Negative(SUB_FUNCTION_NOT_SUPPORTED)
        self.on_reset()  # first: it may refuse (conditions not correct)
        self._enter(DEFAULT_SESSION)
        self.dtcs.new_operation_cycle()
        return None if suppress else bytes([sub])

    def tester_present(self, request: bytes, now: float) -> bytes | None:
        sub, suppress = _sub_function(request, 2)
        if sub != 0x00:
            raise Negative(SUB_FUNCTION_NOT_SUPPORTED)
        return None if suppress else bytes([sub])

    def security_access(self, request: bytes, now: float) -> bytes | None:
        if len(request) < 2:
            raise Negative(INCORRECT_LENGTH)
        sub = request[1] & 0x7F
        if sub not in (SEED_LEVEL, KEY_LEVEL):
            raise Negative(SUB_FUNCTION_NOT_SUPPORTED)
        if self.session == DEFAULT_SESSION:
            raise Negative(SUB_FUNCTION_NOT_SUPPORTED_IN_SESSION)
        if sub == SEED_LEVEL:
            if len(request) != 2:
                raise Negative(INCORRECT_LENGTH)
            if now < self.locked_until:
                raise Negative(TIME_DELAY_NOT_EXPIRED)
            if self.unlocked:
                return bytes([sub, 0, 0, 0, 0])  # unlocked already: a zero seed
            self.seed = self._next_seed()
            return bytes([sub]) + self.seed.to_bytes(4, "big")
        if len(request) != 6:
            raise Negative(INCORRECT_LENGTH)
        if self.seed is None:
            raise Negative(REQUEST_SEQUENCE_ERROR)
        seed, self.seed = self.seed, None  # a key answers one seed, once
        if int.from_bytes(request[2:6], "big") != security_key(seed):
            self.failed_keys += 1
            if self.failed_keys >= MAX_ATTEMPTS:
                self.failed_keys = 0
                self.locked_until = now + LOCKOUT_S
                raise Negative(EXCEEDED_ATTEMPTS)
            raise Negative(INVALID_KEY)
        self.failed_keys = 0
        self.unlocked = True
        return bytes([sub])

    def _next_seed(self) -> int:
        x = self._seed_state  # xorshift32: non-zero from a non-zero state
        x ^= (x << 13) & 0xFFFFFFFF
        x ^= x >> 17
        x ^= (x << 5) & 0xFFFFFFFF
        self._seed_state = x
        return x

    def read_data(self, request: bytes, now: float) -> bytes | None:
        if len(request) < 3 or (len(request) - 1) % 2:
            raise Negative(INCORRECT_LENGTH)
        out = bytearray()
        for i in range(1, len(request), 2):
            did = int.from_bytes(request[i : i + 2], "big")
            source = self.dids.get(did)
            if source is not None:
                out += request[i : i + 2] + source()
        if not out:
            raise Negative(REQUEST_OUT_OF_RANGE)
        return bytes(out)

    def write_data(self, request: bytes, now: float) -> bytes | None:
        if len(request) < 4:
            raise Negative(INCORRECT_LENGTH)
        did = request[1:3]
        write = self.writers.get(int.from_bytes(did, "big"))
        if write is None or self.session == DEFAULT_SESSION:  # ISO 14229-1: not in this session → 0x31
            raise Negative(REQUEST_OUT_OF_RANGE)
        if not self.unlocked:
            raise Negative(SECURITY_ACCESS_DENIED)
        write(request[3:])
        return did

    def clear_dtcs(self, request: bytes, now: float) -> bytes | None:
        if len(request) != 4:
            raise Negative(INCORRECT_LENGTH)
        if not self.dtcs.clear(int.from_bytes(request[1:4], "big")):
            raise Negative(REQUEST_OUT_OF_RANGE)
        return b""

    def read_dtcs(self, request: bytes, now: float) -> bytes | None:
        if len(request) < 2:
            raise Negative(INCORRECT_LENGTH)
        sub = request[1] & 0x7F
        if sub in (0x01, 0x02):
            if len(request) != 3:
                raise Negative(INCORRECT_LENGTH)
            found = self.dtcs.matching(request[2] & AVAILABILITY_MASK)
            if sub == 0x01:
                return struct.pack(">BBBH", sub, AVAILABILITY_MASK, DTC_FORMAT_14229, len(found))
            listed = b"".join(n.to_bytes(3, "big") + bytes([status]) for n, status in found)
            return bytes([sub, AVAILABILITY_MASK]) + listed
        if sub in (0x04, 0x06):
            if len(request) != 6:
                raise Negative(INCORRECT_LENGTH)
            number, record_no = int.from_bytes(request[2:5], "big"), request[5]
            record = self.dtcs.records.get(number)
            if record is None:
                raise Negative(REQUEST_OUT_OF_RANGE)
            head = bytes([sub]) + number.to_bytes(3, "big") + bytes([record.status & AVAILABILITY_MASK])
            if sub == 0x04:
                return head + _snapshots(record, record_no)
            return head + _extended(record, record_no)
        raise Negative(SUB_FUNCTION_NOT_SUPPORTED)

    def routine_control(self, request: bytes, now: float) -> bytes | None:
        if len(request) < 4:
            raise Negative(INCORRECT_LENGTH)
        sub, routine = request[1] & 0x7F, int.from_bytes(request[2:4], "big")
        if self.session == DEFAULT_SESSION:
            raise Negative(SERVICE_NOT_SUPPORTED_IN_SESSION)
        run = self.routines.get(routine)
        if run is None:
            raise Negative(REQUEST_OUT_OF_RANGE)
        if not self.unlocked:
            raise Negative(SECURITY_ACCESS_DENIED)
        if sub not in (START_ROUTINE, ROUTINE_RESULTS):
            raise Negative(SUB_FUNCTION_NOT_SUPPORTED)
        return request[1:4] + run(sub, request[4:])  # raises Negative (conditions not correct …)

    def control_dtc_setting(self, request: bytes, now: float) -> bytes | None:
        sub, suppress = _sub_function(request, 2)
        if sub not in (0x01, 0x02):
            raise Negative(SUB_FUNCTION_NOT_SUPPORTED)
        if self.session == DEFAULT_SESSION:
            raise Negative(SERVICE_NOT_SUPPORTED_IN_SESSION)
        self.dtcs.recording = sub == 0x01
        return None if suppress else bytes([sub])


def _sub_function(request: bytes, length: int) -> tuple[int, bool]:
    """(sub-function, suppress the positive response) of a request that must be ``length`` bytes long."""
    if len(request) != length:
        raise Negative(INCORRECT_LENGTH)
    return request[1] & 0x7F, bool(request[1] & 0x80)


#: the snapshot record's data identifiers, their encodings and scales (in this order); readable live too
SNAPSHOT_DIDS = (
    (0x0100, "time_s", ">I", 1e3),  # TCU time, ms
    (0x0101, "sleeve_mm", ">h", 1e3),  # sleeve position, µm
    (0x0102, "cylinder1_bar", ">h", 1e2),  # pressures, 0.01 bar
    (0x0103, "cylinder2_bar", ">h", 1e2),
    (0x0104, "output_rpm", ">H", 4.0),  # speeds, 0.25 rpm
    (0x0105, "target_gear_rpm", ">H", 4.0),
    (0x0106, "state", ">B", 1.0),  # TCU_SyncStatus.SyncState's value
)


#: the range of each struct format a DID uses (values saturate to it)
_LIMITS = {"I": (0, 2**32 - 1), "h": (-(2**15), 2**15 - 1), "H": (0, 2**16 - 1), "B": (0, 255)}


def encode_value(fmt: str, scale: float, value: float) -> bytes:
    """A DID's value: ``value × scale`` rounded, saturated to the format's range, packed with ``fmt``."""
    lo, hi = _LIMITS[fmt[-1]]
    scaled = value * scale
    if math.isnan(scaled):  # no reading: sent as 0
        scaled = 0.0
    return struct.pack(fmt, round(min(hi, max(lo, scaled))))  # saturated first: ±inf too


def encode_snapshot(values: Mapping[str, float]) -> bytes:
    """A snapshot record's DIDs and values, each its 2-byte identifier then its value."""
    out = bytearray([len(SNAPSHOT_DIDS)])
    for did, key, fmt, scale in SNAPSHOT_DIDS:
        out += did.to_bytes(2, "big") + encode_value(fmt, scale, values.get(key, 0.0))
    return bytes(out)


def _snapshots(record, record_no: int) -> bytes:
    wanted = (1, 2) if record_no == 0xFF else (record_no,)
    if any(n not in (1, 2) for n in wanted):
        raise Negative(REQUEST_OUT_OF_RANGE)
    out = bytearray()
    for n in wanted:
        snapshot = record.first if n == 1 else record.latest
        if snapshot is not None:
            out += bytes([n]) + encode_snapshot(snapshot)
    return bytes(out)


def _extended(record, record_no: int) -> bytes:
    wanted = (1, 2) if record_no == 0xFF else (record_no,)
    if any(n not in (1, 2) for n in wanted):
        raise Negative(REQUEST_OUT_OF_RANGE)
    return b"".join(bytes([n, record.occurrences if n == 1 else min(255, record.aging)]) for n in wanted)


SERVICES: dict[int, Callable[[UdsServer, bytes, float], bytes | None]] = {
    0x10: UdsServer.session_control,
    0x11: UdsServer.ecu_reset,
    0x14: UdsServer.clear_dtcs,
    0x19: UdsServer.read_dtcs,
    0x22: UdsServer.read_data,
    0x27: UdsServer.security_access,
    0x2E: UdsServer.write_data,
    0x31: UdsServer.routine_control,
    0x3E: UdsServer.tester_present,
    0x85: UdsServer.control_dtc_setting,
}
