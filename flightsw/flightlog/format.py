"""The flight log's on-disk format, version 1 (``docs/flightlog.md`` is the spec).

File::

    offset  size  content
    0       8     magic b"\\x89SRCLOG\\n"
    8       2     format major version (u16, little-endian); readers refuse another
    10      2     format minor version (u16); additions a v1 reader can ignore
    12      4     header length H (u32)
    16      4     CRC-32 of the header bytes (u32)
    20      H     header: UTF-8 JSON, space-padded so 20 + H is a multiple of 8
    20 + H  ...   chunks, back to back

Chunk::

    0       4     chunk magic b"SRCK"
    4       4     CRC-32 (u32) of bytes 8 .. 16 + n * itemsize of this chunk
    8       4     record count n (u32)
    12      4     reserved, 0
    16      ...   n records of the header's dtype, packed, as numpy stores them

CRC-32 is zlib's (ISO 3309 / IEEE 802.3 polynomial). The CRC covers the
count, so a damaged count cannot pass as a shorter chunk.
"""

from __future__ import annotations

import json
import struct
import zlib
from typing import Any

import numpy as np

MAGIC = b"\x89SRCLOG\n"
VERSION = (1, 0)
CHUNK_MAGIC = b"SRCK"
FILE_HEAD = struct.Struct("<8sHHII")  # magic, major, minor, header length, header CRC
CHUNK_HEAD = struct.Struct("<4sIII")  # magic, CRC, count, reserved
SUFFIX = ".srclog"
FORMAT_NAME = "srclog"


class FlightLogError(ValueError):
    """A flight log cannot be read; the message names the file (and offset)."""

    def __init__(self, path: Any, problem: str, offset: int | None = None):
        self.path = str(path)
        self.offset = offset
        self.problem = problem
        where = f" at offset {offset}" if offset is not None else ""
        super().__init__(f"{self.path}{where}: {problem}")

    def __reduce__(self):  # picklable with its arguments (worker processes)
        return (type(self), (self.path, self.problem, self.offset))


def dtype_to_json(dtype: np.dtype) -> list[list[Any]]:
    """``dtype.descr`` as JSON lists: ``[name, typestr]`` or ``[name, typestr, shape]``."""
    out = []
    for item in dtype.descr:
        if item[0] == "":
            raise ValueError("record dtype has hidden padding; name every byte")
        name, typ = item[0], item[1]
        if not isinstance(typ, str):
            raise ValueError(f"record field {name}: nested structures are not supported")
        out.append([name, typ] if len(item) == 2 else [name, typ, list(item[2])])
    return out


def dtype_from_json(desc: Any, itemsize: Any, path: Any) -> np.dtype:
    """Rebuild the record dtype from a header; a mismatch is a :class:`FlightLogError`."""
    try:
        fields = [(f[0], f[1]) if len(f) == 2 else (f[0], f[1], tuple(f[2])) for f in desc]
        dt = np.dtype(fields)
    except (TypeError, ValueError, IndexError, KeyError) as exc:
        raise FlightLogError(path, f"header 'dtype' is not a record description ({exc})") from exc
    if dt.itemsize != itemsize:
        raise FlightLogError(path, f"header 'dtype' is {dt.itemsize} bytes but 'itemsize' "
                                   f"says {itemsize}")
    return dt


def encode_header(header: dict[str, Any]) -> bytes:
    """File head + JSON header, padded so the first chunk starts 8-aligned."""
    body = json.dumps(header, sort_keys=True, allow_nan=False).encode()
    pad = (-(FILE_HEAD.size + len(body))) % 8
    body += b" " * pad
    return FILE_HEAD.pack(MAGIC, VERSION[0], VERSION[1], len(body), zlib.crc32(body)) + body


def chunk_crc(buf: Any, start: int, nbytes: int) -> int:
    """CRC of one chunk whose head starts at ``start`` in ``buf`` (count .. payload end)."""
    return zlib.crc32(memoryview(buf)[start + 8:start + CHUNK_HEAD.size + nbytes])
