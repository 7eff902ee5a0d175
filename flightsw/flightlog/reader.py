"""Read a flight log (one file, or the files of one flight in a directory)."""

from __future__ import annotations

import json
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from flightsw.flightlog.format import (
    CHUNK_HEAD,
    CHUNK_MAGIC,
    FILE_HEAD,
    FORMAT_NAME,
    MAGIC,
    SUFFIX,
    VERSION,
    FlightLogError,
    dtype_from_json,
)
from flightsw.flightlog.writer import log_files


@dataclass
class FlightLog:
    """A flight log read back.

    Attributes
    ----------
    records : ndarray
        Every record of the flight, in file and chunk order, of the header's dtype.
    header : dict
        The first file's header (``dtype``, ``units``, ``elements``,
        ``mode_names``, ``meta``, ``flight_id``, ...).
    files : list of str
        The files read, in order.
    truncated : bool
        The last chunk of the last file was incomplete or failed its CRC (a
        crash while writing) and was skipped.
    chunks : int
        Chunks read.
    skipped_chunks, skipped_bytes : int
        Damaged stretches skipped in the middle (``salvage=True`` only).
    other_flights : list of str
        Flight ids of other flights found in the same directory (not read).
    """

    records: np.ndarray
    header: dict[str, Any]
    files: list[str]
    truncated: bool = False
    chunks: int = 0
    skipped_chunks: int = 0
    skipped_bytes: int = 0
    other_flights: list[str] = field(default_factory=list)

    @property
    def meta(self) -> dict[str, Any]:
        return self.header.get("meta", {})

    @property
    def mode_names(self) -> list[str]:
        return list(self.header.get("mode_names", []))

    @property
    def flight_id(self) -> str:
        return str(self.header.get("flight_id", ""))

    def mode_name(self, code: int) -> str:
        names = self.mode_names
        return names[code] if 0 <= code < len(names) else f"mode{code}"


@dataclass
class _Head:
    header: dict[str, Any]
    dtype: np.dtype
    data_start: int


def _read_head(path: Path, data: bytes, last: bool) -> _Head | None:
    """Parse the file head and JSON header; None when a last file ends inside it."""
    n = len(data)
    if n < FILE_HEAD.size:
        k = min(n, len(MAGIC))
        if data[:k] != MAGIC[:k]:
            raise FlightLogError(path, "not a flight log (bad magic)", 0)
        if last:
            return None
        raise FlightLogError(path, "file ends inside its header, but later files follow", 0)
    magic, major, minor, hlen, hcrc = FILE_HEAD.unpack_from(data, 0)
    if magic != MAGIC:
        raise FlightLogError(path, "not a flight log (bad magic)", 0)
    if major != VERSION[0]:
        raise FlightLogError(path, f"format version {major}.{minor}; this reader reads "
                                   f"{VERSION[0]}.x")
    end = FILE_HEAD.size + hlen
    if end > n:
        if last:
            return None
        raise FlightLogError(path, "file ends inside its header, but later files follow", 0)
    body = data[FILE_HEAD.size:end]
    if zlib.crc32(body) != hcrc:
        raise FlightLogError(path, "header CRC mismatch", FILE_HEAD.size)
    try:
        header = json.loads(body.decode())
    except (UnicodeDecodeError, ValueError) as exc:
        raise FlightLogError(path, f"header is not JSON ({exc})", FILE_HEAD.size) from exc
    if not isinstance(header, dict) or header.get("format") != FORMAT_NAME:
        raise FlightLogError(path, f"header 'format' is not {FORMAT_NAME!r}", FILE_HEAD.size)
    dt = dtype_from_json(header.get("dtype"), header.get("itemsize"), path)
    return _Head(header, dt, end)


def _chunk_ok(data: bytes, pos: int, isz: int) -> int:
    """Payload length of a valid chunk at ``pos``, or -1."""
    n = len(data)
    if pos + CHUNK_HEAD.size > n:
        return -1
    magic, crc, count, _ = CHUNK_HEAD.unpack_from(data, pos)
    nbytes = count * isz
    if magic != CHUNK_MAGIC or pos + CHUNK_HEAD.size + nbytes > n:
        return -1
    if zlib.crc32(memoryview(data)[pos + 8:pos + CHUNK_HEAD.size + nbytes]) != crc:
        return -1
    return nbytes


def _next_valid_chunk(data: bytes, pos: int, isz: int) -> int:
    """Offset of the next valid chunk after ``pos``, or -1."""
    q = data.find(CHUNK_MAGIC, pos + 1)
    while q >= 0:
        if _chunk_ok(data, q, isz) >= 0:
            return q
        q = data.find(CHUNK_MAGIC, q + 1)
    return -1


@dataclass
class _FileScan:
    head: _Head | None
    arrays: list[np.ndarray]
    chunks: int = 0
    truncated: bool = False
    skipped_chunks: int = 0
    skipped_bytes: int = 0


def _scan(path: Path, last: bool, salvage: bool) -> _FileScan:
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise FlightLogError(path, f"cannot read: {exc.strerror}") from exc
    head = _read_head(path, data, last)
    scan = _FileScan(head, [])
    if head is None:
        scan.truncated = True
        return scan
    dt = head.dtype
    isz = dt.itemsize
    pos = head.data_start
    n = len(data)
    while pos < n:
        nbytes = _chunk_ok(data, pos, isz)
        if nbytes >= 0:
            count = nbytes // isz
            scan.arrays.append(np.frombuffer(data, dtype=dt, count=count,
                                             offset=pos + CHUNK_HEAD.size))
            scan.chunks += 1
            pos += CHUNK_HEAD.size + nbytes
            continue
        # Damage. Append-only writes can leave only the tail unfinished: if no
        # valid chunk follows, this is the end of a crashed write.
        nxt = _next_valid_chunk(data, pos, isz)
        if nxt < 0 and last:
            scan.truncated = True
            return scan
        if not salvage:
            what = ("chunk is damaged (bad magic, length or CRC) and valid chunks follow"
                    if nxt >= 0 else "file ends in a damaged chunk, but later files follow")
            raise FlightLogError(path, what + "; read with salvage to skip it", pos)
        scan.skipped_chunks += 1
        stop = nxt if nxt >= 0 else n
        scan.skipped_bytes += stop - pos
        pos = stop
    return scan


def _find_files(path: Path) -> list[Path]:
    if path.is_dir():
        files = log_files(path)
        if not files and (path / "log").is_dir():
            files = log_files(path / "log")
        if not files:
            raise FlightLogError(path, f"no *{SUFFIX} files here or in {path / 'log'}")
        return files
    if path.exists():
        return [path]
    raise FlightLogError(path, "no such file or directory")


def _flight_id(path: Path) -> str | None:
    """The flight id in a file's header, without reading its chunks (None: unreadable)."""
    try:
        with open(path, "rb") as f:
            raw = f.read(FILE_HEAD.size)
            if len(raw) < FILE_HEAD.size:
                return None
            magic, _, _, hlen, hcrc = FILE_HEAD.unpack(raw)
            body = f.read(hlen)
    except OSError as exc:
        raise FlightLogError(path, f"cannot read: {exc.strerror}") from exc
    if magic != MAGIC or len(body) < hlen or zlib.crc32(body) != hcrc:
        return None
    try:
        return str(json.loads(body.decode()).get("flight_id"))
    except (UnicodeDecodeError, ValueError, AttributeError):
        return None


def read_log(path: str | Path, *, salvage: bool = False, flight: str | None = None) -> FlightLog:
    """Read a flight log file, or the files of one flight in a directory.

    Parameters
    ----------
    path : path
        A ``.srclog`` file, or a directory of them (``DIR/log/`` is tried when
        ``DIR`` has none). A directory holding several flights (the writer
        numbers on after existing files) gives the last one, or ``flight``.
    salvage : bool
        Skip damaged chunks in the middle (counted in ``skipped_chunks``)
        instead of raising. A damaged or incomplete *last* chunk is always
        skipped and flagged ``truncated``.
    flight : str, optional
        Flight id (or a unique prefix of it) to read from a directory.

    Raises
    ------
    FlightLogError
        Naming the file and the byte offset of the problem.
    """
    path = Path(path)
    files = _find_files(path)
    others: list[str] = []
    if len(files) > 1 or flight is not None:
        ids = [_flight_id(p) for p in files]
        # a file whose header is unreadable belongs with the flight before it
        # (or, first in the folder, after it): its damage is then reported
        for i in range(1, len(ids)):
            if ids[i] is None:
                ids[i] = ids[i - 1]
        for i in range(len(ids) - 2, -1, -1):
            if ids[i] is None:
                ids[i] = ids[i + 1]
        known = [i for i in dict.fromkeys(ids) if i is not None]
        if flight is None:
            want = ids[-1]
        else:
            match = [i for i in known if i.startswith(flight)]
            if len(match) != 1:
                raise FlightLogError(path, f"flight {flight!r} matches {len(match)} of the "
                                           f"flights here ({', '.join(known) or 'none'})")
            want = match[0]
        others = [i for i in known if i != want]
        files = [p for p, i in zip(files, ids, strict=True) if i == want]
    scans = [_scan(p, i == len(files) - 1, salvage) for i, p in enumerate(files)]
    heads = [s.head for s in scans if s.head is not None]
    if not heads:
        raise FlightLogError(files[0], "ends inside its header: no records")
    dt = heads[0].dtype
    for p, s in zip(files, scans, strict=True):
        if s.head is not None and s.head.dtype != dt:
            raise FlightLogError(p, "record dtype differs from the flight's first file")
    arrays = [a for s in scans for a in s.arrays]
    records = np.concatenate(arrays) if arrays else np.zeros(0, dtype=dt)
    return FlightLog(
        records=records, header=heads[0].header, files=[str(p) for p in files],
        truncated=scans[-1].truncated, chunks=sum(s.chunks for s in scans),
        skipped_chunks=sum(s.skipped_chunks for s in scans),
        skipped_bytes=sum(s.skipped_bytes for s in scans), other_flights=others,
    )
