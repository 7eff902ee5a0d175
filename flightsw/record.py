"""One consistent record per control tick, and the ring that hands it to readers.

At the end of every control tick the chain fills one :data:`RECORD_DTYPE`
record (time, mode, nav, references, commands, outputs, unmet demand,
counters) and publishes it into a :class:`RecordRing`. Telemetry, the flight
log and the ground link read from the ring on other threads; none of them ever
sees half of one tick and half of the next.

Why a seqlock and not "the GIL makes it atomic": a record is ~0.5 kB written
field by field by the chain, and a reader's copy of many records is one numpy
transfer that may release the GIL; between any two bytecodes the interpreter
may switch threads. So the writer fills a private record, then copies it
into a slot whose sequence stamp is first set to "being written" and set to
the record's sequence number only after the copy. A reader copies first and
checks the stamps afterwards: a slot whose stamp is not the sequence number
it expected was (being) overwritten, and that record is retried
(:meth:`RecordRing.latest`) or dropped and counted lost
(:meth:`RecordRing.read_since`). Stamps of a slot only grow, so an unchanged
stamp after the copy proves nothing wrote the slot during it. This relies on
the interpreter making a thread's stores visible in program order, which
CPython's GIL does; a free-threaded build would need real fences.
"""

from __future__ import annotations

import numpy as np

from src_common.state import ACT_NAMES, N_ACT, N_NAV, N_STATE, NAV_NAMES, STATE_NAMES

#: Generalised force axes of the allocator's demand (body axes).
AXIS_NAMES: tuple[str, ...] = ("X", "Y", "Z", "L", "M", "N")

_STATE_UNITS = ("m", "m", "m", "m/s", "m/s", "m/s", "rad", "rad", "rad",
                "rad/s", "rad/s", "rad/s")
_ACT_UNITS = ("rad", "rad", "rad", "rad", "1")
_NAV_UNITS = (("s",) + _STATE_UNITS + ("rad", "rad", "m/s", "1", "m", "Pa", "N")
              + _ACT_UNITS + ("bitmask",))
_AXIS_UNITS = ("N", "N", "N", "N m", "N m", "N m")

#: ``(name, numpy type, shape, unit or per-element units, element names)``.
#: Order is the storage order: 8-byte fields first, then 4-, 2- and 1-byte
#: ones, and an explicit pad to a multiple of 8 bytes, so every field sits at
#: an offset that is a multiple of its own size, in a packed record (no
#: hidden padding) whose arrays keep every float aligned. Little-endian
#: explicitly: the flight log stores these bytes as they are.
RECORD_FIELDS: tuple[tuple[str, str, tuple[int, ...], object, tuple[str, ...] | None], ...] = (
    ("tick", "<i8", (), "1", None),  # control tick number since the executive started
    ("t", "<f8", (), "s", None),  # HAL time of the tick
    ("t_mission", "<f8", (), "s", None),  # mission (guidance) time
    ("nav", "<f8", (N_NAV,), _NAV_UNITS, NAV_NAMES),  # the nav input the chain used
    ("nav_age_s", "<f8", (), "s", None),  # HAL time minus the nav sample's time stamp
    ("x_ref", "<f8", (N_STATE,), _STATE_UNITS, STATE_NAMES),  # guidance reference
    ("u_cmd", "<f8", (N_ACT,), _ACT_UNITS, ACT_NAMES),  # the chain's command
    ("u_out", "<f8", (N_ACT,), _ACT_UNITS, ACT_NAMES),  # what went on the outputs
    ("u_trim", "<f8", (N_ACT,), _ACT_UNITS, ACT_NAMES),  # the scheduled trim commands
    ("unmet", "<f8", (6,), _AXIS_UNITS, AXIS_NAMES),  # allocator demand not met
    ("health", "<u4", (), "bitmask", None),  # health word
    ("slips", "<u4", (), "1", None),  # executive counters, cumulative
    ("overruns", "<u4", (), "1", None),
    ("events", "<u4", (), "1", None),  # event counter, cumulative
    ("leg", "<i2", (), "1", None),  # mission leg index, -1 none
    # failsafe sources in force (bit mask in flightsw.failsafe.SOURCES order)
    ("failsafe_flags", "<u2", (), "bitmask", None),
    ("mode", "u1", (), "enum", None),  # commander mode code (the log header names them)
    ("armed", "u1", (), "bool", None),
    ("nav_status", "u1", (), "enum", None),  # nav gate status code
    ("saturated", "u1", (), "bool", None),  # some allocator input held at a binding bound
    ("mission_done", "u1", (), "bool", None),  # the loaded mission's last leg is over
    # failsafe action level in force (flightsw.commander.ACTION_NAMES)
    ("failsafe", "u1", (), "enum", None),
    # surfaces the allocator flies around as stuck (bit i: actuator i)
    ("stuck", "u1", (), "bitmask", None),
    # the pre-arm checks pass (armed: true; judged by the 1 Hz health task)
    ("prearm_ok", "u1", (), "bool", None),
    ("_pad", "u1", (4,), "", None),  # to 536 bytes; always zero
)

RECORD_DTYPE = np.dtype([(n, t, s) if s else (n, t) for n, t, s, _, _ in RECORD_FIELDS])

#: Units per field (a string, or one per element for array fields).
FIELD_UNITS: dict[str, object] = {n: u for n, _, _, u, _ in RECORD_FIELDS if not n.startswith("_")}
#: Element names of the array fields (CSV columns are ``field.element``).
ELEMENT_NAMES: dict[str, tuple[str, ...]] = {n: e for n, _, _, _, e in RECORD_FIELDS if e}


def _check_layout(dt: np.dtype) -> None:
    end = 0
    for name in dt.names:
        sub, off = dt.fields[name][:2]
        if off != end:
            raise AssertionError(f"record field {name} at {off}, expected {end} (hidden padding)")
        if off % sub.base.itemsize:
            raise AssertionError(f"record field {name} at {off} is not aligned")
        end = off + sub.itemsize
    if end != dt.itemsize or dt.itemsize % 8:
        raise AssertionError(f"record size {dt.itemsize} is not a packed multiple of 8")


_check_layout(RECORD_DTYPE)


def new_record(dtype: np.dtype = RECORD_DTYPE) -> np.ndarray:
    """A zeroed 0-d record to fill in place each tick (``rec["t"] = ...``)."""
    return np.zeros((), dtype=dtype)


class RecordRing:
    """Single-writer, many-reader ring of per-tick records (a seqlock per slot).

    Sequence numbers count published records from 1; 0 means "none yet". The
    record with sequence ``s`` lives in slot ``(s - 1) % capacity`` until the
    writer publishes ``s + capacity``.

    Parameters
    ----------
    capacity : int
        Slots. A reader that falls more than ``capacity`` records behind the
        writer loses the oldest ones (counted by :meth:`read_since`).
    dtype : numpy.dtype
        Record type; :data:`RECORD_DTYPE` unless a test wants a smaller one.
    """

    def __init__(self, capacity: int, dtype: np.dtype = RECORD_DTYPE):
        if capacity < 2:
            raise ValueError(f"RecordRing capacity must be >= 2, got {capacity}")
        self.capacity = int(capacity)
        self.dtype = np.dtype(dtype)
        self._buf = np.zeros(self.capacity, dtype=self.dtype)
        # Byte views, made once: a structured assignment copies field by field
        # (three times slower than the bytes).
        self._raw = self._buf.view(np.uint8).reshape(self.capacity, self.dtype.itemsize)
        self._slots = [self._raw[i] for i in range(self.capacity)]
        # Slot stamps: s = record s complete; -s = record s being written. A
        # plain list: reading an item gives a Python int, no numpy scalar.
        self._stamp = [0] * self.capacity
        self._seq = 0  # last committed sequence number
        self._src = None  # last record object published, and its byte view
        self._src_bytes = None
        #: torn copies detected by :meth:`latest` (and retried)
        self.retries = 0

    @property
    def seq(self) -> int:
        """Sequence number of the newest committed record (0: none)."""
        return self._seq

    # -- writer (one thread only)
    def publish(self, rec: np.ndarray | np.void) -> int:
        """Copy a filled record into the next slot and commit it; returns its sequence.

        Passing the same preallocated 0-d record every tick (see
        :func:`new_record`) makes this a byte copy with no allocation.
        """
        if rec is not self._src:
            if isinstance(rec, np.ndarray) and rec.dtype == self.dtype and rec.size == 1:
                self._src = rec
                self._src_bytes = rec.reshape(1).view(np.uint8)
            else:
                self._src = None
        n = self._seq + 1
        i = (n - 1) % self.capacity
        self._stamp[i] = -n
        if self._src is not None:
            np.copyto(self._slots[i], self._src_bytes)
        else:
            self._buf[i] = rec  # a structured scalar or a foreign object: numpy converts
        self._stamp[i] = n
        self._seq = n
        return n

    # -- readers (any thread)
    def latest(self, out: np.ndarray, max_tries: int = 100) -> int:
        """Copy the newest committed record into ``out`` (0-d or 1-element); return its seq.

        Returns 0 when nothing was published yet, or when ``max_tries``
        successive copies were all overwritten under the reader (then ``out``
        holds garbage); with ``capacity >= 2`` the newest slot is only
        rewritten ``capacity`` publishes later, so a retry is rare.
        """
        if out.dtype != self.dtype or out.size != 1:
            raise ValueError("latest(out): out must be one record of the ring's dtype")
        dst = out.reshape(1).view(np.uint8)
        for _ in range(max_tries):
            n = self._seq
            if n == 0:
                return 0
            i = (n - 1) % self.capacity
            self._copy_one(dst, i)
            if self._stamp[i] == n:
                return n
            self.retries += 1
        return 0

    def _copy_one(self, dst: np.ndarray, i: int) -> None:
        np.copyto(dst, self._slots[i])

    def _copy_block(self, dst: np.ndarray, o: int, a: int, b: int) -> None:
        np.copyto(dst[o:o + b - a], self._raw[a:b])

    def read_since(self, seq: int, out: np.ndarray) -> tuple[int, int, int]:
        """Copy committed records after ``seq`` into ``out``, oldest first.

        Parameters
        ----------
        seq : int
            The last sequence number the caller has (0 at the start).
        out : ndarray
            1-D array of the ring's dtype; at most ``len(out)`` records are
            copied per call (call again while ``n == len(out)``).

        Returns
        -------
        n : int
            Records copied into ``out[:n]``, consecutive in sequence.
        next_seq : int
            Pass this as ``seq`` next time (the sequence of ``out[n - 1]``,
            or ``seq`` when nothing is new).
        lost : int
            Records after ``seq`` that were overwritten before they could be
            read; every record in ``(seq, next_seq]`` is either in
            ``out[:n]`` or counted here, and the lost ones precede ``out[0]``.
        """
        if (out.dtype != self.dtype or out.ndim != 1 or out.shape[0] == 0
                or not out.flags.c_contiguous):
            raise ValueError("read_since: out must be a non-empty contiguous 1-D array "
                             "of the ring's dtype")
        head = self._seq
        if seq > head or seq < 0:
            raise ValueError(f"read_since: seq {seq} is not in 0..{head}")
        if seq == head:
            return 0, seq, 0
        cap = self.capacity
        start = max(seq + 1, head - cap + 1)
        lost = start - seq - 1
        count = min(head - start + 1, out.shape[0])
        dst = out.view(np.uint8).reshape(out.shape[0], self.dtype.itemsize)
        a = (start - 1) % cap
        first = min(count, cap - a)
        self._copy_block(dst, 0, a, a + first)
        if first < count:
            self._copy_block(dst, first, 0, count - first)
        # The writer overwrites oldest first, so at any instant the records it
        # has disturbed are a prefix of the range. Checked newest first, a
        # stamp still as expected proves that copy clean (its overwrite had not
        # begun, and every newer one's begins later); the first stamp found
        # wrong marks it and everything older as lost.
        stamp = self._stamp
        m = count
        while m > 0 and stamp[(start + m - 2) % cap] == start + m - 1:
            m -= 1
        if m:
            # rare path (the writer lapped this reader during the copy)
            out[:count - m] = out[m:count].copy()
        return count - m, start + count - 1, lost + m
