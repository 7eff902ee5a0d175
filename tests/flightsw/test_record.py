"""The per-tick record and its ring: layout, the seqlock protocol, real threads."""

from __future__ import annotations

import sys
import threading
import time

import numpy as np
import pytest

from flightsw.record import (
    ELEMENT_NAMES,
    FIELD_UNITS,
    NAV_NAMES,
    RECORD_DTYPE,
    RecordRing,
    new_record,
)
from src_common import state as S

# The brief's field list: name -> (numpy kind+size, shape)
BRIEF = {
    "tick": ("i8", ()), "t": ("f8", ()), "t_mission": ("f8", ()), "mode": ("u1", ()),
    "armed": ("u1", ()), "nav": ("f8", (26,)), "nav_status": ("u1", ()),
    "nav_age_s": ("f8", ()), "leg": ("i2", ()), "x_ref": ("f8", (12,)),
    "u_cmd": ("f8", (5,)), "u_out": ("f8", (5,)), "unmet": ("f8", (6,)),
    "saturated": ("u1", ()), "health": ("u4", ()), "slips": ("u4", ()),
    "overruns": ("u4", ()), "events": ("u4", ()), "failsafe_flags": ("u2", ()),
    "failsafe": ("u1", ()), "stuck": ("u1", ()), "prearm_ok": ("u1", ()),
}


def fill(rec: np.ndarray, k: int) -> None:
    """Every numeric field = k (in the field's own range), field by field as a chain would."""
    for name in RECORD_DTYPE.names:
        if name == "_pad":
            continue
        base = RECORD_DTYPE.fields[name][0].base
        rec[name] = k % 251 if base.itemsize <= 2 else k


def consistent(rec, k: int) -> bool:
    for name in RECORD_DTYPE.names:
        if name == "_pad":
            continue
        base = RECORD_DTYPE.fields[name][0].base
        want = k % 251 if base.itemsize <= 2 else k
        if not np.all(rec[name] == want):
            return False
    return True


# --------------------------------------------------------------------------- layout


def test_fields_types_and_packed_layout():
    for name, (kind, shape) in BRIEF.items():
        sub = RECORD_DTYPE.fields[name][0]
        assert sub.base == np.dtype("<" + kind if kind != "u1" else kind), name
        assert sub.shape == shape, name
    # hand count: 63 eight-byte values, 4 four-byte, 2 two-byte, 8 one-byte, 4 pad
    assert RECORD_DTYPE.itemsize == 63 * 8 + 4 * 4 + 2 * 2 + 8 + 4 == 536
    off = {n: RECORD_DTYPE.fields[n][1] for n in RECORD_DTYPE.names}
    assert off["tick"] == 0 and off["nav"] == 24 and off["x_ref"] == 24 + 27 * 8
    assert off["u_trim"] == 416 and off["unmet"] == 456
    assert off["health"] == 504 and off["leg"] == 520 and off["mode"] == 524
    for n in RECORD_DTYPE.names:
        sub, o = RECORD_DTYPE.fields[n][:2]
        assert o % sub.base.itemsize == 0, n


def test_element_names_follow_sim_layouts():
    from sim.model import NAV_NAMES as SIM_NAV_NAMES

    assert NAV_NAMES is SIM_NAV_NAMES  # one list of names, in src_common.state
    assert ELEMENT_NAMES["nav"][S.NAV_THRUST] == "thrust"
    assert ELEMENT_NAMES["nav"][S.NAV_X.start + S.THETA] == "theta"
    assert ELEMENT_NAMES["x_ref"] == S.STATE_NAMES
    assert ELEMENT_NAMES["u_out"] == S.ACT_NAMES == ("rudder", "elevon_left", "elevon_right",
                                                     "flap", "throttle")
    assert ELEMENT_NAMES["unmet"] == ("X", "Y", "Z", "L", "M", "N")
    for name, names in ELEMENT_NAMES.items():
        assert len(names) == RECORD_DTYPE.fields[name][0].shape[0]
        units = FIELD_UNITS[name]
        assert isinstance(units, str) or len(units) == len(names)
    assert FIELD_UNITS["nav"][S.NAV_QBAR] == "Pa" and FIELD_UNITS["unmet"][4] == "N m"


# --------------------------------------------------------------------------- single thread


def test_publish_copies_and_read_since_counts_overwrites():
    ring = RecordRing(4)
    rec = new_record()
    out = np.zeros(10, RECORD_DTYPE)
    assert ring.read_since(0, out) == (0, 0, 0)
    assert ring.latest(new_record()) == 0
    for k in range(1, 7):
        fill(rec, k)
        assert ring.publish(rec) == k
    fill(rec, 99)  # the ring holds copies, not the caller's record
    # 6 published into 4 slots: 1 and 2 are gone
    n, nxt, lost = ring.read_since(0, out)
    assert (n, nxt, lost) == (4, 6, 2)
    assert [int(v) for v in out["tick"][:4]] == [3, 4, 5, 6]
    assert all(consistent(out[i], 3 + i) for i in range(4))
    # a short output array: oldest first, then the rest
    small = np.zeros(3, RECORD_DTYPE)
    assert ring.read_since(2, small) == (3, 5, 0)
    assert ring.read_since(5, small)[:2] == (1, 6)
    last = new_record()
    assert ring.latest(last) == 6 and consistent(last, 6)
    with pytest.raises(ValueError):
        ring.read_since(7, out)


def test_publish_accepts_a_structured_scalar():
    ring = RecordRing(3)
    arr = np.zeros(2, RECORD_DTYPE)
    fill(arr[1:], 5)
    ring.publish(arr[1])  # np.void: the conversion path
    out = new_record()
    assert ring.latest(out) == 1 and consistent(out, 5)


# ---------------------------------------------------------------- the writer inside a copy
# Deterministic interleavings: the copy is split in two byte halves with the
# writer publishing in between, as a thread switch or a GIL-free numpy copy can.


class LapDuringBlockCopy(RecordRing):
    def __init__(self, cap, laps):
        super().__init__(cap)
        self.laps = laps
        self.rec = new_record()

    def _copy_block(self, dst, o, a, b):
        h = self.dtype.itemsize // 2
        np.copyto(dst[o:o + b - a, :h], self._raw[a:b, :h])
        for _ in range(self.laps):
            fill(self.rec, self.seq + 1)
            self.publish(self.rec)
        self.laps = 0
        np.copyto(dst[o:o + b - a, h:], self._raw[a:b, h:])


def test_read_since_drops_records_torn_by_the_writer():
    ring = LapDuringBlockCopy(8, laps=3)
    rec = new_record()
    for k in range(1, 9):
        fill(rec, k)
        ring.publish(rec)
    out = np.zeros(8, RECORD_DTYPE)
    n, nxt, lost = ring.read_since(0, out)
    # records 1..3 were overwritten by 9..11 between the halves of their copy
    assert (n, nxt, lost) == (5, 8, 3)
    assert [int(v) for v in out["tick"][:n]] == [4, 5, 6, 7, 8]
    assert all(consistent(out[i], 4 + i) for i in range(n))
    n, nxt, lost = ring.read_since(8, out)
    assert (n, nxt, lost) == (3, 11, 0) and consistent(out[2], 11)


class LapDuringOneCopy(RecordRing):
    def _copy_one(self, dst, i):
        h = self.dtype.itemsize // 2
        np.copyto(dst[:h], self._slots[i][:h])
        if self.seq < 2 * self.capacity:  # the writer laps the ring once, the first time
            rec = new_record()
            for _ in range(self.capacity):
                fill(rec, self.seq + 1)
                self.publish(rec)
        np.copyto(dst[h:], self._slots[i][h:])


def test_latest_retries_a_torn_copy():
    ring = LapDuringOneCopy(4)
    rec = new_record()
    for k in range(1, 5):
        fill(rec, k)
        ring.publish(rec)
    out = new_record()
    seq = ring.latest(out)
    assert seq == 8 and ring.retries == 1 and consistent(out, 8)


# --------------------------------------------------------------------------- real threads


@pytest.fixture
def fast_switching():
    old = sys.getswitchinterval()
    sys.setswitchinterval(1e-6)  # switch threads as often as CPython allows
    yield
    sys.setswitchinterval(old)


def test_gil_does_not_make_a_shared_record_consistent(fast_switching):
    """The premise: a record updated field by field in place and copied by
    another thread is seen torn (so the ring's protocol is needed)."""
    shared = new_record()
    stop = threading.Event()

    def writer():
        k = 0
        while not stop.is_set():
            k += 1
            fill(shared, k)

    th = threading.Thread(target=writer)
    th.start()
    out = new_record()
    torn = 0
    deadline = time.monotonic() + 5.0
    try:
        while torn == 0 and time.monotonic() < deadline:
            np.copyto(out, shared)
            torn += not consistent(out, int(out["tick"]))
    finally:
        stop.set()
        th.join()
    assert torn > 0


def test_threads_never_see_a_torn_record_and_lost_counts_are_exact(fast_switching):
    n_pub = 30000
    ring = RecordRing(16)
    errors: list[str] = []
    done = threading.Event()

    def writer():
        rec = new_record()
        for k in range(1, n_pub + 1):
            fill(rec, k)
            ring.publish(rec)
        done.set()

    def latest_reader():
        out = new_record()
        prev = 0
        while not done.is_set():
            s = ring.latest(out)
            if s == 0:
                continue
            if s < prev or int(out["tick"]) != s or not consistent(out, s):
                errors.append(f"latest: seq {s} after {prev}, tick {int(out['tick'])}")
                return
            prev = s

    drained = {"n": 0, "lost": 0, "calls_with_loss": 0}

    def log_reader():
        buf = np.zeros(5, RECORD_DTYPE)
        seq = 0
        while True:
            finished = done.is_set()
            n, nxt, lost = ring.read_since(seq, buf)
            if n:
                ticks = buf["tick"][:n]
                if int(ticks[0]) != seq + lost + 1 or np.any(np.diff(ticks) != 1) \
                        or int(ticks[-1]) != nxt:
                    errors.append(f"read_since({seq}): ticks {ticks.tolist()} lost {lost}")
                    return
                for i in range(n):
                    if not consistent(buf[i], int(ticks[i])):
                        errors.append(f"read_since: torn record {int(ticks[i])}")
                        return
            elif nxt != seq + lost:
                errors.append(f"read_since({seq}): nothing read but next {nxt} lost {lost}")
                return
            drained["n"] += n
            drained["lost"] += lost
            drained["calls_with_loss"] += lost > 0
            seq = nxt
            if finished and seq == ring.seq:
                return

    threads = [threading.Thread(target=f) for f in (writer, latest_reader, log_reader)]
    for th in threads:
        th.start()
    for th in threads:
        th.join(timeout=60)
    assert not errors, errors
    # every record was either delivered or counted lost, none twice
    assert drained["n"] + drained["lost"] == n_pub
    # the test exercised the race: the small ring was lapped while being read
    assert drained["calls_with_loss"] > 0
