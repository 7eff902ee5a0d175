"""The mission microservice against pymavlink messages and a fake vehicle (no sockets)."""

from __future__ import annotations

import copy
import dataclasses

import pytest
import yaml
from pymavlink.dialects.v20 import common as M

from flightsw.guidance import Mission
from flightsw.link.mission import MissionConfig, MissionService
from flightsw.link.port import FakeVehicle
from src_common.config import ConfigError, config_dir
from src_common.mission_items import Home, mission_to_items

HOME = Home(45.0, 0.0, 0.0)
CFG = MissionConfig(retry_timeout_s=0.25, transfer_timeout_s=5.0, max_items=100,
                    current_interval_s=1.0, load_timeout_s=1.0)
GCS = ("127.0.0.1", 14550)
DEFAULT = yaml.safe_load((config_dir() / "missions" / "default.yaml").read_text())
HOLD = yaml.safe_load((config_dir() / "missions" / "thesis_hold.yaml").read_text())


class Vehicle(FakeVehicle):
    """The fake vehicle with a real mission: guidance validates it, load_mission loads it."""

    def __init__(self):
        super().__init__(sysid=1)
        self._mission = copy.deepcopy(HOLD)
        self.rec["leg"] = -1  # not flying the mission

    def validate_mission(self, data):
        try:
            Mission.from_dict(data)
        except ConfigError as e:
            return str(e)
        return ""

    def _apply(self, t, a):
        if t.kind == "load_mission":
            self._mission = a["data"]
        super()._apply(t, a)


class Wire:
    """A ground station's pymavlink: its messages go through pack/parse (real src ids)."""

    def __init__(self):
        self.gcs = M.MAVLink(None, srcSystem=255, srcComponent=190)
        self.veh = M.MAVLink(None, srcSystem=1, srcComponent=1)
        self.out: list[tuple[object, object]] = []

    def to_vehicle(self, msg):
        return self.gcs.parse_char(msg.pack(self.gcs))

    def send(self, msg, to=None):  # the vehicle's send: decode as the station would
        self.out.append((self.veh.parse_char(msg.pack(self.veh)), to))

    def take(self, kind=None):
        got = [m for m, _ in self.out if kind is None or m.get_type() == kind]
        self.out = [(m, to) for m, to in self.out if not (kind is None or m.get_type() == kind)]
        return got


@pytest.fixture
def link():
    v = Vehicle()
    w = Wire()
    return v, w, MissionService(v, w.send, HOME, CFG)


def item_msg(it, target=1):
    return M.MAVLink_mission_item_int_message(target, 1, it.seq, it.frame, it.command, it.current,
                                              it.autocontinue, it.param1, it.param2, it.param3,
                                              it.param4, it.x, it.y, it.z, it.mission_type)


def upload(v, w, svc, items, t=0.0):
    """Answer the vehicle's requests like a ground station; returns the final MISSION_ACK."""
    svc.handle(w.to_vehicle(M.MAVLink_mission_count_message(1, 1, len(items), 0)), t, GCS)
    for _ in range(len(items) + 1):
        reqs = w.take("MISSION_REQUEST_INT")
        if not reqs:
            break
        assert len(reqs) == 1 and reqs[0].target_system == 255 and reqs[0].target_component == 190
        svc.handle(w.to_vehicle(item_msg(items[reqs[0].seq])), t, GCS)
    v.tick()  # the vehicle loads the mission at its next tick
    svc.poll(t + 0.01)
    acks = [m for m, _ in w.out if m.get_type() == "MISSION_ACK"]
    return acks[-1] if acks else None


def download(w, svc, t=0.0):
    svc.handle(w.to_vehicle(M.MAVLink_mission_request_list_message(1, 1, 0)), t, GCS)
    (count,) = w.take("MISSION_COUNT")
    got = []
    for seq in range(count.count):
        svc.handle(w.to_vehicle(M.MAVLink_mission_request_int_message(1, 1, seq, 0)), t, GCS)
        (it,) = w.take("MISSION_ITEM_INT")
        got.append(it)
    return got


def fields(m):
    return (m.seq, m.frame, m.command, m.current, m.autocontinue, m.param1, m.param2, m.param3,
            m.param4, m.x, m.y, m.z, m.mission_type)


def test_upload_the_default_mission_then_download_it_identical(link):
    v, w, svc = link
    items = mission_to_items(DEFAULT, HOME)
    ack = upload(v, w, svc, items)
    assert ack.type == M.MAV_MISSION_ACCEPTED and ack.mission_type == 0
    assert ack.target_system == 255 and ack.target_component == 190
    loads = [a for k, a in v.requests if k == "load_mission"]
    assert len(loads) == 1
    assert loads[0]["data"]["legs"] == DEFAULT["legs"]
    assert loads[0]["data"]["start"] == DEFAULT["start"]
    assert loads[0]["data"]["smoothing"] == HOLD["smoothing"]  # kept from the loaded mission
    sent = [fields(w.to_vehicle(item_msg(it))) for it in items]
    got = download(w, svc)
    assert [fields(m) for m in got] == sent
    # the deprecated MISSION_REQUEST is answered with MISSION_ITEM_INT too
    svc.handle(w.to_vehicle(M.MAVLink_mission_request_message(1, 1, 6, 0)), 0.0, GCS)
    (it,) = w.take("MISSION_ITEM_INT")
    assert fields(it) == sent[6]


def test_before_any_upload_the_loaded_mission_is_downloaded(link):
    _, w, svc = link
    got = download(w, svc)
    assert [fields(m) for m in got] == [fields(w.to_vehicle(item_msg(it)))
                                        for it in mission_to_items(HOLD, HOME)]


def test_item_that_fails_the_mapping_is_refused_whole_and_the_old_mission_kept(link):
    v, w, svc = link
    items = mission_to_items(DEFAULT, HOME)
    items[6] = dataclasses.replace(items[6], y=items[6].y + 1000)  # turn centre 79 m off
    ack = upload(v, w, svc, items)
    assert ack.type == M.MAV_MISSION_INVALID_PARAM5_X
    texts = [m.text for m in w.take("STATUSTEXT")]
    assert any(t.startswith("mission item 6: x/y") for t in texts)
    assert not [k for k, _ in v.requests if k == "load_mission"]
    assert len(download(w, svc)) == len(mission_to_items(HOLD, HOME))


def test_mission_outside_the_aircraft_limits_is_denied(link):
    v, w, svc = link
    low = copy.deepcopy(DEFAULT)
    low["legs"][1]["by_m"] = 4950.0  # ends at 50 m, below min_altitude_m 100
    ack = upload(v, w, svc, mission_to_items(low, HOME))
    assert ack.type == M.MAV_MISSION_DENIED
    assert any("outside" in m.text for m in w.take("STATUSTEXT"))
    assert v.mission()["legs"] == HOLD["legs"]
    assert not [k for k, _ in v.requests if k == "load_mission"]


def test_vehicle_refusing_the_load_is_denied_and_slow_load_is_an_error(link):
    v, w, svc = link
    items = mission_to_items(DEFAULT, HOME)
    v.hold = True  # the vehicle does not complete the ticket
    ack = upload(v, w, svc, items)
    assert ack is None
    svc.poll(CFG.load_timeout_s + 0.1)
    (ack,) = w.take("MISSION_ACK")
    assert ack.type == M.MAV_MISSION_ERROR
    assert len(download(w, svc)) == 3  # the hold mission's items stay


@pytest.mark.parametrize("mtype", [M.MAV_MISSION_TYPE_FENCE, M.MAV_MISSION_TYPE_RALLY])
def test_fence_and_rally_are_empty_and_an_upload_with_items_unsupported(link, mtype):
    _, w, svc = link
    assert svc.handle(w.to_vehicle(M.MAVLink_mission_count_message(1, 1, 3, mtype)), 0.0, GCS)
    (ack,) = w.take("MISSION_ACK")
    assert ack.type == M.MAV_MISSION_UNSUPPORTED and ack.mission_type == mtype
    # none stored: the list is empty, in the type asked for
    assert svc.handle(w.to_vehicle(M.MAVLink_mission_request_list_message(1, 1, mtype)), 0.0,
                      GCS)
    (count,) = w.take("MISSION_COUNT")
    assert count.count == 0 and count.mission_type == mtype
    # an empty upload and a clear change nothing: accepted
    for msg in (M.MAVLink_mission_count_message(1, 1, 0, mtype),
                M.MAVLink_mission_clear_all_message(1, 1, mtype)):
        assert svc.handle(w.to_vehicle(msg), 0.0, GCS)
        (ack,) = w.take("MISSION_ACK")
        assert ack.type == M.MAV_MISSION_ACCEPTED and ack.mission_type == mtype
    assert len(download(w, svc)) == 3  # the mission itself untouched


def test_lost_requests_are_repeated_then_the_upload_is_cancelled(link):
    v, w, svc = link
    items = mission_to_items(DEFAULT, HOME)
    svc.handle(w.to_vehicle(M.MAVLink_mission_count_message(1, 1, len(items), 0)), 0.0, GCS)
    assert [m.seq for m in w.take("MISSION_REQUEST_INT")] == [0]
    svc.poll(0.2)
    assert w.take("MISSION_REQUEST_INT") == []          # not yet 0.25 s
    svc.poll(0.26)
    assert [m.seq for m in w.take("MISSION_REQUEST_INT")] == [0]
    svc.handle(w.to_vehicle(item_msg(items[0])), 0.3, GCS)
    assert [m.seq for m in w.take("MISSION_REQUEST_INT")] == [1]
    svc.handle(w.to_vehicle(item_msg(items[0])), 0.31, GCS)  # a repeat: ask again for 1
    assert [m.seq for m in w.take("MISSION_REQUEST_INT")] == [1]
    svc.poll(0.31 + CFG.transfer_timeout_s)
    (ack,) = w.take("MISSION_ACK")
    assert ack.type == M.MAV_MISSION_OPERATION_CANCELLED
    assert not [k for k, _ in v.requests if k == "load_mission"]


def test_skipped_item_aborts_with_invalid_sequence_and_big_count_has_no_space(link):
    _, w, svc = link
    items = mission_to_items(DEFAULT, HOME)
    svc.handle(w.to_vehicle(M.MAVLink_mission_count_message(1, 1, len(items), 0)), 0.0, GCS)
    w.take()
    svc.handle(w.to_vehicle(item_msg(items[2])), 0.0, GCS)
    (ack,) = w.take("MISSION_ACK")
    assert ack.type == M.MAV_MISSION_INVALID_SEQUENCE
    svc.handle(w.to_vehicle(M.MAVLink_mission_count_message(1, 1, 101, 0)), 0.0, GCS)
    (ack,) = w.take("MISSION_ACK")
    assert ack.type == M.MAV_MISSION_NO_SPACE
    svc.handle(w.to_vehicle(M.MAVLink_mission_request_int_message(1, 1, 3, 0)), 0.0, GCS)
    (ack,) = w.take("MISSION_ACK")
    assert ack.type == M.MAV_MISSION_INVALID_SEQUENCE  # the hold mission has 3 items: 0..2


def test_a_second_station_is_denied_while_one_uploads(link):
    _, w, svc = link
    svc.handle(w.to_vehicle(M.MAVLink_mission_count_message(1, 1, 5, 0)), 0.0, GCS)
    w.take()
    svc.handle(w.to_vehicle(M.MAVLink_mission_count_message(1, 1, 5, 0)), 0.0, ("10.0.0.2", 1))
    (ack,) = w.take("MISSION_ACK")
    assert ack.type == M.MAV_MISSION_DENIED


def test_messages_for_another_system_are_ignored(link):
    _, w, svc = link
    assert svc.handle(w.to_vehicle(M.MAVLink_mission_request_list_message(2, 1, 0)), 0.0, GCS)
    assert w.take() == [] and svc.counters["ignored"] == 1
    assert not svc.handle(w.to_vehicle(M.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3)), 0.0, GCS)


def test_clear_asks_the_vehicle_and_reports_its_answer(link):
    v, w, svc = link
    svc.handle(w.to_vehicle(M.MAVLink_mission_clear_all_message(1, 1, 0)), 0.0, GCS)
    v.tick()
    svc.poll(0.01)
    (ack,) = w.take("MISSION_ACK")
    assert ("clear_mission", {}) in v.requests
    # the fake vehicle has no clear_mission: UNSUPPORTED and the mission kept
    assert ack.type == M.MAV_MISSION_UNSUPPORTED
    assert len(download(w, svc)) == 3


def test_mission_current_and_item_reached_follow_the_record_leg(link):
    v, w, svc = link
    items = mission_to_items(DEFAULT, HOME)
    assert upload(v, w, svc, items).type == M.MAV_MISSION_ACCEPTED
    w.take()
    svc.poll(2.0)
    (cur,) = w.take("MISSION_CURRENT")
    assert (cur.seq, cur.total, cur.mission_state) == (0, 11, M.MISSION_STATE_NOT_STARTED)
    v.rec["leg"] = -1
    v.set_state(mode=1)
    v.rec["leg"] = 0
    svc.poll(2.1)
    (cur,) = w.take("MISSION_CURRENT")
    assert (cur.seq, cur.mission_state, cur.mission_mode) == (2, M.MISSION_STATE_ACTIVE, 1)
    svc.poll(2.5)
    assert w.take() == []  # the period is 1 s
    v.rec["leg"] = 2  # two legs over at once (hold at seq 2, descent at seq 4)
    svc.poll(2.6)
    out = w.take()
    assert [(m.get_type(), m.seq) for m in out] == [
        ("MISSION_ITEM_REACHED", 2), ("MISSION_ITEM_REACHED", 4), ("MISSION_CURRENT", 5)]
    svc.poll(3.6)
    assert [m.seq for m in w.take("MISSION_CURRENT")] == [5]
    assert svc.seq_of_leg(3) == 6 and svc.leg_of_seq(3) == 1 and svc.leg_of_seq(0) == 0
    assert svc.leg_of_seq(11) == -1


def test_set_current_asks_the_vehicle_for_the_leg(link):
    v, w, svc = link
    upload(v, w, svc, mission_to_items(DEFAULT, HOME))
    svc.handle(w.to_vehicle(M.MAVLink_mission_set_current_message(1, 1, 8)), 0.0, GCS)
    assert v.requests[-1] == ("set_mission_current", {"leg": 5})  # DO item 8 belongs to leg 5
