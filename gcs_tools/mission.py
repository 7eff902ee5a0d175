"""The mission protocol client (MAVLink mission microservice, _INT messages).

Upload: MISSION_COUNT, then each MISSION_ITEM_INT the vehicle asks for with
MISSION_REQUEST_INT (or the older MISSION_REQUEST), until its MISSION_ACK.
Download: MISSION_REQUEST_LIST, MISSION_COUNT back, then MISSION_REQUEST_INT
per item and our MISSION_ACK at the end. Clear: MISSION_CLEAR_ALL, MISSION_ACK.
On a timeout (:data:`STEP_TIMEOUT_S`, the spec's default) the last message is
resent, up to :data:`RETRIES` times. Only mission_type MISSION is used.

The YAML side is ``src_common.mission_items`` (the legs <-> MAV_CMD mapping,
docs/link.md "Mission items"); home comes from the vehicle's HOME_POSITION.
"""

from __future__ import annotations

import time
from collections.abc import Callable

from pymavlink.dialects.v20 import common as mavlink2

from gcs_tools.commands import TextCollector
from gcs_tools.link import Link, LinkError, enum_name
from src_common.mission_items import Home, MissionItem

STEP_TIMEOUT_S = 1.5
RETRIES = 5
MISSION = mavlink2.MAV_MISSION_TYPE_MISSION


class MissionRejected(Exception):
    """The vehicle answered with a MISSION_ACK other than ACCEPTED."""

    def __init__(self, ack_type: int, texts: list[str]):
        self.ack_type = ack_type
        self.texts = texts
        reason = "; ".join(texts)
        super().__init__(f"{enum_name('MAV_MISSION_RESULT', ack_type)}"
                         + (f" ({reason})" if reason else ""))


def _is_mission(m: mavlink2.MAVLink_message) -> bool:
    return int(getattr(m, "mission_type", 0)) == MISSION


def _for_us(link: Link, m: mavlink2.MAVLink_message) -> bool:
    return int(getattr(m, "target_system", 0)) in (0, link.sysid)


def home_position(link: Link, timeout: float) -> Home:
    """The vehicle's home (HOME_POSITION; asked for with REQUEST_MESSAGE 242 if not streamed).

    Raises
    ------
    LinkError
        when no HOME_POSITION came within ``timeout``.
    """
    deadline = time.monotonic() + timeout
    m = link.wait(lambda _m: True, min(timeout, 0.3), ("HOME_POSITION",))
    while m is None and (left := deadline - time.monotonic()) > 0:
        link.request_message(mavlink2.MAVLINK_MSG_ID_HOME_POSITION)
        m = link.wait(lambda _m: True, min(left, 1.0), ("HOME_POSITION",))
    if m is None:
        raise LinkError(f"no HOME_POSITION from vehicle {link.target_system} within "
                        f"{timeout:g} s (asked with MAV_CMD_REQUEST_MESSAGE 242)")
    return Home(lat_deg=m.latitude * 1e-7, lon_deg=m.longitude * 1e-7, alt_m=m.altitude * 1e-3)


def _item_msg(link: Link, it: MissionItem) -> mavlink2.MAVLink_message:
    return link.mav.mission_item_int_encode(
        link.target_system, link.target_component, it.seq, it.frame, it.command, it.current,
        it.autocontinue, it.param1, it.param2, it.param3, it.param4, it.x, it.y, it.z,
        it.mission_type)


def _item_from(m: mavlink2.MAVLink_message) -> MissionItem:
    return MissionItem(seq=int(m.seq), frame=int(m.frame), command=int(m.command),
                       current=int(m.current), autocontinue=int(m.autocontinue),
                       param1=float(m.param1), param2=float(m.param2), param3=float(m.param3),
                       param4=float(m.param4), x=int(m.x), y=int(m.y), z=float(m.z),
                       mission_type=int(m.mission_type))


def _settle(link: Link) -> None:
    link.pump(0.1)  # a STATUSTEXT with the reason may follow a rejecting MISSION_ACK


def upload(link: Link, items: list[MissionItem],
           progress: Callable[[int, int], None] | None = None,
           step_timeout: float = STEP_TIMEOUT_S, retries: int = RETRIES) -> None:
    """Upload ``items`` (seq 0..n-1) as the vehicle's mission.

    Raises
    ------
    MissionRejected
        when the vehicle's MISSION_ACK is not MAV_MISSION_ACCEPTED.
    LinkError
        when the vehicle stopped answering (``retries`` resends without an answer).
    """
    n = len(items)
    by_seq = {it.seq: it for it in items}
    if sorted(by_seq) != list(range(n)):
        raise ValueError("mission items must have seq 0..n-1")
    count_msg = link.mav.mission_count_encode(link.target_system, link.target_component, n,
                                              MISSION)
    last = count_msg
    sent: set[int] = set()
    tries = 0
    with TextCollector(link) as texts:
        link.send(last)
        while True:
            m = link.wait(lambda m: _is_mission(m) and _for_us(link, m), step_timeout,
                          ("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"))
            if m is None:
                tries += 1
                if tries > retries:
                    what = "MISSION_COUNT" if last is count_msg else f"item {last.seq}"
                    raise LinkError(f"mission upload: no answer to {what} after {retries} "
                                    f"resends of {step_timeout:g} s ({len(sent)} of {n} items "
                                    "sent)")
                link.send(last)
                continue
            if m.get_type() == "MISSION_ACK":
                if m.type != mavlink2.MAV_MISSION_ACCEPTED:
                    _settle(link)
                    raise MissionRejected(int(m.type), [t for _, t in texts.texts])
                if len(sent) == n:
                    return
                continue  # an ACCEPTED before the items were asked for: a stale ack
            seq = int(m.seq)
            if seq not in by_seq:
                continue  # the vehicle's problem; its own timeout will tell us
            tries = 0
            last = _item_msg(link, by_seq[seq])
            link.send(last)
            if seq not in sent:
                sent.add(seq)
                if progress is not None:
                    progress(len(sent), n)


def download(link: Link, progress: Callable[[int, int], None] | None = None,
             step_timeout: float = STEP_TIMEOUT_S, retries: int = RETRIES) -> list[MissionItem]:
    """The vehicle's mission items (in seq order).

    Raises
    ------
    MissionRejected
        when the vehicle answers with an error MISSION_ACK.
    LinkError
        when the vehicle stopped answering.
    """
    def ask(msg: mavlink2.MAVLink_message, types: tuple[str, ...], match, what: str):
        for _ in range(retries + 1):
            link.send(msg)
            m = link.wait(lambda m: _is_mission(m) and _for_us(link, m) and
                          (m.get_type() == "MISSION_ACK" or match(m)), step_timeout,
                          types + ("MISSION_ACK",))
            if m is None:
                continue
            if m.get_type() == "MISSION_ACK":
                if m.type != mavlink2.MAV_MISSION_ACCEPTED:
                    _settle(link)
                    raise MissionRejected(int(m.type), [t for _, t in texts.texts])
                continue  # a stale ACCEPTED: ask again
            return m
        raise LinkError(f"mission download: no answer to {what} after {retries} resends of "
                        f"{step_timeout:g} s")

    with TextCollector(link) as texts:
        c = ask(link.mav.mission_request_list_encode(link.target_system, link.target_component,
                                                     MISSION),
                ("MISSION_COUNT",), lambda m: True, "MISSION_REQUEST_LIST")
        n = int(c.count)
        items = []
        for seq in range(n):
            m = ask(link.mav.mission_request_int_encode(link.target_system,
                                                        link.target_component, seq, MISSION),
                    ("MISSION_ITEM_INT",), lambda m, s=seq: int(m.seq) == s,
                    f"MISSION_REQUEST_INT {seq}")
            items.append(_item_from(m))
            if progress is not None:
                progress(seq + 1, n)
        link.send(link.mav.mission_ack_encode(link.target_system, link.target_component,
                                              mavlink2.MAV_MISSION_ACCEPTED, MISSION))
    return items


def clear(link: Link, step_timeout: float = STEP_TIMEOUT_S, retries: int = RETRIES) -> None:
    """Clear the vehicle's mission (MISSION_CLEAR_ALL).

    Raises
    ------
    MissionRejected, LinkError
        as :func:`upload`.
    """
    msg = link.mav.mission_clear_all_encode(link.target_system, link.target_component, MISSION)
    with TextCollector(link) as texts:
        for _ in range(retries + 1):
            link.send(msg)
            m = link.wait(lambda m: _is_mission(m) and _for_us(link, m), step_timeout,
                          ("MISSION_ACK",))
            if m is None:
                continue
            if m.type != mavlink2.MAV_MISSION_ACCEPTED:
                _settle(link)
                raise MissionRejected(int(m.type), [t for _, t in texts.texts])
            return
    raise LinkError(f"mission clear: no MISSION_ACK after {retries} resends of "
                    f"{step_timeout:g} s")
