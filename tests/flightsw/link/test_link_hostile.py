"""Hostile and malformed input on the link: property-based (hypothesis) and targeted.

The input path (``UdpTransport``) never raises, decodes every valid frame
(pymavlink packs them: the independent encoder), carries nothing from one
datagram to the next, accounts for every byte and every frame, and bounds a
poll's work. The handlers answer nonsense fields (NaN, infinities, enums out
of range) with a refusal and a reason, never with a service error.
"""

from __future__ import annotations

import dataclasses
import math
import socket
import time

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as M

from flightsw.link.port import FakeVehicle
from flightsw.link.service import COUNTER_ROWS, LinkService, load_link_config
from flightsw.link.transport import REJECT_KEYS, UdpTransport
from tests.flightsw.link.flood import Flood, hostile_datagrams

SETTINGS = settings(max_examples=150, deadline=None,
                    suppress_health_check=[HealthCheck.function_scoped_fixture,
                                           HealthCheck.too_slow])
GCS = ("127.0.0.1", 14550)

floats32 = st.floats(width=32, allow_nan=True, allow_infinity=True)
any_float = st.one_of(floats32, st.sampled_from([math.nan, math.inf, -math.inf, 1e38, -1e38,
                                                 21196.0, 0.0, -0.0, 1.0]))
u8 = st.integers(0, 255)
u16 = st.integers(0, 65535)
i32 = st.integers(-2**31, 2**31 - 1)


#: the commands the vehicle handles (flightsw/link/commands.py): drawn half the time, so
#: the nonsense fields reach the handlers and not only the unsupported-command answer
HANDLED = [M.MAV_CMD_COMPONENT_ARM_DISARM, M.MAV_CMD_DO_CHANGE_ALTITUDE,
           M.MAV_CMD_DO_CHANGE_SPEED, M.MAV_CMD_DO_FLIGHTTERMINATION, M.MAV_CMD_DO_REPOSITION,
           M.MAV_CMD_DO_SET_MISSION_CURRENT, M.MAV_CMD_DO_SET_MODE,
           M.MAV_CMD_GET_HOME_POSITION, M.MAV_CMD_GET_MESSAGE_INTERVAL,
           M.MAV_CMD_MISSION_START, M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
           M.MAV_CMD_REQUEST_MESSAGE, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAV_CMD_USER_1]
command_id = st.one_of(st.sampled_from(HANDLED), u16)
#: the vehicle (1), broadcast (0), or anyone
target = st.one_of(st.just(1), st.just(0), u8)


@st.composite
def messages(draw):
    """A valid message of one of the kinds the vehicle handles, with arbitrary fields."""
    kind = draw(st.sampled_from(["command_long", "command_long", "command_int", "command_int",
                                 "param_set", "mission_item_int", "heartbeat", "set_mode",
                                 "mission_count"]))
    f = [draw(any_float) for _ in range(7)]
    if kind == "command_long":
        return M.MAVLink_command_long_message(draw(target), draw(target), draw(command_id),
                                              draw(u8), *f)
    if kind == "command_int":
        return M.MAVLink_command_int_message(draw(target), draw(target), draw(u8),
                                             draw(command_id), 0, 0, *f[:4], draw(i32),
                                             draw(i32), f[6])
    if kind == "param_set":
        name = draw(st.sampled_from([b"NAV_STALE_S", b"SR_ATTITUDE", b"LQ_MAX_ALT", b"NOPE",
                                     b"\xff\x00x"]))
        return M.MAVLink_param_set_message(draw(u8), draw(u8), name, f[0], draw(u8))
    if kind == "mission_item_int":
        return M.MAVLink_mission_item_int_message(draw(u8), draw(u8), draw(u16), draw(u8),
                                                  draw(u16), draw(u8), draw(u8), *f[:4],
                                                  draw(i32), draw(i32), f[6], draw(u8))
    if kind == "heartbeat":
        return M.MAVLink_heartbeat_message(draw(u8), draw(u8), draw(u8), draw(st.integers(
            0, 2**32 - 1)), draw(u8), 3)
    if kind == "set_mode":
        return M.MAVLink_set_mode_message(draw(u8), draw(u8), draw(st.integers(0, 2**32 - 1)))
    return M.MAVLink_mission_count_message(draw(u8), draw(u8), draw(u16), draw(u8))


@st.composite
def frames(draw, n_max: int = 6):
    """Packed frames (MAVLink 2, some MAVLink 1) from arbitrary source ids, and their messages."""
    out = []
    for m in draw(st.lists(messages(), min_size=1, max_size=n_max)):
        sysid = draw(st.integers(2, 255))  # never the vehicle's own (1)
        enc = M.MAVLink(None, srcSystem=sysid, srcComponent=draw(u8))
        enc.seq = draw(u8)
        out.append(m.pack(enc, force_mavlink1=draw(st.booleans()) and m.id < 256))
    return out


def same(a, b) -> bool:
    """Fields equal, NaN equal to NaN."""
    for k in a.get_fieldnames():
        x, y = getattr(a, k), getattr(b, k)
        if isinstance(x, float) and math.isnan(x):
            if not (isinstance(y, float) and math.isnan(y)):
                return False
        elif x != y:
            return False
    return True


@pytest.fixture(scope="module")
def tr():
    t = UdpTransport(("127.0.0.1", 0), [], sysid=1, compid=1)
    yield t
    t.close()


def _snapshot(t):
    return dict(t.stats)


def _delta(t, before):
    return {k: t.stats[k] - before[k] for k in t.stats}


def _accounted(d) -> None:
    """Every byte in exactly one class; every CRC-valid frame passed on or refused by name."""
    assert d["rx_bytes"] == d["rx_frame_bytes"] + d["rx_junk_bytes"]
    refused = sum(d[k] for k in REJECT_KEYS) + d["rx_looped_back"] + d["rx_msg_budget_drops"]
    assert d["rx_frames"] == d["rx_msgs"] + refused + d["rx_undecodable"]


# ---------------------------------------------------------------------- the input path
@SETTINGS
@given(data=st.binary(max_size=2048))
def test_arbitrary_bytes_never_raise_and_are_accounted(tr, data):
    b = _snapshot(tr)
    got = tr.parse_datagram(data)
    d = _delta(tr, b)
    assert d["rx_msgs"] == len(got) and d["rx_bytes"] == len(data)
    _accounted(d)
    assert d["rx_frames"] <= tr.max_frames_datagram and d["rx_msgs"] <= tr.max_msgs


@SETTINGS
@given(fs=frames())
def test_concatenated_valid_frames_all_decode(tr, fs):
    b = _snapshot(tr)
    got = tr.parse_datagram(b"".join(fs))
    d = _delta(tr, b)
    assert [bytes(m.get_msgbuf()) for m in got] == fs
    dec = M.MAVLink(None)
    assert all(same(m, dec.decode(bytearray(f))) for m, f in zip(got, fs, strict=True))
    assert d["rx_junk_bytes"] == 0 and d["rx_bad_crc"] == 0 and d["rx_msgs"] == len(fs)
    _accounted(d)


@SETTINGS
@given(fs=frames(), cut=st.floats(0.0, 1.0), junk=st.binary(max_size=200))
def test_truncated_frames_then_a_later_datagram_decodes(tr, fs, cut, junk):
    whole = b"".join(fs)
    k = int(cut * len(whole))
    # the frames entirely inside the first k bytes decode; the cut one does not
    ends, e = [], 0
    for f in fs:
        e += len(f)
        ends.append(e)
    complete = [f for f, end in zip(fs, ends, strict=True) if end <= k]
    b = _snapshot(tr)
    got = tr.parse_datagram(whole[:k])
    assert [bytes(m.get_msgbuf()) for m in got][:len(complete)] == complete
    # whatever came before (a cut frame, junk), the next datagram is framed on its own
    tr.parse_datagram(junk)
    nxt = tr.parse_datagram(fs[-1])
    assert [bytes(m.get_msgbuf()) for m in nxt] == [fs[-1]]
    _accounted(_delta(tr, b))


@SETTINGS
@given(fs=frames(), pre=st.binary(max_size=64), post=st.binary(max_size=64),
       flip=st.integers(0, 10**6))
def test_junk_around_and_a_broken_frame_between_valid_ones(tr, fs, pre, post, flip):
    clean = bytes(c for c in pre if c not in (0xFD, 0xFE))  # junk without a frame start
    tail = bytes(c for c in post if c not in (0xFD, 0xFE))
    broken = bytearray(fs[0])
    broken[flip % len(broken)] ^= 0x55  # one bad byte: CRC (or header) broken
    data = clean + bytes(broken) + b"".join(fs) + tail
    b = _snapshot(tr)
    got = tr.parse_datagram(data)
    d = _delta(tr, b)
    assert [bytes(m.get_msgbuf()) for m in got][-len(fs):] == fs
    assert d["rx_junk_bytes"] >= len(clean) + len(tail)
    _accounted(d)


def test_an_unknown_id_header_does_not_swallow_the_frames_after_it(tr):
    # hypothesis' find: a junk MAVLink 1 header of an id the dialect does not know
    # whose length reaches exactly to the datagram's end; skipped whole (as the
    # transport once did) it took every valid frame after it along
    enc = M.MAVLink(None, srcSystem=255, srcComponent=190)
    fs = [M.MAVLink_command_long_message(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0).pack(enc),
          M.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(enc)]
    unknown = next(i for i in range(256) if i not in M.mavlink_map)
    body = b"".join(fs)
    junk = bytes([0xFE, len(body) - 2, 0, 255, 190, unknown])  # frame length: all of it
    b = _snapshot(tr)
    got = tr.parse_datagram(junk + body)
    assert [bytes(m.get_msgbuf()) for m in got] == fs
    d = _delta(tr, b)
    assert d["rx_unknown_msgid"] == 1 and d["rx_junk_bytes"] == len(junk)
    _accounted(d)


def test_crafted_headers_cost_at_most_the_frame_budgets(tr):
    # a header claiming a 255-byte HEARTBEAT every 10 bytes: pymavlink decoded
    # each one (0.15 s for 64 KB); here at most max_frames_datagram CRC checks
    # per datagram and max_frames per poll, counted
    crafted = bytes([0xFD, 0xFF, 0, 0, 0, 255, 190, 0, 0, 0]) * 6500
    b = _snapshot(tr)
    assert tr.parse_datagram(crafted) == []
    d = _delta(tr, b)
    assert d["rx_frame_budget_cuts"] == 1
    assert d["rx_bad_crc"] + d["rx_unknown_msgid"] == tr.max_frames_datagram
    _accounted(d)
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 1 << 20)
    for _ in range(10):
        s.sendto(crafted[:1400], tr.address)
    s.close()
    time.sleep(0.05)
    b = _snapshot(tr)
    tr.receive(0.0)
    d = _delta(tr, b)
    per = tr.max_frames_datagram
    assert d["rx_bad_crc"] + d["rx_unknown_msgid"] == tr.max_frames  # the poll's budget
    assert d["rx_datagrams"] == tr.max_frames // per and d["rx_frame_budget_cuts"] == \
        tr.max_frames // per
    assert d["rx_limited_polls"] == 1
    for _ in range(4):
        tr.receive(1.0)  # the rest is read by the next polls
    assert tr.stats["rx_datagrams"] - b["rx_datagrams"] == 10


# ---------------------------------------------------------------------- handlers
class Rig:
    """A LinkService with every service, its sends captured (no station socket)."""

    def __init__(self):
        cfg = dataclasses.replace(load_link_config(), bind_host="127.0.0.1", bind_port=0,
                                  endpoints=())
        self.v = FakeVehicle(auto_complete=True)
        self.v.set_state(alt=1000.0, airspeed=100.0)
        self.svc = LinkService(self.v, cfg, 0.0)
        self.sent: list = []
        self.svc.transport.send = lambda msg, to=None: self.sent.append((msg, to))
        self.enc = M.MAVLink(None, srcSystem=255, srcComponent=190)
        self.t = 0.0

    def feed(self, msg) -> list:
        """msg through pack, the transport's framing and the dispatch; what was sent back."""
        self.sent.clear()
        for m in self.svc.transport.parse_datagram(msg.pack(self.enc), GCS):
            self.svc._dispatch(m, GCS, self.t)
        self.t += 0.02
        self.svc.commands.poll(self.t)
        return [m for m, _ in self.sent]


@pytest.fixture(scope="module")
def rig():
    r = Rig()
    yield r
    r.svc.close()


def _kinds(out):
    return [m.get_type() for m in out]


def test_the_handled_commands_drawn_are_the_vehicles(rig):
    assert sorted(HANDLED) == sorted(rig.svc.commands._table)


@SETTINGS
@given(msg=messages())
def test_every_message_with_nonsense_fields_is_handled_without_a_service_error(rig, msg):
    out = rig.feed(msg)
    assert rig.svc.stats()["service_errors"] == 0, rig.svc.last_service_error
    if msg.get_type() in ("COMMAND_LONG", "COMMAND_INT") and msg.target_system in (0, 1) \
            and msg.target_component in (0, 1):
        acks = [m for m in out if m.get_type() == "COMMAND_ACK"]
        assert len(acks) == 1 and acks[0].command == msg.command  # exactly one answer
        if acks[0].result in (M.MAV_RESULT_DENIED,):
            assert "STATUSTEXT" in _kinds(out)  # with the reason


#: (command, index of a parameter that must be finite, the other parameters)
FINITE_NEEDED = [
    (M.MAV_CMD_COMPONENT_ARM_DISARM, 0, (1, 0, 0, 0, 0, 0, 0)),
    (M.MAV_CMD_DO_CHANGE_ALTITUDE, 0, (1500, M.MAV_FRAME_GLOBAL_RELATIVE_ALT, 0, 0, 0, 0, 0)),
    (M.MAV_CMD_DO_CHANGE_SPEED, 1, (0, 120, -1, 0, 0, 0, 0)),
    (M.MAV_CMD_DO_SET_MODE, 1, (1, 4, 4, 0, 0, 0, 0)),
    (M.MAV_CMD_REQUEST_MESSAGE, 0, (M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0)),
    (M.MAV_CMD_SET_MESSAGE_INTERVAL, 1, (M.MAVLINK_MSG_ID_ATTITUDE, 100000, 0, 0, 0, 0, 0)),
    (M.MAV_CMD_DO_FLIGHTTERMINATION, 0, (1, 0, 0, 0, 0, 0, 0)),
    (M.MAV_CMD_DO_REPOSITION, 6, (-1, 0, 0, 0, math.nan, math.nan, 1500)),
]


@pytest.mark.parametrize("cmd,k,params,bad", [
    (c, k, p, bad) for c, k, p in FINITE_NEEDED for bad in (math.nan, math.inf, -math.inf)
    # NaN is DO_REPOSITION's "not given" (then: hold; the next test)
    if not (c == M.MAV_CMD_DO_REPOSITION and math.isnan(bad))])
def test_a_non_finite_parameter_is_denied_with_a_reason(rig, cmd, k, params, bad):
    p = list(params)
    good = rig.feed(M.MAVLink_command_long_message(1, 1, cmd, 0, *p))
    assert [m.result for m in good if m.get_type() == "COMMAND_ACK"] != [M.MAV_RESULT_DENIED]
    p[k] = bad
    out = rig.feed(M.MAVLink_command_long_message(1, 1, cmd, 0, *p))
    acks = [m for m in out if m.get_type() == "COMMAND_ACK"]
    assert [(a.command, a.result) for a in acks] == [(cmd, M.MAV_RESULT_DENIED)]
    texts = [m.text for m in out if m.get_type() == "STATUSTEXT"]
    name = M.enums["MAV_CMD"][cmd].name.removeprefix("MAV_CMD_")
    assert texts and texts[0].startswith(f"{name}: ")  # the reason, naming the command


def test_reposition_nan_is_unset_and_infinity_nonsense(rig):
    rig.v.set_state(alt=1000.0, airspeed=100.0, mode=1)  # armed, flying the mission
    out = rig.feed(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_DO_REPOSITION, 0, -1, 0, 0, 0,
                                                  math.nan, math.nan, math.nan))
    assert [m.result for m in out if m.get_type() == "COMMAND_ACK"] == [M.MAV_RESULT_ACCEPTED]
    assert rig.v.requests[-1] == ("set_mode", {"mode": 2})  # hold
    for k in (4, 5):
        p = [-1, 0, 0, 0, math.nan, math.nan, math.nan]
        p[k] = math.inf
        out = rig.feed(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_DO_REPOSITION, 0, *p))
        assert [m.result for m in out if m.get_type() == "COMMAND_ACK"] == [M.MAV_RESULT_DENIED]


def test_unknown_command_and_out_of_range_enums(rig):
    out = rig.feed(M.MAVLink_command_long_message(1, 1, 65000, 0, 0, 0, 0, 0, 0, 0, 0))
    assert [(m.command, m.result) for m in out if m.get_type() == "COMMAND_ACK"] == \
        [(65000, M.MAV_RESULT_UNSUPPORTED)]
    # a frame that is no MAV_FRAME, a PX4 main mode that does not exist
    for p in ((1500, 200, 0, 0, 0, 0, 0),):
        out = rig.feed(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_DO_CHANGE_ALTITUDE, 0,
                                                      *p))
        assert [m.result for m in out if m.get_type() == "COMMAND_ACK"] == [M.MAV_RESULT_DENIED]
    out = rig.feed(M.MAVLink_set_mode_message(1, 1, 0xFF << 16))
    assert [m.result for m in out if m.get_type() == "COMMAND_ACK"] == [M.MAV_RESULT_DENIED]
    assert "STATUSTEXT" in _kinds(out)


@SETTINGS
@given(value=any_float, ptype=st.sampled_from([0, M.MAV_PARAM_TYPE_REAL32]))
def test_param_set_takes_only_finite_values_in_range(rig, value, ptype):
    n0 = len(rig.v.requests)
    out = rig.feed(M.MAVLink_param_set_message(1, 1, b"NAV_STALE_S", value, ptype))
    vals = [m for m in out if m.get_type() == "PARAM_VALUE"]
    if len(rig.v.requests) > n0:
        kind, args = rig.v.requests[-1]
        assert kind == "set_param" and math.isfinite(args["value"])
        assert 0.005 <= args["value"] <= 0.2  # config/params.yaml's range
    else:
        assert not (math.isfinite(value) and 0.005 <= value <= 0.2)
        assert len(vals) == 1 and math.isfinite(vals[0].param_value)  # the value in force
        assert "STATUSTEXT" in _kinds(out)


@SETTINGS
@given(x=any_float, y=any_float)
def test_float_mission_item_positions_never_break_the_service(rig, x, y):
    rig.feed(M.MAVLink_mission_count_message(1, 1, 1, 0))
    out = rig.feed(M.MAVLink_mission_item_message(1, 1, 0, 3, 16, 0, 1, 0, 0, 0, math.nan, x, y,
                                                  1000.0, 0))
    assert rig.svc.stats()["service_errors"] == 0, rig.svc.last_service_error
    acks = [m for m in out if m.get_type() == "MISSION_ACK"]
    assert len(acks) == 1
    if not (math.isfinite(x) and math.isfinite(y) and abs(x) <= 90 and abs(y) <= 180):
        assert acks[0].type != M.MAV_MISSION_ACCEPTED


# ---------------------------------------------------------------------- spoofed ids
def test_our_own_system_id_is_refused_whoever_sends_it():
    r = Rig()
    try:
        own = M.MAVLink(None, srcSystem=1, srcComponent=190)  # our system, another component
        me = M.MAVLink(None, srcSystem=1, srcComponent=1)  # our system and component
        arm = M.MAVLink_command_long_message(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0,
                                             0, 0, 0)
        hb = M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3)
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        addr = ("127.0.0.1", r.svc.address[1])
        for enc in (own, me):
            s.sendto(hb.pack(enc), addr)
            s.sendto(arm.pack(enc), addr)
        # our own frame from our own socket: looped back (an endpoint that is us)
        r.svc.transport.sock.sendto(hb.pack(me), addr)
        r.svc.poll(1.0)
        st_ = r.svc.stats()
        assert st_["rx_spoofed_sysid"] == 4 and st_["rx_looped_back"] == 1
        assert st_["cmd_commands"] == 0 and r.v.requests == []
        assert r.svc.transport.peers == {} and r.svc.last_gcs_heartbeat_t == -math.inf
        s.close()
    finally:
        r.svc.close()


# ---------------------------------------------------------------------- telemetry
def test_counters_are_in_named_value_int_and_sys_status():
    r = Rig()
    try:
        for d in hostile_datagrams(3, 300):
            r.svc.transport.parse_datagram(d, GCS)
        r.sent.clear()
        r.svc.poll(0.0)  # every stream due at the first poll
        st_ = r.svc.stats()
        rows = {m.name: m.value for m, _ in r.sent if m.get_type() == "NAMED_VALUE_INT"}
        assert set(rows) == {"HEALTH"} | {n for n, _ in COUNTER_ROWS}
        for name, keys in COUNTER_ROWS:
            assert rows[name] == sum(st_[k] for k in keys), name
        assert rows["LNK_BADCRC"] > 0 and rows["LNK_SPOOF"] > 0 and rows["LNK_TRUNC"] > 0
        (ss,) = [m for m, _ in r.sent if m.get_type() == "SYS_STATUS"]
        bad = st_["rx_bad_crc"] + st_["rx_truncated"] + sum(st_[k] for k in REJECT_KEYS)
        assert ss.errors_comm == min(65535, bad)
        assert ss.drop_rate_comm == int(10000 * bad / (bad + st_["rx_msgs"]))
    finally:
        r.svc.close()


# ---------------------------------------------------------------------- flood
def test_a_flood_is_read_in_bounded_polls_and_the_link_recovers():
    """5000 hostile datagrams/s for 1.5 s from another process; the link polled
    at 50 Hz. Each poll's work stays within its bounds; afterwards a station's
    command is answered."""
    r = Rig()
    tr = r.svc.transport
    r.sent.clear()
    try:
        with Flood(r.svc.address, rate_pps=5000, duration_s=1.5, seed=1) as f:
            t_end = time.monotonic() + 1.6
            k = 0
            while time.monotonic() < t_end:
                b = dict(tr.stats)
                r.svc.poll(k * 0.02)
                d = {key: tr.stats[key] - b[key] for key in tr.stats}
                assert d["rx_datagrams"] + d["rx_rate_limited"] <= tr.max_datagrams
                assert d["rx_frames"] + d["rx_bad_crc"] + d["rx_unknown_msgid"] <= tr.max_frames
                assert d["rx_msgs"] <= tr.max_msgs
                k += 1
                time.sleep(0.02)
        assert f.sent > 5000
        while True:  # drain what the socket still holds
            b = tr.stats["rx_datagrams"]
            r.svc.poll(k * 0.02)
            k += 1
            if tr.stats["rx_datagrams"] == b:
                break
        st_ = r.svc.stats()
        assert st_["service_errors"] == 0
        assert st_["rx_limited_polls"] > 0 and st_["rx_datagrams"] <= f.sent
        assert st_["rx_bad_crc"] > 0 and st_["rx_spoofed_sysid"] > 0
        # one flooding address: what it sends beyond its rate is dropped unread
        rl = tr.rate_limit
        assert st_["rx_datagrams"] <= rl.burst + rl.datagrams_per_s * k * 0.02
        assert st_["rx_rate_limited"] > f.sent / 2  # (the kernel dropped what overflowed)
        assert st_["rx_datagrams"] + st_["rx_rate_limited"] <= f.sent
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        r.sent.clear()
        enc = M.MAVLink(None, srcSystem=255, srcComponent=190)
        s.sendto(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0,
                                                M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0,
                                                0, 0).pack(enc), ("127.0.0.1", r.svc.address[1]))
        time.sleep(0.05)
        r.svc.poll(k * 0.02)
        station = s.getsockname()
        s.close()
        acks = [(m, to) for m, to in r.sent if m.get_type() == "COMMAND_ACK"]
        assert [(m.command, m.result, to) for m, to in acks] == \
            [(M.MAV_CMD_REQUEST_MESSAGE, M.MAV_RESULT_ACCEPTED, station)]
    finally:
        r.svc.close()



def test_a_flooding_address_is_rate_limited_and_another_station_served():
    r = Rig()
    tr = r.svc.transport
    rl = tr.rate_limit
    try:
        a = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        b = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        a.bind(("127.0.0.1", 0))
        b.bind(("127.0.0.1", 0))
        a.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 1 << 20)
        addr = ("127.0.0.1", r.svc.address[1])
        enc = M.MAVLink(None, srcSystem=255, srcComponent=190)
        junk = bytes(range(200))  # no frame: what a noisy radio or a fuzzer sends
        n = 60  # 2 n + 1 datagrams: within the socket buffer
        for _ in range(n):
            a.sendto(junk, addr)
        b.sendto(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0,
                                                M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0,
                                                0, 0).pack(enc), addr)
        for _ in range(n):
            a.sendto(junk, addr)
        time.sleep(0.05)
        r.sent.clear()
        r.svc.poll(0.0)
        r.svc.poll(0.0)  # the rest of A's (the first poll read max_datagrams_per_poll)
        st_ = r.svc.stats()
        # the token bucket: a burst from A, the rest dropped unread; B's command answered
        assert st_["rx_datagrams"] == rl.burst + 1
        assert st_["rx_rate_limited"] == 2 * n - rl.burst
        assert [(m.command, to) for m, to in r.sent if m.get_type() == "COMMAND_ACK"] == \
            [(M.MAV_CMD_REQUEST_MESSAGE, b.getsockname())]
        # refilled at datagrams_per_s of HAL time
        for _ in range(100):
            a.sendto(junk, addr)
        time.sleep(0.05)
        r.svc.poll(0.25)
        st2 = r.svc.stats()
        assert st2["rx_datagrams"] - st_["rx_datagrams"] == int(0.25 * rl.datagrams_per_s)
        a.close()
        b.close()
    finally:
        r.svc.close()


def test_the_peer_table_is_bounded():
    r = Rig()
    tr = r.svc.transport
    try:
        enc = M.MAVLink(None, srcSystem=255, srcComponent=190)
        hb = M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0,
                                         3).pack(enc)
        socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(tr.max_peers + 4)]
        for s in socks:
            s.sendto(hb, ("127.0.0.1", r.svc.address[1]))
        time.sleep(0.05)
        r.svc.poll(0.0)  # stops at max_msgs_per_poll (8) heartbeats
        r.svc.poll(0.02)
        assert len(tr.peers) == tr.max_peers and tr.stats["peers_refused"] == 4
        for s in socks:
            s.close()
    finally:
        r.svc.close()
