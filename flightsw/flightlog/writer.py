"""Append-only flight log writer: chunks of records, flushed on the caller's clock."""

from __future__ import annotations

import os
import re
import struct
import uuid
import zlib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from flightsw.flightlog.format import (
    CHUNK_HEAD,
    CHUNK_MAGIC,
    FORMAT_NAME,
    SUFFIX,
    VERSION,
    dtype_to_json,
    encode_header,
)
from flightsw.record import ELEMENT_NAMES, FIELD_UNITS, RECORD_DTYPE

_FILE_RE = re.compile(r"^(?P<prefix>.+)-(?P<index>\d+)" + re.escape(SUFFIX) + "$")


def log_files(directory: str | Path, prefix: str | None = None) -> list[Path]:
    """``PREFIX-NNNN.srclog`` files in ``directory``, in index order (numeric)."""
    found = []
    for p in Path(directory).glob("*" + SUFFIX):
        m = _FILE_RE.match(p.name)
        if m and (prefix is None or m["prefix"] == prefix):
            found.append((m["prefix"], int(m["index"]), p.name, p))
        elif not m and prefix is None:
            found.append(("", -1, p.name, p))
    return [f[3] for f in sorted(found)]


class FlightLogWriter:
    """Write per-tick records as an append-only, rotated, self-describing log.

    Records are gathered in a preallocated chunk buffer and go to the OS as one
    chunk (one ``os.write`` on an unbuffered descriptor) when the oldest of
    them has waited ``flush_interval_s`` of the caller's time, when the buffer
    is full, or on :meth:`flush` / :meth:`close`. A SIGKILL therefore loses
    at most the records of the last ``flush_interval_s`` (plus whatever the
    caller had not yet handed over). The writer never reads a clock.

    Parameters
    ----------
    directory : path
        Created if missing. Files are ``PREFIX-0001.srclog``, ``-0002``, ...;
        numbering continues after the highest file already there (nothing is
        overwritten); the files of this writer share one ``flight_id``.
    dtype : numpy.dtype
        Record type (:data:`flightsw.record.RECORD_DTYPE`).
    meta : dict
        Free JSON-serialisable data for the header (airframe, mission,
        config provenance, ...).
    rotate_bytes : int
        After a chunk takes a file to this size or beyond, the next chunk
        starts a new file. No other limit.
    flush_interval_s : float
        Longest time (of ``t_now``) a record waits in the buffer.
    fsync : bool
        ``os.fsync`` after every chunk (survives power loss, not only a
        process crash; costs a disk round trip per flush).
    mode_names : sequence of str
        Names of the ``mode`` codes, index = code, stored in the header.
    chunk_records : int
        Buffer size in records; a full buffer is written at once.
    units, element_names : dict, optional
        Per-field units and element names for the header; default the
        record module's for :data:`RECORD_DTYPE`, none otherwise.
    """

    def __init__(self, directory: str | Path, dtype: np.dtype = RECORD_DTYPE,
                 meta: dict[str, Any] | None = None, rotate_bytes: int = 64 << 20,
                 flush_interval_s: float = 0.5, *, fsync: bool = False,
                 mode_names: Sequence[str] = (), chunk_records: int = 256,
                 prefix: str = "flight", units: dict[str, Any] | None = None,
                 element_names: dict[str, Sequence[str]] | None = None):
        if rotate_bytes <= 0:
            raise ValueError(f"rotate_bytes must be > 0, got {rotate_bytes}")
        if not flush_interval_s > 0:
            raise ValueError(f"flush_interval_s must be > 0, got {flush_interval_s}")
        if chunk_records < 1:
            raise ValueError(f"chunk_records must be >= 1, got {chunk_records}")
        self.directory = Path(directory)
        self.dtype = np.dtype(dtype)
        self.rotate_bytes = int(rotate_bytes)
        self.flush_interval_s = float(flush_interval_s)
        self.fsync = bool(fsync)
        self.prefix = prefix
        self.flight_id = uuid.uuid4().hex
        is_record = self.dtype == RECORD_DTYPE
        if units is None:
            units = FIELD_UNITS if is_record else {}
        if element_names is None:
            element_names = ELEMENT_NAMES if is_record else {}
        self._header = {
            "format": FORMAT_NAME,
            "version": list(VERSION),
            "byteorder": "little",
            "dtype": dtype_to_json(self.dtype),
            "itemsize": self.dtype.itemsize,
            "units": {k: (list(v) if not isinstance(v, str) else v) for k, v in units.items()},
            "elements": {k: list(v) for k, v in element_names.items()},
            "mode_names": [str(m) for m in mode_names],
            "meta": dict(meta or {}),
            "flight_id": self.flight_id,
            "file_index": 0,
            "first_record": 0,
        }
        encode_header(self._header)  # fail now, at start, on meta that is not JSON
        isz = self.dtype.itemsize
        self._cap = int(chunk_records)
        self._chunk = bytearray(CHUNK_HEAD.size + self._cap * isz)
        self._mv = memoryview(self._chunk)
        self._payload = np.frombuffer(self._chunk, dtype=np.uint8,
                                      offset=CHUNK_HEAD.size).reshape(self._cap, isz)
        self._n = 0  # records pending in the buffer
        self._t_pending = 0.0  # t_now when the oldest pending record arrived
        self._fd = -1  # current file (-1: none open, after a rotation or close)
        self._closed = False
        self._file_bytes = 0
        self._next_index = 1
        #: files written, in order
        self.files: list[Path] = []
        #: records handed to the OS (not counting the pending ones)
        self.records_written = 0
        self.bytes_written = 0
        self.chunks_written = 0
        self.directory.mkdir(parents=True, exist_ok=True)
        existing = log_files(self.directory, prefix)
        if existing:
            m = _FILE_RE.match(existing[-1].name)
            self._next_index = int(m["index"]) + 1 if m else 1
        self._open_next()

    # -- files
    def _open_next(self) -> None:
        self._header["file_index"] = len(self.files) + 1
        self._header["first_record"] = self.records_written
        head = encode_header(self._header)
        while True:
            path = self.directory / f"{self.prefix}-{self._next_index:04d}{SUFFIX}"
            self._next_index += 1
            try:
                fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_APPEND, 0o644)
            except FileExistsError:
                continue  # another writer took this name meanwhile
            break
        self._fd = fd
        self.files.append(path)
        self._file_bytes = 0
        self._write_all(memoryview(head))
        if self.fsync:
            os.fsync(fd)
            self._fsync_dir()

    def _fsync_dir(self) -> None:
        try:
            dfd = os.open(self.directory, os.O_RDONLY)
        except OSError:  # pragma: no cover - platforms without directory fds
            return
        try:
            os.fsync(dfd)
        finally:
            os.close(dfd)

    def _write_all(self, mv: memoryview) -> None:
        done = 0
        total = len(mv)
        while done < total:
            done += os.write(self._fd, mv[done:] if done else mv)
        self._file_bytes += total
        self.bytes_written += total

    # -- records
    def write(self, records: np.ndarray, t_now: float) -> None:
        """Append records (1-D array, or one 0-d record) of the writer's dtype.

        ``t_now`` is the caller's time (HAL time): it decides when the buffer
        goes to the OS. Zero records is a valid call that only does that.
        """
        if self._closed:
            raise ValueError("FlightLogWriter.write after close()")
        if records.dtype != self.dtype:
            raise ValueError("FlightLogWriter.write: records are not of the log's dtype")
        n = records.size
        if n:
            if records.ndim == 0:
                records = records.reshape(1)
            src = np.ascontiguousarray(records).view(np.uint8).reshape(n, self.dtype.itemsize)
            done = 0
            while done < n:
                if self._n == 0:
                    self._t_pending = t_now
                k = min(n - done, self._cap - self._n)
                np.copyto(self._payload[self._n:self._n + k], src[done:done + k])
                self._n += k
                done += k
                if self._n == self._cap:
                    self._write_chunk()
        self.poll(t_now)

    def poll(self, t_now: float) -> None:
        """Hand the buffer to the OS if its oldest record has waited long enough."""
        if self._n and t_now - self._t_pending >= self.flush_interval_s:
            self._write_chunk()

    def flush(self) -> None:
        """Hand every pending record to the OS now."""
        if self._n and not self._closed:
            self._write_chunk()

    def _write_chunk(self) -> None:
        n = self._n
        nbytes = n * self.dtype.itemsize
        head = CHUNK_HEAD.size
        if self._fd < 0:
            self._open_next()  # rotated: the next file starts with this chunk
        struct.pack_into("<II", self._chunk, 8, n, 0)
        crc = zlib.crc32(self._mv[8:head + nbytes])
        struct.pack_into("<4sI", self._chunk, 0, CHUNK_MAGIC, crc)
        self._write_all(self._mv[:head + nbytes])
        if self.fsync:
            os.fsync(self._fd)
        self._n = 0
        self.records_written += n
        self.chunks_written += 1
        if self._file_bytes >= self.rotate_bytes:
            fd, self._fd = self._fd, -1
            os.close(fd)

    @property
    def pending(self) -> int:
        """Records in the buffer, not yet handed to the OS."""
        return self._n

    @property
    def closed(self) -> bool:
        return self._closed

    def close(self) -> None:
        """Flush and close; idempotent."""
        if self._closed:
            return
        try:
            self.flush()
        finally:
            self._closed = True
            if self._fd >= 0:
                fd, self._fd = self._fd, -1
                os.close(fd)

    def __enter__(self) -> FlightLogWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
