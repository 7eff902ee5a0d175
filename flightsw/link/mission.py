"""The vehicle's side of the MAVLink mission protocol (the ``_INT`` messages).

Upload (``MISSION_COUNT`` -> ``MISSION_REQUEST_INT`` per item, re-requested
after ``retry_timeout_s`` -> ``MISSION_ACK``), download
(``MISSION_REQUEST_LIST`` -> ``MISSION_COUNT`` -> ``MISSION_ITEM_INT`` on
each ``MISSION_REQUEST_INT``, also on the deprecated ``MISSION_REQUEST``),
clear (``MISSION_CLEAR_ALL``), ``MISSION_SET_CURRENT``, ``MISSION_CURRENT``
(periodic and at every leg change) and ``MISSION_ITEM_REACHED`` (when the
record's ``leg`` advances past a leg). Only ``MAV_MISSION_TYPE_MISSION`` is
stored: a fence or rally list is empty (``MISSION_COUNT`` 0), an empty upload
or a clear of them is accepted, one with items is ``MAV_MISSION_UNSUPPORTED``.

A mission is accepted whole or not at all: the items are mapped to a mission
dict (:func:`src_common.mission_items.items_to_mission`, every item checked),
then the vehicle validates it (``port.validate_mission``: envelope, aircraft
limits) and loads it (``port.submit("load_mission")``); only then is the
upload ``MAV_MISSION_ACCEPTED`` and the items stored for download (exactly as
received). A refused upload leaves the old mission and items in place; the
ACK names the first bad field (``INVALID_PARAMn``, ``UNSUPPORTED_FRAME``,
``UNSUPPORTED``, ``INVALID_SEQUENCE``, else ``INVALID`` / ``DENIED``) and a
STATUSTEXT says why. A loaded mission takes over when it is started.

Seq and leg: leg ``k`` of the flown mission is item
``leg_item_seqs(items)[k]`` (docs/link.md "Mission protocol").
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import common as M

from flightsw.record import RECORD_DTYPE
from src_common.config import Section
from src_common.mission_items import (
    Home,
    MissionItem,
    MissionItemError,
    items_to_mission,
    leg_item_seqs,
    mission_to_items,
)

Send = Callable[..., None]

_SEV_ERROR, _SEV_WARNING, _SEV_INFO = 3, 4, 6
_FIELD_RESULT = {
    "frame": M.MAV_MISSION_UNSUPPORTED_FRAME, "command": M.MAV_MISSION_UNSUPPORTED,
    "param1": M.MAV_MISSION_INVALID_PARAM1, "param2": M.MAV_MISSION_INVALID_PARAM2,
    "param3": M.MAV_MISSION_INVALID_PARAM3, "param4": M.MAV_MISSION_INVALID_PARAM4,
    "x": M.MAV_MISSION_INVALID_PARAM5_X, "x/y": M.MAV_MISSION_INVALID_PARAM5_X,
    "y": M.MAV_MISSION_INVALID_PARAM6_Y, "z": M.MAV_MISSION_INVALID_PARAM7,
    "seq": M.MAV_MISSION_INVALID_SEQUENCE,
}
#: MAVLink ids of the messages this service consumes
MESSAGES = ("MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ITEM", "MISSION_REQUEST_LIST",
            "MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_CLEAR_ALL", "MISSION_ACK",
            "MISSION_SET_CURRENT")
_OUR_COMPONENTS = (0, 1, M.MAV_COMP_ID_MISSIONPLANNER)
_INT32_MAX = 2**31 - 1


@dataclass(frozen=True)
class MissionConfig:
    """Timing and size of the mission protocol (``mission:`` of config/link.yaml)."""

    retry_timeout_s: float     # an item not received within this is requested again
    transfer_timeout_s: float  # an upload silent for this long is given up (ACK CANCELLED)
    max_items: int             # a larger MISSION_COUNT is answered NO_SPACE
    current_interval_s: float  # MISSION_CURRENT period (also sent at every leg change)
    load_timeout_s: float      # the vehicle not done loading within this: ACK ERROR
    #: how often the flown leg is read from the record (MISSION_ITEM_REACHED and
    #: MISSION_CURRENT at a leg change come at most this late)
    track_interval_s: float = 0.1

    @classmethod
    def from_section(cls, sec: Section) -> MissionConfig:
        """Read and validate the section (errors name the file and the key)."""
        sec.only(("retry_timeout_s", "transfer_timeout_s", "max_items",
                  "current_interval_s", "load_timeout_s", "track_interval_s"))
        retry = sec.float("retry_timeout_s", positive=True)
        return cls(retry_timeout_s=retry,
                   transfer_timeout_s=sec.float("transfer_timeout_s", min=retry),
                   max_items=sec.int("max_items", min=2),
                   current_interval_s=sec.float("current_interval_s", positive=True),
                   load_timeout_s=sec.float("load_timeout_s", positive=True),
                   track_interval_s=sec.float("track_interval_s", min=0.0))


@dataclass
class _Upload:
    peer: Any
    src: tuple[int, int]
    count: int
    items: list[MissionItem]
    t_request: float
    t_heard: float
    retries: int = 0


def _item(msg: Any) -> MissionItem:
    """A MissionItem from a MISSION_ITEM_INT (or the deprecated float MISSION_ITEM)."""
    x, y = msg.x, msg.y
    if msg.get_type() == "MISSION_ITEM":
        x, y = _deg_e7(x), _deg_e7(y)
    return MissionItem(int(msg.seq), int(msg.frame), int(msg.command), int(msg.current),
                       int(msg.autocontinue), float(msg.param1), float(msg.param2),
                       float(msg.param3), float(msg.param4), int(x), int(y), float(msg.z),
                       int(getattr(msg, "mission_type", 0)))


def _deg_e7(deg: float) -> int:
    """MISSION_ITEM's float degrees as MISSION_ITEM_INT's degE7; a value that is
    not finite or beyond int32 becomes INT32_MAX (no position), which the
    mapping refuses for a positioned item (``INVALID_PARAM5_X``/``6_Y``)."""
    v = deg * 1e7
    if not math.isfinite(v) or not -2**31 <= round(v) < 2**31 - 1:
        return _INT32_MAX
    return int(round(v))


def statustexts(severity: int, text: str) -> list[Any]:
    """STATUSTEXT messages for ``text`` (MAVLink 2 chunks of 50 bytes when longer)."""
    raw = text.encode("utf-8", "replace")
    if len(raw) <= 50:
        return [M.MAVLink_statustext_message(severity, raw)]
    chunks = [raw[i:i + 50] for i in range(0, len(raw), 50)]
    ident = (hash(text) & 0x7FFF) + 1
    return [M.MAVLink_statustext_message(severity, c, ident, i) for i, c in enumerate(chunks)]


class MissionService:
    """The mission microservice of one vehicle.

    Parameters
    ----------
    port : VehiclePort
        The vehicle (``mission``, ``validate_mission``, ``submit``, ``latest``).
    send : callable
        ``send(msg, to=None)``: a pymavlink message to one peer (the ``sender``
        of :meth:`handle`) or, with ``to=None``, to every ground station.
    home : Home
        The NED origin the item positions are about.
    cfg : MissionConfig
        Timeouts and size.
    """

    def __init__(self, port: Any, send: Send, home: Home, cfg: MissionConfig):
        self.port = port
        self._send = send
        self.home = home
        self.cfg = cfg
        try:
            self.items: list[MissionItem] = mission_to_items(port.mission(), home)
        except MissionItemError:
            self.items = []  # no mission loaded (or one the items cannot express)
        self._flown = leg_item_seqs(self.items)  # item seq of each leg of the flying mission
        self._up: _Upload | None = None
        self._loading: tuple[Any, Any, tuple[int, int], list[MissionItem], float] | None = None
        self._clearing: tuple[Any, Any, tuple[int, int], int, float] | None = None
        self._setting: tuple[Any, int, float] | None = None
        self._rec = np.zeros((), dtype=RECORD_DTYPE)
        self._leg = -1
        self._t_current = -math.inf
        self._t_track = -math.inf
        self.counters = {"uploads_accepted": 0, "uploads_refused": 0, "ignored": 0}

    # ------------------------------------------------------------ mapping for the commands
    def seq_of_leg(self, leg: int) -> int:
        """Item seq of ``leg`` of the loaded items (-1 if there is no such leg)."""
        seqs = leg_item_seqs(self.items)
        return seqs[leg] if 0 <= leg < len(seqs) else -1

    def leg_of_seq(self, seq: int) -> int:
        """The leg an item belongs to: the first leg whose NAV item is at or after ``seq``.

        Item 0 (the start) and the DO items before a leg's NAV item belong to
        that leg; -1 when ``seq`` is past the last leg.
        """
        for k, s in enumerate(leg_item_seqs(self.items)):
            if s >= seq:
                return k
        return -1

    # ------------------------------------------------------------ input
    def handle(self, msg: Any, t: float, sender: Any) -> bool:
        """Consume a mission message; False if ``msg`` is not one.

        Messages for another system (``target_system`` not 0 or ours) are
        consumed and ignored.
        """
        kind = msg.get_type()
        if kind not in MESSAGES:
            return False
        if getattr(msg, "target_system", 0) not in (0, self.port.sysid) or \
                getattr(msg, "target_component", 0) not in _OUR_COMPONENTS:
            self.counters["ignored"] += 1
            return True
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        mtype = int(getattr(msg, "mission_type", 0))
        if kind == "MISSION_ACK":
            return True  # the end of a download (nothing to do) or a stray ack
        if kind == "MISSION_SET_CURRENT":
            self._set_current(int(msg.seq), t, sender)
            return True
        if mtype != M.MAV_MISSION_TYPE_MISSION and not (
                kind == "MISSION_CLEAR_ALL" and mtype == M.MAV_MISSION_TYPE_ALL):
            self._other_type(kind, msg, sender, src, mtype)
            return True
        if kind == "MISSION_COUNT":
            self._count(int(msg.count), t, sender, src)
        elif kind in ("MISSION_ITEM_INT", "MISSION_ITEM"):
            self._receive(_item(msg), t, sender, src)
        elif kind == "MISSION_REQUEST_LIST":
            self._send(M.MAVLink_mission_count_message(src[0], src[1], len(self.items), 0),
                       to=sender)
        elif kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            seq = int(msg.seq)
            if 0 <= seq < len(self.items):
                it = self.items[seq]
                self._send(M.MAVLink_mission_item_int_message(
                    src[0], src[1], it.seq, it.frame, it.command, it.current, it.autocontinue,
                    it.param1, it.param2, it.param3, it.param4, it.x, it.y, it.z, 0), to=sender)
            else:
                self._ack(sender, src, M.MAV_MISSION_INVALID_SEQUENCE, 0,
                          f"mission: no item {seq} (the mission has {len(self.items)})")
        else:  # MISSION_CLEAR_ALL
            self._clear(t, sender, src, mtype)
        return True

    def _other_type(self, kind: str, msg: Any, sender: Any, src: tuple[int, int],
                    mtype: int) -> None:
        """Fence and rally: this vehicle has none and stores none. Asked for its
        list it says so (MISSION_COUNT 0: MAVSDK waits for a count and ignores an
        ACK there); an empty upload or a clear is accepted (nothing to keep); an
        upload with items is UNSUPPORTED."""
        if kind == "MISSION_REQUEST_LIST":
            self._send(M.MAVLink_mission_count_message(src[0], src[1], 0, mtype), to=sender)
        elif kind == "MISSION_CLEAR_ALL" or (kind == "MISSION_COUNT" and int(msg.count) == 0):
            self._ack(sender, src, M.MAV_MISSION_ACCEPTED, mtype)
        else:
            self._ack(sender, src, M.MAV_MISSION_UNSUPPORTED, mtype)

    # ------------------------------------------------------------ upload
    def _busy(self) -> bool:
        return self._up is not None or self._loading is not None or self._clearing is not None

    def _count(self, count: int, t: float, sender: Any, src: tuple[int, int]) -> None:
        up = self._up
        if up is not None and up.peer == sender:
            self._up = None  # the same station starting over
        if self._busy():
            self._ack(sender, src, M.MAV_MISSION_DENIED, 0,
                      "mission: busy with another transfer, try again")
            return
        if count == 0:
            self._clear(t, sender, src, 0)
            return
        if count > self.cfg.max_items:
            self._ack(sender, src, M.MAV_MISSION_NO_SPACE, 0,
                      f"mission: {count} items, at most {self.cfg.max_items}")
            return
        self._up = _Upload(sender, src, count, [], t, t)
        self._request(0)

    def _request(self, seq: int) -> None:
        up = self._up
        self._send(M.MAVLink_mission_request_int_message(up.src[0], up.src[1], seq, 0), to=up.peer)

    def _receive(self, item: MissionItem, t: float, sender: Any, src: tuple[int, int]) -> None:
        up = self._up
        if up is None or up.peer != sender:
            self.counters["ignored"] += 1  # not uploading to this station: nothing asked for
            return
        expected = len(up.items)
        up.t_heard = t
        if item.seq < expected:  # a repeat (our request crossed it): ask again for the next
            up.t_request = t
            self._request(expected)
            return
        if item.seq > expected:
            self._up = None
            self.counters["uploads_refused"] += 1
            self._ack(sender, src, M.MAV_MISSION_INVALID_SEQUENCE, 0,
                      f"mission: item {item.seq} received, {expected} expected: upload aborted")
            return
        up.items.append(item)
        up.retries = 0
        if len(up.items) < up.count:
            up.t_request = t
            self._request(len(up.items))
            return
        self._up = None
        self._finish(up.items, t, sender, src)

    def _finish(self, items: list[MissionItem], t: float, sender: Any,
                src: tuple[int, int]) -> None:
        base = self.port.mission()
        try:
            data = items_to_mission(items, self.home, base=base or None)
        except MissionItemError as e:
            self._refuse(sender, src, _FIELD_RESULT.get(e.field, M.MAV_MISSION_INVALID), str(e))
            return
        except (ArithmeticError, ValueError) as e:
            # no known input reaches here (the converter checks what it reads); if one
            # does, the station still gets its answer and the old mission stays
            self._refuse(sender, src, M.MAV_MISSION_ERROR, f"mission refused: {e}")
            return
        why = self.port.validate_mission(data)
        if why:
            self._refuse(sender, src, M.MAV_MISSION_DENIED, f"mission refused: {why}")
            return
        ticket = self.port.submit("load_mission", data=data)
        self._loading = (ticket, sender, src, items, t)
        self._check_loading(t)

    def _refuse(self, sender: Any, src: tuple[int, int], result: int, why: str) -> None:
        self.counters["uploads_refused"] += 1
        self._ack(sender, src, result, 0, why)

    def _check_loading(self, t: float) -> None:
        ticket, sender, src, items, t0 = self._loading
        if ticket.done:
            self._loading = None
            if ticket.result == 0:
                self.items = list(items)
                self.counters["uploads_accepted"] += 1
                self._ack(sender, src, M.MAV_MISSION_ACCEPTED, 0)
                for m in statustexts(_SEV_INFO, f"mission: {len(items)} items loaded "
                                     f"({len(leg_item_seqs(items))} legs)"):
                    self._send(m, to=None)
            else:
                self._refuse(sender, src, M.MAV_MISSION_DENIED,
                             f"mission refused: {ticket.reason or 'by the vehicle'}")
        elif t - t0 > self.cfg.load_timeout_s:
            self._loading = None
            self._refuse(sender, src, M.MAV_MISSION_ERROR,
                         "mission: the vehicle did not load it in time (old mission kept)")

    # ------------------------------------------------------------ clear, set current
    def _clear(self, t: float, sender: Any, src: tuple[int, int], mtype: int) -> None:
        if self._busy():
            self._ack(sender, src, M.MAV_MISSION_DENIED, mtype,
                      "mission: busy with another transfer, try again")
            return
        self._clearing = (self.port.submit("clear_mission"), sender, src, mtype, t)
        self._check_clearing(t)

    def _check_clearing(self, t: float) -> None:
        ticket, sender, src, mtype, t0 = self._clearing
        if ticket.done:
            self._clearing = None
            if ticket.result == 0:
                self.items = []
                self._ack(sender, src, M.MAV_MISSION_ACCEPTED, mtype)
            else:
                res = M.MAV_MISSION_UNSUPPORTED if ticket.result == 3 else M.MAV_MISSION_DENIED
                self._ack(sender, src, res, mtype,
                          f"mission clear refused: {ticket.reason or 'by the vehicle'}")
        elif t - t0 > self.cfg.load_timeout_s:
            self._clearing = None
            self._ack(sender, src, M.MAV_MISSION_ERROR, mtype,
                      "mission clear: the vehicle did not answer in time")

    def _set_current(self, seq: int, t: float, sender: Any) -> None:
        leg = self.leg_of_seq(seq)
        if leg < 0:
            for m in statustexts(_SEV_WARNING, f"mission: no item {seq} to make current"):
                self._send(m, to=sender)
            return
        self._setting = (self.port.submit("set_mission_current", leg=leg), sender, t)

    # ------------------------------------------------------------ periodic
    def poll(self, t: float) -> None:
        """Retries and timeouts of a transfer; MISSION_CURRENT and MISSION_ITEM_REACHED."""
        up = self._up
        if up is not None:
            if t - up.t_heard >= self.cfg.transfer_timeout_s:
                self._up = None
                self.counters["uploads_refused"] += 1
                self._ack(up.peer, up.src, M.MAV_MISSION_OPERATION_CANCELLED, 0,
                          f"mission: upload timed out waiting for item {len(up.items)} "
                          "(old mission kept)")
            elif t - up.t_request >= self.cfg.retry_timeout_s:
                up.t_request = t
                up.retries += 1
                self._request(len(up.items))
        if self._loading is not None:
            self._check_loading(t)
        if self._clearing is not None:
            self._check_clearing(t)
        if self._setting is not None and self._setting[0].done:
            ticket, sender, _ = self._setting
            self._setting = None
            if ticket.result != 0:
                for m in statustexts(_SEV_WARNING, f"mission: {ticket.reason or 'refused'}"):
                    self._send(m, to=sender)
            self._t_current = -math.inf  # answer with MISSION_CURRENT now
        self._track(t)

    def _track(self, t: float) -> None:
        if t - self._t_track < self.cfg.track_interval_s and t - self._t_current < \
                self.cfg.current_interval_s:
            return  # the record is read at most every track_interval_s
        self._t_track = t
        if self.port.latest(self._rec):
            leg = int(self._rec["leg"])
        else:
            leg = -1
        if leg != self._leg:
            if self._leg < 0 <= leg:
                self._flown = leg_item_seqs(self.items)  # the loaded mission starts
            elif 0 <= self._leg < leg:
                for k in range(self._leg, min(leg, len(self._flown))):
                    self._send(M.MAVLink_mission_item_reached_message(self._flown[k]), to=None)
            self._leg = leg
            self._t_current = -math.inf
        if t - self._t_current >= self.cfg.current_interval_s:
            self._t_current = t
            self._send(self.current_message(), to=None)

    def current_message(self) -> Any:
        """MISSION_CURRENT for now: the flown leg's item, or item 0 / none outside a mission."""
        leg = self._leg
        if not self.items:
            return M.MAVLink_mission_current_message(0, 0, M.MISSION_STATE_NO_MISSION, 2)
        if 0 <= leg < len(self._flown):
            return M.MAVLink_mission_current_message(self._flown[leg], len(self.items),
                                                     M.MISSION_STATE_ACTIVE, 1)
        return M.MAVLink_mission_current_message(0, len(self.items),
                                                 M.MISSION_STATE_NOT_STARTED, 2)

    # ------------------------------------------------------------ output
    def _ack(self, sender: Any, src: tuple[int, int], result: int, mtype: int,
             why: str = "") -> None:
        self._send(M.MAVLink_mission_ack_message(src[0], src[1], result, mtype), to=sender)
        if why:
            for m in statustexts(_SEV_ERROR if result else _SEV_INFO, why):
                self._send(m, to=sender)
