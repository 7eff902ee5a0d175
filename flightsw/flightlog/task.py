"""The log drainer: an executive task body that moves records from the ring to the log."""

from __future__ import annotations

import threading

import numpy as np

from flightsw.flightlog.writer import FlightLogWriter
from flightsw.record import RecordRing


class FlightLogTask:
    """Drain a :class:`~flightsw.record.RecordRing` into a :class:`FlightLogWriter`.

    ``run(t)`` is the task body (a low-rate group, possibly on the executive's
    worker thread): it copies every record published since the last run into
    a preallocated buffer and appends it to the log. Only one thread may call
    ``run`` / ``close`` at a time (the executive's group guarantees it).

    Parameters
    ----------
    ring : RecordRing
        The chain's per-tick records.
    writer : FlightLogWriter
        Open writer of the ring's dtype.
    batch : int, optional
        Records copied per ``read_since`` call (default: the ring's capacity).
    start_seq : int
        Log the records after this sequence number (0: from the first).
    """

    def __init__(self, ring: RecordRing, writer: FlightLogWriter, batch: int | None = None,
                 start_seq: int = 0):
        if writer.dtype != ring.dtype:
            raise ValueError("FlightLogTask: the writer's dtype is not the ring's")
        self.ring = ring
        self.writer = writer
        # run() on the executive's worker and close() on the main thread after
        # the executive has given up waiting for that worker must not share the
        # writer's buffer at once
        self._lock = threading.Lock()
        self.buf = np.zeros(int(batch or ring.capacity), dtype=ring.dtype)
        # enough passes to empty a full ring, plus one for what arrives meanwhile
        self._max_passes = -(-ring.capacity // self.buf.shape[0]) + 1
        self.seq = int(start_seq)
        #: records handed to the writer / overwritten in the ring before the drain got them
        self.records = 0
        self.lost = 0

    def run(self, t: float) -> None:
        """Move every new record into the log; ``t`` is the HAL time (the flush clock)."""
        with self._lock:
            self._run(t)

    def _run(self, t: float) -> None:
        ring, buf, writer = self.ring, self.buf, self.writer
        for _ in range(self._max_passes):
            n, self.seq, lost = ring.read_since(self.seq, buf)
            self.lost += lost
            if n:
                writer.write(buf[:n], t)
                self.records += n
            if self.seq >= ring.seq:
                break
        writer.poll(t)

    def close(self, t: float) -> None:
        """Drain what is left, flush and close the log (after the chain has stopped)."""
        with self._lock:
            try:
                self._run(t)
            finally:
                self.writer.close()
