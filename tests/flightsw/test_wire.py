"""SITL wire protocol: encode/decode, and the server's sequence handling."""

from __future__ import annotations

import socket

import numpy as np
import pytest

from sim.serve import FakeSimulator, SimServer
from src_common import wire
from src_common.state import N_ACT, N_NAV
from src_common.wire import ByeReason, Header, Mode, MsgType, VectorPacket, WireError


def test_header_layout_is_fixed():
    assert wire.HEADER_SIZE == 24
    assert wire.SIZE[MsgType.ACTUATORS] == 24 + 8 * N_ACT
    assert wire.SIZE[MsgType.STATE] == 24 + 8 * N_NAV
    data = wire.encode_bye(0x01020304, ByeReason.SHUTDOWN, 1.5)
    assert data[:4] == b"SRCW" and data[4] == wire.VERSION and data[5] == MsgType.BYE
    assert data[8:12] == bytes([4, 3, 2, 1])  # little-endian session


def test_vector_roundtrip_is_bit_exact():
    rng = np.random.default_rng(1)
    u = rng.normal(size=N_ACT) * 0.3
    pkt = VectorPacket(MsgType.ACTUATORS)
    pkt.vec[:] = u
    pkt.stamp(session=77, seq=0xFFFFFFFF, t=12.345)
    hdr = wire.unpack_header(bytes(pkt.buf), len(pkt.buf), Header())
    assert (hdr.type, hdr.session, hdr.seq, hdr.t) == (MsgType.ACTUATORS, 77, 0xFFFFFFFF, 12.345)
    out = np.zeros(N_ACT)
    wire.unpack_vector_into(bytes(pkt.buf), out)
    assert np.array_equal(out, u)  # float64: no quantisation
    nav = rng.normal(size=N_NAV)
    st = VectorPacket(MsgType.STATE)
    st.vec[:] = nav
    st.stamp(1, 2, 3.0)
    back = np.zeros(N_NAV)
    wire.unpack_vector_into(st.buf, back)
    assert np.array_equal(back, nav)


def test_welcome_reset_roundtrip():
    data = wire.encode_welcome(9, 2.5, Mode.REALTIME, 0.01, 4.0)
    hdr = wire.unpack_header(data, len(data), Header())
    w = wire.decode_welcome(data, hdr)
    assert (w.session, w.t, w.mode, w.dt, w.speed, w.n_act, w.n_nav) == (
        9, 2.5, Mode.REALTIME, 0.01, 4.0, N_ACT, N_NAV)
    r = wire.encode_reset(9, seed=42)
    hdr = wire.unpack_header(r, len(r), Header())
    assert wire.decode_body(r, hdr.type) == (42, wire.RESET_SEED_GIVEN)


@pytest.mark.parametrize("mangle, reason", [
    (lambda d: b"XXXX" + d[4:], ByeReason.BAD_MESSAGE),
    (lambda d: d[:4] + bytes([wire.VERSION + 1]) + d[5:], ByeReason.VERSION_MISMATCH),
    (lambda d: d[:5] + bytes([99]) + d[6:], ByeReason.BAD_MESSAGE),
    (lambda d: d[:-1], ByeReason.BAD_MESSAGE),
    (lambda d: d + b"\0", ByeReason.BAD_MESSAGE),
    (lambda d: d[:10], ByeReason.BAD_MESSAGE),
])
def test_bad_datagrams_rejected(mangle, reason):
    bad = mangle(wire.encode_hello())
    with pytest.raises(WireError) as ei:
        wire.unpack_header(bad, len(bad), Header())
    assert ei.value.reason == reason


class RecordingSocket:
    """Stands in for the server's socket: records what it sends."""

    def __init__(self):
        self.sent: list[tuple[bytes, tuple]] = []

    def sendto(self, data, addr):
        self.sent.append((bytes(data), addr))

    def types(self):
        return [d[5] for d, _ in self.sent]


CLIENT = ("127.0.0.1", 50000)


def serve_fake():
    sim = FakeSimulator(dt=0.01)
    sock = RecordingSocket()
    srv = SimServer(sim, sock, Mode.LOCKSTEP, log=lambda m: None)
    return sim, sock, srv


def send(srv, data, addr=CLIENT):
    srv.handle(data, len(data), addr)


def actuators(session, seq, u):
    pkt = VectorPacket(MsgType.ACTUATORS)
    pkt.vec[:] = u
    pkt.stamp(session, seq, 0.0)
    return bytes(pkt.buf)


def test_server_steps_once_per_seq_and_answers_duplicates_from_cache():
    sim, sock, srv = serve_fake()
    send(srv, wire.encode_hello())
    assert sock.types() == [MsgType.WELCOME, MsgType.STATE]
    s = srv.session
    u = np.array([0.0, 0.1, 0.1, 0.0, 0.5])
    send(srv, actuators(s, 1, u))
    send(srv, actuators(s, 2, u))
    assert sim.steps == 2
    reply2 = sock.sent[-1][0]
    send(srv, actuators(s, 2, u))  # the reply was lost, the client resends
    assert sim.steps == 2 and srv.duplicates == 1
    assert sock.sent[-1][0] == reply2  # the very same STATE, not a new step
    send(srv, actuators(s, 1, u))  # a reordered older datagram
    assert sim.steps == 2 and srv.stale == 1
    hdr = wire.unpack_header(reply2, len(reply2), Header())
    assert hdr.seq == 2 and hdr.t == pytest.approx(0.02)


def test_server_resyncs_a_client_of_another_session():
    sim, sock, srv = serve_fake()
    send(srv, wire.encode_hello())
    send(srv, actuators(srv.session ^ 1, 5, np.zeros(N_ACT)))
    assert sim.steps == 0 and srv.resyncs == 1
    assert sock.types()[-2:] == [MsgType.WELCOME, MsgType.STATE]


def test_server_reset_new_session_and_seed():
    sim, sock, srv = serve_fake()
    send(srv, wire.encode_hello())
    s0 = srv.session
    send(srv, actuators(s0, 1, np.zeros(N_ACT)))
    send(srv, wire.encode_reset(s0, seed=7))
    assert srv.session != s0 and sim.t == 0.0 and sim.seed == 7
    d = sock.sent[-2][0]
    assert d[5] == MsgType.WELCOME
    assert wire.unpack_header(d, len(d), Header()).session == srv.session


def test_server_rejects_mismatched_vector_sizes_and_versions():
    sim, sock, srv = serve_fake()
    bad = wire.encode(MsgType.HELLO, 0, 0, 0.0, N_ACT, N_NAV + 1, 0)
    send(srv, bad)
    assert sock.types() == [MsgType.BYE]
    old = bytearray(wire.encode_hello())
    old[4] = 0
    send(srv, bytes(old))
    d = sock.sent[-1][0]
    assert wire.decode_body(d, MsgType.BYE)[0] == ByeReason.VERSION_MISMATCH
    send(srv, b"garbage")
    assert len(sock.sent) == 2 and srv.bad == 2  # garbage is not answered


def test_server_reports_sim_fault_and_waits_for_reset():
    sim, sock, srv = serve_fake()

    def boom(u):
        raise FloatingPointError("diverged")

    sim.step = boom
    send(srv, wire.encode_hello())
    send(srv, actuators(srv.session, 1, np.zeros(N_ACT)))
    d = sock.sent[-1][0]
    assert d[5] == MsgType.BYE and wire.decode_body(d, MsgType.BYE)[0] == ByeReason.SIM_FAULT
    assert srv.faulted
    send(srv, wire.encode_reset(srv.session))
    assert not srv.faulted


def test_real_socket_roundtrip_on_loopback():
    # Bound, connected sockets on 127.0.0.1: the server answers HELLO.
    s_srv = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s_srv.bind(("127.0.0.1", 0))
    s_cli = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s_cli.bind(("127.0.0.1", 0))
    s_cli.settimeout(2.0)
    try:
        srv = SimServer(FakeSimulator(), s_srv, log=lambda m: None)
        s_cli.sendto(wire.encode_hello(), s_srv.getsockname())
        data, addr = s_srv.recvfrom(wire.MAX_SIZE)
        srv.handle(data, len(data), addr)
        reply, _ = s_cli.recvfrom(wire.MAX_SIZE)
        assert reply[5] == MsgType.WELCOME
    finally:
        s_srv.close()
        s_cli.close()
