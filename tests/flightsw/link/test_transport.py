"""The link's UDP transport: per-datagram framing, bounded input, counted drops."""

from __future__ import annotations

import socket

import pytest
from pymavlink.dialects.v20 import common as M

from flightsw.link.transport import UdpTransport


def _client() -> M.MAVLink:
    return M.MAVLink(None, srcSystem=255, srcComponent=190)


def _frames():
    c = _client()
    hb = c.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0).pack(c)
    cl = c.command_long_encode(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0,
                               0).pack(c)
    return hb, cl


@pytest.fixture
def link():
    tr = UdpTransport(("127.0.0.1", 0), [], sysid=1, compid=1, max_datagrams=64,
                      max_bytes=65536, peer_timeout_s=5.0)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(1.0)
    yield tr, sock
    tr.close()
    sock.close()


def test_truncated_frame_does_not_swallow_the_next_datagram(link):
    tr, sock = link
    hb, cl = _frames()
    # the problem is real: one pymavlink stream parser fed both datagrams loses the command
    p = M.MAVLink(None)
    p.robust_parsing = True
    got = (p.parse_buffer(hb[:-4]) or []) + (p.parse_buffer(cl) or [])
    assert "COMMAND_LONG" not in [m.get_type() for m in got]
    # here each datagram is framed on its own
    sock.sendto(hb[:-4], tr.address)
    sock.sendto(cl, tr.address)
    msgs = tr.receive(0.0)
    assert [m.get_type() for m, _ in msgs] == ["COMMAND_LONG"]
    assert msgs[0][0].command == M.MAV_CMD_COMPONENT_ARM_DISARM
    assert msgs[0][1] == sock.getsockname()
    assert tr.stats["rx_truncated"] == 1
    assert tr.stats["rx_datagrams"] == 2


def test_junk_bad_crc_and_valid_frames_in_one_datagram(link):
    tr, sock = link
    hb, cl = _frames()
    bad = bytearray(cl)
    bad[-1] ^= 0x5A  # CRC broken
    # junk with a stray v2 marker announcing a frame longer than the junk
    junk = b"\x00\x11\xfd\x40garbage"
    sock.sendto(junk + bytes(bad) + hb + cl, tr.address)
    msgs = tr.receive(0.0)
    assert [m.get_type() for m, _ in msgs] == ["HEARTBEAT", "COMMAND_LONG"]
    assert tr.stats["rx_bad_crc"] == 1
    assert tr.stats["rx_junk_bytes"] > 0
    # random junk alone: nothing, counted
    sock.sendto(bytes(range(256)) * 3, tr.address)
    sock.sendto(b"", tr.address)
    assert tr.receive(0.1) == []
    assert tr.stats["rx_empty_datagrams"] == 1
    assert tr.stats["rx_datagrams"] == 3


def test_input_is_bounded_per_poll(link):
    tr, sock = link
    tr.max_datagrams = 3
    hb, _ = _frames()
    for _ in range(10):
        sock.sendto(hb, tr.address)
    counts = [len(tr.receive(0.0)) for _ in range(5)]
    assert counts == [3, 3, 3, 1, 0]
    assert tr.stats["rx_limited_polls"] == 3
    # byte bound: one datagram over it still reads one, then stops
    tr.max_datagrams, tr.max_bytes = 64, len(hb)
    for _ in range(3):
        sock.sendto(hb, tr.address)
    assert [len(tr.receive(0.0)) for _ in range(4)] == [1, 1, 1, 0]


def test_send_is_mavlink2_from_our_ids_with_sequence(link):
    tr, sock = link
    hb, _ = _frames()
    sock.sendto(hb, tr.address)
    tr.receive(3.0)  # the station is now a peer
    assert list(tr.peers) == [sock.getsockname()]
    assert tr.peers[sock.getsockname()].sysid == 255
    enc = tr.mav
    for _ in range(3):
        tr.send(enc.heartbeat_encode(M.MAV_TYPE_FIXED_WING, M.MAV_AUTOPILOT_PX4, 0, 0, 0))
    frames = [sock.recvfrom(512)[0] for _ in range(3)]
    assert all(f[0] == 0xFD for f in frames)
    dec = M.MAVLink(None)
    msgs = [dec.decode(bytearray(f)) for f in frames]
    assert [m.get_srcSystem() for m in msgs] == [1, 1, 1]
    assert [m.get_srcComponent() for m in msgs] == [1, 1, 1]
    seqs = [m.get_seq() for m in msgs]
    assert seqs[1] == (seqs[0] + 1) % 256 and seqs[2] == (seqs[1] + 1) % 256
    # not heard for peer_timeout_s: no longer sent to
    tr.expire_peers(3.0 + 5.0)
    assert tr.peers
    tr.expire_peers(3.0 + 5.01)
    assert not tr.peers
    assert tr.stats["peers_expired"] == 1


def test_endpoints_always_sent_to(link):
    tr, sock = link
    ep = UdpTransport(("127.0.0.1", 0), [sock.getsockname()], sysid=7)
    try:
        ep.send(ep.mav.heartbeat_encode(M.MAV_TYPE_FIXED_WING, M.MAV_AUTOPILOT_PX4, 0, 0, 0))
        f = sock.recvfrom(512)[0]
        assert M.MAVLink(None).decode(bytearray(f)).get_srcSystem() == 7
    finally:
        ep.close()
