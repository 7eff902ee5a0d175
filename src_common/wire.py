"""SITL wire protocol between ``python -m sim serve`` and the flight software.

One definition, used by both sides (``sim/serve.py`` and
``flightsw/hal/sitl.py``). The layout is documented in ``docs/wire.md``; any
change to a layout below bumps :data:`VERSION`.

Every datagram is a fixed 24-byte little-endian header followed by a body
whose size is fixed by the message type::

    magic   4s   b"SRCW"
    version u8   VERSION
    type    u8   MsgType
    flags   u16  reserved, 0
    session u32  simulator session id (changes on every reset)
    seq     u32  sequence number (ACTUATORS: client's; STATE: echo of it)
    t       f64  simulation time, s

All floats on the wire are float64: actuator commands and the navigation
vector cross the link bit-exactly, so a SITL run and an in-process run of the
same scenario give identical numbers.

Encoding into and decoding from preallocated buffers (``pack_into`` /
``unpack_from``) keeps the per-tick path free of allocation besides the
socket call itself.
"""

from __future__ import annotations

import enum
import struct
from dataclasses import dataclass

import numpy as np

from src_common.state import N_ACT, N_NAV

MAGIC = b"SRCW"
VERSION = 1

HEADER = struct.Struct("<4sBBHIId")
HEADER_SIZE = HEADER.size  # 24


class MsgType(enum.IntEnum):
    """Message types; the value is the ``type`` byte of the header."""

    HELLO = 1  # client -> server: open (or re-open) a session
    WELCOME = 2  # server -> client: session parameters (after HELLO or RESET)
    RESET = 3  # client -> server: reset the simulation, new session id
    ACTUATORS = 4  # client -> server: u5; in lockstep, step once
    STATE = 5  # server -> client: navigation vector after a step
    BYE = 6  # either way: leaving; body says why


class Mode(enum.IntEnum):
    LOCKSTEP = 0
    REALTIME = 1


class ByeReason(enum.IntEnum):
    NORMAL = 0
    VERSION_MISMATCH = 1
    BAD_MESSAGE = 2
    SIM_FAULT = 3  # the simulator raised while stepping; send RESET to go on
    SHUTDOWN = 4  # server process exiting


# Bodies. HELLO: the vector sizes the client was built with, so a mismatch is
# caught at connect rather than as garbage numbers.
HELLO_BODY = struct.Struct("<HHI")  # n_act, n_nav, reserved
WELCOME_BODY = struct.Struct("<HHBBHdd")  # n_act, n_nav, mode, 0, 0, dt_s, speed
RESET_BODY = struct.Struct("<II")  # seed, flags (bit 0: seed given)
ACTUATORS_BODY = struct.Struct(f"<{N_ACT}d")
STATE_BODY = struct.Struct(f"<{N_NAV}d")
BYE_BODY = struct.Struct("<HH")  # reason, reserved

BODY = {
    MsgType.HELLO: HELLO_BODY,
    MsgType.WELCOME: WELCOME_BODY,
    MsgType.RESET: RESET_BODY,
    MsgType.ACTUATORS: ACTUATORS_BODY,
    MsgType.STATE: STATE_BODY,
    MsgType.BYE: BYE_BODY,
}
SIZE = {k: HEADER_SIZE + v.size for k, v in BODY.items()}
MAX_SIZE = max(SIZE.values())

RESET_SEED_GIVEN = 1


class WireError(ValueError):
    """A datagram that is not a valid message of this protocol version."""

    def __init__(self, problem: str, reason: ByeReason = ByeReason.BAD_MESSAGE):
        self.reason = reason
        super().__init__(problem)


@dataclass
class Header:
    """Decoded header (mutable so a receiver can reuse one instance)."""

    type: int = 0
    session: int = 0
    seq: int = 0
    t: float = 0.0


def pack_header(buf: bytearray | memoryview, mtype: int, session: int, seq: int,
                t: float) -> None:
    HEADER.pack_into(buf, 0, MAGIC, VERSION, int(mtype), 0, session & 0xFFFFFFFF,
                     seq & 0xFFFFFFFF, t)


def unpack_header(data: bytes | memoryview, nbytes: int, out: Header) -> Header:
    """Validate and decode the header of a received datagram into ``out``.

    Raises
    ------
    WireError
        Wrong magic, version, unknown type, or a size that does not match the
        type (a truncated or padded datagram is rejected, never half-read).
    """
    if nbytes < HEADER_SIZE:
        raise WireError(f"datagram of {nbytes} bytes is shorter than the header")
    magic, version, mtype, _flags, session, seq, t = HEADER.unpack_from(data, 0)
    if magic != MAGIC:
        raise WireError(f"bad magic {magic!r}")
    if version != VERSION:
        raise WireError(f"protocol version {version}, expected {VERSION}",
                        ByeReason.VERSION_MISMATCH)
    if mtype not in SIZE_BY_INT:
        raise WireError(f"unknown message type {mtype}")
    if nbytes != SIZE_BY_INT[mtype]:
        raise WireError(f"type {mtype} must be {SIZE_BY_INT[mtype]} bytes, got {nbytes}")
    out.type = mtype
    out.session = session
    out.seq = seq
    out.t = t
    return out


SIZE_BY_INT = {int(k): v for k, v in SIZE.items()}


# ----------------------------------------------------------------- convenience encoders
# The per-message helpers below allocate; they are for the non-periodic
# messages (HELLO, WELCOME, RESET, BYE) and for tests. The periodic
# ACTUATORS/STATE paths use the *_into functions with a reused buffer.


def encode(mtype: MsgType, session: int, seq: int, t: float, *body: float | int) -> bytes:
    buf = bytearray(SIZE[mtype])
    pack_header(buf, mtype, session, seq, t)
    BODY[mtype].pack_into(buf, HEADER_SIZE, *body)
    return bytes(buf)


def encode_hello() -> bytes:
    return encode(MsgType.HELLO, 0, 0, 0.0, N_ACT, N_NAV, 0)


def encode_welcome(session: int, t: float, mode: Mode, dt: float, speed: float) -> bytes:
    return encode(MsgType.WELCOME, session, 0, t, N_ACT, N_NAV, int(mode), 0, 0, dt, speed)


def encode_reset(session: int, seed: int | None = None) -> bytes:
    flags = RESET_SEED_GIVEN if seed is not None else 0
    return encode(MsgType.RESET, session, 0, 0.0, (seed or 0) & 0xFFFFFFFF, flags)


def encode_bye(session: int, reason: ByeReason = ByeReason.NORMAL, t: float = 0.0) -> bytes:
    return encode(MsgType.BYE, session, 0, t, int(reason), 0)


class VectorPacket:
    """A preallocated ACTUATORS or STATE datagram with a numpy view on its body.

    ``pkt.vec[:] = u5; pkt.stamp(session, seq, t); sock.sendto(pkt.buf, addr)``
    encodes without building a tuple or a new bytes object.
    """

    def __init__(self, mtype: MsgType):
        if mtype not in (MsgType.ACTUATORS, MsgType.STATE):
            raise ValueError("VectorPacket is for ACTUATORS and STATE")
        self.type = mtype
        self.buf = bytearray(SIZE[mtype])
        n = N_ACT if mtype == MsgType.ACTUATORS else N_NAV
        self.vec = np.frombuffer(self.buf, dtype="<f8", count=n, offset=HEADER_SIZE)

    def stamp(self, session: int, seq: int, t: float) -> None:
        pack_header(self.buf, self.type, session, seq, t)


def unpack_vector_into(data: bytes | memoryview, out: np.ndarray) -> None:
    """Copy a float64 body (ACTUATORS or STATE) into ``out`` without a tuple."""
    out[:] = np.frombuffer(data, dtype="<f8", count=out.shape[0], offset=HEADER_SIZE)


def decode_body(data: bytes | memoryview, mtype: int) -> tuple:
    """Unpack the body of a validated datagram as a tuple (non-periodic use)."""
    return BODY[MsgType(mtype)].unpack_from(data, HEADER_SIZE)


@dataclass(frozen=True)
class Welcome:
    session: int
    t: float
    mode: Mode
    dt: float
    speed: float
    n_act: int
    n_nav: int


def decode_welcome(data: bytes | memoryview, hdr: Header) -> Welcome:
    n_act, n_nav, mode, _a, _b, dt, speed = WELCOME_BODY.unpack_from(data, HEADER_SIZE)
    return Welcome(hdr.session, hdr.t, Mode(mode), dt, speed, n_act, n_nav)
