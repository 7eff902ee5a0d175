"""LinkService: rates over the link, events, junk, determinism, config errors."""

from __future__ import annotations

import dataclasses
import socket
from pathlib import Path

import pytest
import yaml
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as M

from flightsw.link.port import FakeVehicle
from flightsw.link.service import LinkService, load_link_config, parse_link_config
from src_common.config import ConfigError


def _cfg(**over):
    return dataclasses.replace(load_link_config(), bind_host="127.0.0.1", bind_port=0,
                               endpoints=(), **over)


class Station:
    def __init__(self, svc: LinkService):
        self.conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{svc.address[1]}",
                                               source_system=255, source_component=190)
        self.conn.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)

    def drain(self):
        out = []
        while (m := self.conn.recv_match(blocking=False)) is not None:
            out.append(m)
        return out


@pytest.fixture
def rig():
    v = FakeVehicle(auto_complete=True)
    v.set_state(alt=1000.0, airspeed=100.0)
    svc = LinkService(v, _cfg(), 0.0, services=False)
    st = Station(svc)
    yield v, svc, st
    svc.close()
    st.conn.close()


def _run(svc, st, t0, t1, dt=0.02):
    got, t = [], t0
    for k in range(round((t1 - t0) / dt)):
        t = t0 + k * dt
        svc.poll(t)
        got += st.drain()
    return got


def _count(msgs, name):
    return sum(1 for m in msgs if m.get_type() == name)


def test_set_message_interval_changes_the_rate(rig):
    v, svc, st = rig
    got = _run(svc, st, 0.0, 5.0)
    assert _count(got, "ATTITUDE") == 50  # 10 Hz default over 5 s
    assert _count(got, "HEARTBEAT") == 5
    st.conn.mav.command_long_send(1, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                  M.MAVLINK_MSG_ID_ATTITUDE, 500000, 0, 0, 0, 0, 0)
    got = _run(svc, st, 5.0, 10.0)
    ack = [m for m in got if m.get_type() == "COMMAND_ACK"]
    assert ack[0].result == M.MAV_RESULT_ACCEPTED
    assert _count(got, "ATTITUDE") == 10  # 2 Hz
    st.conn.mav.command_long_send(1, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                  M.MAVLINK_MSG_ID_ATTITUDE, -1, 0, 0, 0, 0, 0)
    got = _run(svc, st, 10.0, 15.0)
    assert _count(got, "ATTITUDE") == 0 and _count(got, "HEARTBEAT") == 5
    st.conn.mav.command_long_send(1, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                  M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, 100000, 0, 0, 0, 0, 0)
    got = _run(svc, st, 15.0, 20.0)
    assert _count(got, "ATTITUDE_QUATERNION") == 50  # off by default, now 10 Hz


def test_request_message_sends_exactly_one(rig):
    v, svc, st = rig
    _run(svc, st, 0.0, 1.0)
    st.conn.mav.command_long_send(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0,
                                  M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, 0, 0, 0, 0, 0, 0)
    got = _run(svc, st, 1.0, 4.0)
    assert _count(got, "ATTITUDE_QUATERNION") == 1
    assert _count(got, "COMMAND_ACK") == 1


def test_events_become_statustext_long_ones_in_chunks(rig):
    v, svc, st = rig
    long = "failsafe: " + "nav timeout " * 9  # 118 characters: three chunks
    v.add_event(M.MAV_SEVERITY_CRITICAL, "hold -> terminate (link lost)")
    v.add_event(M.MAV_SEVERITY_WARNING, long)
    got = [m for m in _run(svc, st, 0.0, 0.1) if m.get_type() == "STATUSTEXT"]
    assert got[0].text == "hold -> terminate (link lost)" and got[0].id == 0
    assert got[0].severity == M.MAV_SEVERITY_CRITICAL
    chunks = got[1:]
    assert len(chunks) == 3 and len({c.id for c in chunks}) == 1 and chunks[0].id != 0
    assert [c.chunk_seq for c in chunks] == [0, 1, 2]
    assert "".join(c.text for c in chunks) == long
    # a text that fills its last chunk exactly is closed by an empty one
    v.add_event(M.MAV_SEVERITY_INFO, "x" * 100)
    got = [m for m in _run(svc, st, 0.1, 0.2) if m.get_type() == "STATUSTEXT"]
    assert [len(c.text) for c in got] == [50, 50, 0]
    # events are sent once
    assert _count(_run(svc, st, 0.2, 1.0), "STATUSTEXT") == 0


def test_junk_datagrams_counted_and_the_link_goes_on():
    # 64 datagrams a poll and no per-source limit: the bound alone spreads the junk
    v = FakeVehicle(auto_complete=True)
    v.set_state(alt=1000.0, airspeed=100.0)
    svc = LinkService(v, _cfg(max_datagrams_per_poll=64, rate_limit=None), 0.0, services=False)
    st = Station(svc)
    raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        for k in range(200):
            raw.sendto(bytes((k * 37 + i) % 256 for i in range(k % 300 + 1)), svc.address)
        got = _run(svc, st, 0.0, 3.0)
    finally:
        raw.close()
    s = svc.stats()
    assert s["rx_datagrams"] >= 200
    assert s["rx_junk_bytes"] > 0
    assert s["rx_limited_polls"] >= 3  # 64 datagrams per poll at most
    assert _count(got, "HEARTBEAT") == 3 and _count(got, "ATTITUDE") == 30
    # and commands still work
    st.conn.mav.command_long_send(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    got = _run(svc, st, 3.0, 3.1)
    assert [m.result for m in got if m.get_type() == "COMMAND_ACK"] == [M.MAV_RESULT_ACCEPTED]
    svc.close()
    st.conn.close()


def test_gcs_heartbeat_bookkeeping(rig):
    v, svc, st = rig
    svc.poll(2.5)
    assert svc.last_gcs_heartbeat_t == 2.5
    assert svc.stats()["peers"] == 1 and svc.stats()["gcs_heartbeats"] == 1
    svc.poll(2.5 + svc.cfg.peer_timeout_s + 0.1)
    assert svc.stats()["peers"] == 0
    assert svc.last_gcs_heartbeat_t == 2.5


def test_same_inputs_same_messages():
    def flight():
        v = FakeVehicle(auto_complete=True)
        svc = LinkService(v, _cfg(), 0.0, services=False)
        st = Station(svc)
        out = []
        try:
            for k in range(150):
                t = k * 0.02
                v.set_state(north=10.0 * k, alt=1000.0 + k, airspeed=100.0, mode=2, t=t)
                svc.poll(t)
                out += [(m.get_type(), m.to_dict().__repr__()) for m in st.drain()]
        finally:
            svc.close()
            st.conn.close()
        return out

    a, b = flight(), flight()
    assert len(a) > 80 and a == b


def test_config_errors_name_file_and_key(tmp_path: Path):
    good = yaml.safe_load(Path(load_link_config().source).read_text())
    bad = dict(good, link=dict(good["link"], component_id=190))
    with pytest.raises(ConfigError, match=r"x.yaml: key 'link.component_id': must be 1"):
        parse_link_config(bad, "x.yaml")
    bad = dict(good, link=dict(good["link"], streams=dict(good["link"]["streams"], ATTITUDE=99)))
    with pytest.raises(ConfigError, match=r"link.streams.ATTITUDE"):
        parse_link_config(bad, "x.yaml")
    bad = dict(good, link=dict(good["link"], streams={"ATTITUD": 1.0}))
    with pytest.raises(ConfigError, match=r"link.streams.ATTITUD': unknown key"):
        parse_link_config(bad, "x.yaml")
    bad = dict(good, link=dict(good["link"], endpoints=[{"name": "q", "host": "h",
                                                         "port": 70000}]))
    with pytest.raises(ConfigError, match=r"link.endpoints\[0\].port"):
        parse_link_config(bad, "x.yaml")


def test_close_stops_polling():
    v = FakeVehicle()
    svc = LinkService(v, _cfg(), 0.0, services=False)
    svc.close()
    svc.poll(1.0)
    assert svc.stats()["polls"] == 0


def test_stream_rate_parameters_apply_to_the_streams(rig):
    from types import SimpleNamespace

    v, svc, st = rig
    svc.params = SimpleNamespace(rows=[{"name": "SR_ATTITUDE",
                                        "key": "link.yaml:link.streams.ATTITUDE"}],
                                 handle=lambda *a: False, poll=lambda t: None)
    assert svc._on_link_param("SR_ATTITUDE", 4.0) == ""
    got = _run(svc, st, 0.0, 5.0)
    assert _count(got, "ATTITUDE") == 20
    assert "0..50 Hz" in svc._on_link_param("SR_ATTITUDE", 80.0)
    assert "not a parameter of the link" in svc._on_link_param("LQ_Q_U", 1.0)
