"""Telemetry logs in the tlog format (MAVProxy, QGroundControl, MAVExplorer).

Each message is written as an 8-byte big-endian timestamp (microseconds since
1970, wall clock) followed by the message's raw bytes, the format
``pymavlink.mavutil.mavlogfile`` reads (``mavutil.mavlink_connection(FILE)``,
``mavlogdump.py``, MAVExplorer). Both directions are recorded, as MAVProxy does.
"""

from __future__ import annotations

import struct
from typing import BinaryIO

_STAMP = struct.Struct(">Q")


class TlogWriter:
    """Appends messages to an open binary file; a :class:`gcs_tools.link.Link` recorder."""

    def __init__(self, f: BinaryIO):
        self.f = f
        self.messages = 0
        self.bytes = 0

    def __call__(self, wall_s: float, raw: bytes) -> None:
        self.write(wall_s, raw)

    def write(self, wall_s: float, raw: bytes) -> None:
        """One message: ``wall_s`` (seconds since 1970) and the message's bytes."""
        self.f.write(_STAMP.pack(int(wall_s * 1e6)))
        self.f.write(raw)
        self.messages += 1
        self.bytes += _STAMP.size + len(raw)
