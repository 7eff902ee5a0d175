"""The parameter protocol: list, get and set.

``PARAM_REQUEST_LIST`` streams every PARAM_VALUE; indices that did not arrive
are asked for one by one with PARAM_REQUEST_READ (by index), in rounds, until
all are in or a round brings nothing new within the timeout. Values travel in
a float field: C-cast (an integer converted to float, as ArduPilot does)
unless the vehicle's AUTOPILOT_VERSION says
MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE (as PX4 does), when an integer's
bytes are stored in the float's bytes.
"""

from __future__ import annotations

import math
import struct
import time
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink2

from gcs_tools.link import Link, LinkError

LIST_RESEND_S = 1.0  # resend PARAM_REQUEST_LIST when nothing at all came for this long
GAP_S = 0.3  # a silence this long ends a stream: ask for the missing indices
READ_RESEND_S = 0.5

#: MAV_PARAM_TYPE -> struct format of the integer types (bytewise encoding)
_INT_FORMATS = {
    mavlink2.MAV_PARAM_TYPE_UINT8: "<B", mavlink2.MAV_PARAM_TYPE_INT8: "<b",
    mavlink2.MAV_PARAM_TYPE_UINT16: "<H", mavlink2.MAV_PARAM_TYPE_INT16: "<h",
    mavlink2.MAV_PARAM_TYPE_UINT32: "<I", mavlink2.MAV_PARAM_TYPE_INT32: "<i",
}
_INT_RANGES = {
    mavlink2.MAV_PARAM_TYPE_UINT8: (0, 2**8 - 1), mavlink2.MAV_PARAM_TYPE_INT8: (-2**7, 2**7 - 1),
    mavlink2.MAV_PARAM_TYPE_UINT16: (0, 2**16 - 1),
    mavlink2.MAV_PARAM_TYPE_INT16: (-2**15, 2**15 - 1),
    mavlink2.MAV_PARAM_TYPE_UINT32: (0, 2**32 - 1),
    mavlink2.MAV_PARAM_TYPE_INT32: (-2**31, 2**31 - 1),
}


@dataclass(frozen=True)
class Param:
    """One parameter as the vehicle reported it (value decoded)."""

    name: str
    value: float | int
    type: int
    index: int
    count: int

    @property
    def type_name(self) -> str:
        entry = mavlink2.enums["MAV_PARAM_TYPE"].get(self.type)
        return entry.name.replace("MAV_PARAM_TYPE_", "").lower() if entry else str(self.type)

    def value_text(self) -> str:
        return str(self.value) if isinstance(self.value, int) else f"{self.value:.9g}"


def is_integer(param_type: int) -> bool:
    return param_type in _INT_FORMATS


def decode_value(raw: float, param_type: int, bytewise: bool) -> float | int:
    """The value a PARAM_VALUE's float carries (an int for the integer types)."""
    if not is_integer(param_type):
        return float(raw)
    if bytewise:
        fmt = _INT_FORMATS[param_type]
        data = struct.pack("<f", raw)[: struct.calcsize(fmt)]
        return struct.unpack(fmt, data)[0]
    return int(round(raw))


def encode_value(value: float, param_type: int, bytewise: bool) -> float:
    """The float to put in PARAM_SET for ``value`` of ``param_type``.

    Raises
    ------
    ValueError
        when an integer type gets a fraction or a value outside its range.
    """
    if not is_integer(param_type):
        return float(value)
    if not float(value).is_integer():
        raise ValueError(f"{value} is not an integer (the parameter's type is integer)")
    lo, hi = _INT_RANGES[param_type]
    iv = int(value)
    if not lo <= iv <= hi:
        raise ValueError(f"{iv} is outside the parameter type's range [{lo}, {hi}]")
    if bytewise:
        fmt = _INT_FORMATS[param_type]
        data = struct.pack(fmt, iv).ljust(4, b"\x00")
        return struct.unpack("<f", data)[0]
    return float(iv)


def _name(m: mavlink2.MAVLink_message) -> str:
    pid = m.param_id
    if isinstance(pid, bytes):
        pid = pid.decode("ascii", "replace")
    return pid.rstrip("\x00")


def bytewise_encoding(link: Link, timeout: float) -> bool:
    """Whether the vehicle encodes integer params bytewise (AUTOPILOT_VERSION capabilities).

    Asks with REQUEST_MESSAGE; a vehicle that does not answer within ``timeout``
    is taken to use C-cast, the protocol's default."""
    deadline = time.monotonic() + timeout
    while (left := deadline - time.monotonic()) > 0:
        link.request_message(mavlink2.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        m = link.wait(lambda _m: True, min(left, 0.5), ("AUTOPILOT_VERSION",))
        if m is not None:
            caps = int(m.capabilities)
            if caps & mavlink2.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE:
                return True
            return False
    return False


def _to_param(m: mavlink2.MAVLink_message, bytewise: bool) -> Param:
    return Param(_name(m), decode_value(m.param_value, m.param_type, bytewise), int(m.param_type),
                 int(m.param_index), int(m.param_count))


def fetch_all(link: Link, timeout: float, bytewise: bool = False,
              progress=None) -> list[Param]:
    """Every parameter, in index order.

    Raises
    ------
    LinkError
        when no PARAM_VALUE came within ``timeout`` or indices are still missing
        after a round that brought nothing within ``timeout``.
    """
    got: dict[int, Param] = {}
    count: int | None = None
    start = time.monotonic()
    last_new = start
    next_list = start
    next_read = 0.0
    while True:
        now = time.monotonic()
        if count is None:
            if now - start > timeout:
                raise LinkError(f"no PARAM_VALUE from vehicle {link.target_system} within "
                                f"{timeout:g} s")
            if now >= next_list:
                link.send(link.mav.param_request_list_encode(link.target_system,
                                                             link.target_component))
                next_list = now + LIST_RESEND_S
        elif len(got) >= count:
            break
        elif now - last_new > timeout:
            missing = sorted(set(range(count)) - set(got))
            raise LinkError(f"parameters incomplete: {len(got)} of {count}, missing indices "
                            f"{missing[:10]}{' ...' if len(missing) > 10 else ''}")
        elif now - last_new > GAP_S and now >= next_read:
            for i in sorted(set(range(count)) - set(got))[:20]:
                link.send(link.mav.param_request_read_encode(link.target_system,
                                                             link.target_component, b"", i))
            next_read = now + READ_RESEND_S
        m = link.wait(lambda _m: True, 0.05, ("PARAM_VALUE",))
        if m is None:
            continue
        p = _to_param(m, bytewise)
        if p.count <= 0:
            continue
        if count is None:
            count = p.count
        if 0 <= p.index < count and p.index not in got:
            got[p.index] = p
            last_new = time.monotonic()
            if progress is not None:
                progress(len(got), count)
    return [got[i] for i in sorted(got)]


def fetch_one(link: Link, name: str, timeout: float, bytewise: bool = False) -> Param:
    """One parameter by name (PARAM_REQUEST_READ, index -1, resent every 0.5 s).

    Raises
    ------
    LinkError
        when the vehicle did not answer within ``timeout`` (an unknown name is
        not answered by the protocol).
    """
    deadline = time.monotonic() + timeout
    while (left := deadline - time.monotonic()) > 0:
        link.send(link.mav.param_request_read_encode(link.target_system, link.target_component,
                                                     name.encode("ascii"), -1))
        m = link.wait(lambda m: _name(m) == name, min(left, READ_RESEND_S), ("PARAM_VALUE",))
        if m is not None:
            return _to_param(m, bytewise)
    raise LinkError(f"parameter {name!r}: no answer from vehicle {link.target_system} within "
                    f"{timeout:g} s (unknown name?)")


def set_value(link: Link, name: str, value: float, timeout: float,
              bytewise: bool = False) -> tuple[Param, Param]:
    """Set a parameter; returns (before, after) as the vehicle reported them.

    The type comes from the vehicle (a read first); PARAM_SET is resent every
    0.5 s until a PARAM_VALUE for the name arrives. ``after.value`` differs from
    ``value`` when the vehicle refused it (it reports the value it kept).

    Raises
    ------
    ValueError
        when ``value`` does not fit the parameter's type.
    LinkError
        when the vehicle did not answer within ``timeout``.
    """
    before = fetch_one(link, name, timeout, bytewise)
    raw = encode_value(value, before.type, bytewise)
    deadline = time.monotonic() + timeout
    while (left := deadline - time.monotonic()) > 0:
        link.send(link.mav.param_set_encode(link.target_system, link.target_component,
                                            name.encode("ascii"), raw, before.type))
        m = link.wait(lambda m: _name(m) == name, min(left, READ_RESEND_S), ("PARAM_VALUE",))
        if m is not None:
            return before, _to_param(m, bytewise)
    raise LinkError(f"parameter {name!r}: no PARAM_VALUE after PARAM_SET within {timeout:g} s")


def same_value(requested: float, reported: float | int, param_type: int) -> bool:
    """Whether the vehicle's reported value is the requested one (float32 rounding)."""
    if is_integer(param_type):
        return float(requested) == float(reported)
    f32 = struct.unpack("<f", struct.pack("<f", float(requested)))[0]
    return f32 == float(reported) or (math.isnan(f32) and math.isnan(float(reported)))
