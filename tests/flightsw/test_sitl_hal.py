"""SITL binding against a server thread and a real server process (fake simulator)."""

from __future__ import annotations

import dataclasses
import os
import re
import signal
import socket
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest

from flightsw.executive import Executive, load_executive_config
from flightsw.hal.config import load_sitl_config
from flightsw.hal.inproc import InprocHal
from flightsw.hal.sitl import SitlHal
from sim.serve import FakeSimulator, SimServer
from src_common import wire
from src_common.state import NAV_T, NAV_X
from src_common.wire import ByeReason, Mode, MsgType

ROOT = Path(__file__).resolve().parents[2]
U = np.array([0.01, 0.05, 0.05, 0.0, 0.5])


def fast_cfg(**kw):
    # Short timeouts keep the fault tests quick; never asserted on as timing.
    base = dict(timeout_s=0.02, max_timeouts=5, connect_timeout_s=5.0,
                reconnect_interval_s=0.05)
    base.update(kw)
    return dataclasses.replace(load_sitl_config(), **base)


class LossySocket:
    """Wraps the server socket; drops the STATE replies whose seq is listed."""

    def __init__(self, sock, drop_seqs):
        self.sock = sock
        self.drop = set(drop_seqs)
        self.dropped = 0

    def sendto(self, data, addr):
        if data[5] == MsgType.STATE:
            seq = int.from_bytes(bytes(data[12:16]), "little")
            if seq in self.drop:
                self.drop.discard(seq)
                self.dropped += 1
                return len(data)
        return self.sock.sendto(data, addr)

    def __getattr__(self, name):
        return getattr(self.sock, name)


class ServerThread:
    def __init__(self, mode=Mode.LOCKSTEP, drop=(), speed=1.0, sim=None):
        self.raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.raw.bind(("127.0.0.1", 0))
        self.port = self.raw.getsockname()[1]
        self.sock = LossySocket(self.raw, drop)
        self.sim = sim or FakeSimulator(dt=0.01)
        self.srv = SimServer(self.sim, self.sock, mode, speed=speed, log=lambda m: None)
        self.thread = threading.Thread(target=self.srv.serve, kwargs={"max_wall_s": 30.0},
                                       daemon=True)

    def __enter__(self):
        self.thread.start()
        return self

    def __exit__(self, *exc):
        self.srv.stop()
        self.thread.join(5.0)
        self.raw.close()


def fly(hal, n, u=U):
    hal.arm()
    for k in range(1, n + 1):
        hal.write_actuators(u)
        hal.sleep_until(k * 0.01)


def test_lockstep_matches_in_process_bit_for_bit():
    with ServerThread() as st:
        hal = SitlHal(fast_cfg(), port=st.port)
        try:
            w = hal.connect()
            assert w.mode == Mode.LOCKSTEP and w.dt == 0.01
            fly(hal, 100)
            nav_sitl = hal.read_nav().copy()
            assert hal.time_s() == pytest.approx(1.0)
            assert hal.nav_valid()
        finally:
            hal.close()
        assert st.srv.steps == 100
    ref = InprocHal(FakeSimulator(dt=0.01), limits=hal.limits)
    fly(ref, 100)
    assert np.array_equal(ref.read_nav(), nav_sitl)
    assert nav_sitl[NAV_T] == pytest.approx(1.0)


def test_datagrams_not_from_the_simulator_or_malformed_are_dropped_and_counted():
    """A forged STATE (right session, the very seq awaited, nonsense nav) from
    another socket, junk and a truncated STATE: none is flown, each counted;
    the flight is bit-identical to one without them."""
    with ServerThread() as st:
        hal = SitlHal(fast_cfg(), port=st.port)
        other = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            hal.connect()
            fly(hal, 10)
            forged = wire.VectorPacket(MsgType.STATE)
            forged.vec[:] = 1e6
            forged.stamp(hal.session, hal._seq + 1, 0.11)
            other.sendto(forged.buf, hal.sock.getsockname())
            other.sendto(os.urandom(40), hal.sock.getsockname())
            other.sendto(bytes(forged.buf[:30]), hal.sock.getsockname())
            hal.write_actuators(U)
            hal.sleep_until(0.11)
            assert hal.foreign == 3
            assert np.all(np.abs(hal.read_nav()[NAV_X]) < 1e5)
            for k in range(12, 21):
                hal.write_actuators(U)
                hal.sleep_until(k * 0.01)
            nav = hal.read_nav().copy()
        finally:
            other.close()
            hal.close()
    ref = InprocHal(FakeSimulator(dt=0.01), limits=hal.limits)
    fly(ref, 20)
    assert np.array_equal(ref.read_nav(), nav)


def test_lost_state_is_resent_without_double_step():
    with ServerThread(drop=(5, 6, 40)) as st:
        hal = SitlHal(fast_cfg(timeout_s=0.1), port=st.port)
        try:
            hal.connect()
            fly(hal, 50)
            # every dropped STATE was resent for; a reply merely late on a loaded
            # machine causes one more resend, and every resend is answered from
            # the server's cache, never by stepping again
            assert st.sock.dropped == 3
            assert hal.resends >= 3
            assert st.srv.duplicates == hal.resends
            assert st.srv.steps == 50  # every seq stepped exactly once
            assert hal.link_ok and hal.failsafe_count == 0
            assert hal.time_s() == pytest.approx(0.5)
        finally:
            hal.close()


def test_reset_by_another_client_is_detected():
    with ServerThread() as st:
        hal = SitlHal(fast_cfg(), port=st.port)
        other = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        other.bind(("127.0.0.1", 0))
        try:
            hal.connect()
            fly(hal, 30)
            assert hal.reset_count == 0
            other.sendto(wire.encode_reset(0), ("127.0.0.1", st.port))
            # The server resyncs us on our next ACTUATORS (new session).
            hal.write_actuators(U)
            hal.sleep_until(0.31)
            assert hal.reset_count == 1
            assert hal.time_s() == 0.0 and hal.read_nav()[NAV_T] == 0.0
            hal.sleep_until(0.01)
            assert hal.time_s() == pytest.approx(0.01)
        finally:
            other.close()
            hal.close()


def test_executive_reinitialises_on_sim_reset():
    with ServerThread() as st:
        hal = SitlHal(fast_cfg(), port=st.port)
        hal.connect()
        exe = Executive(hal, load_executive_config())
        resets = []
        seen = []
        for name in exe.tasks:
            exe.bind(name, lambda t: None, reset=lambda n=name: resets.append(n))

        def out(t):
            seen.append(t)
            if len(seen) == 20:
                hal.reset_sim(seed=3)
            hal.write_actuators(U)

        exe.bind("actuator_output", out)
        hal.arm()
        stats = exe.run(max_ticks=40)
        hal.close()
    assert stats["resets"] == 1 and "controller" in resets
    assert seen[19] == pytest.approx(0.19) and seen[20] == 0.0
    assert st.sim.seed == 3


def test_realtime_mode_streams_state():
    with ServerThread(mode=Mode.REALTIME, speed=5.0) as st:
        hal = SitlHal(fast_cfg(mode="realtime", timeout_s=0.05, max_timeouts=20),
                      port=st.port)
        try:
            w = hal.connect()
            assert w.mode == Mode.REALTIME and w.speed == 5.0
            assert not hal.lockstep
            hal.arm()
            t0 = hal.time_s()
            got = 0
            for k in range(1, 21):
                hal.write_actuators(U)
                hal.sleep_until(t0 + 0.02 * k)
                got += hal.nav_valid()
            assert got > 0 and hal.read_nav()[NAV_T] > 0.0
            assert hal.link_ok
            assert st.srv.last_seq > 0  # our commands reached the server
            for _ in range(200):  # bounded: until a STATE shows them acting
                if np.allclose(hal.read_nav()[20:25], U):
                    break
                hal.write_actuators(U)
                hal.sleep_until(hal.time_s() + 0.02)
            assert np.allclose(hal.read_nav()[20:25], U)
        finally:
            hal.close()
        assert st.srv.steps > 0


def start_server_process(*extra):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    p = subprocess.Popen([sys.executable, "-m", "sim.serve", "--fake", "--port", "0",
                          "--idle-exit", "20", *extra],
                         stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
                         cwd=ROOT, env=env)
    line = p.stdout.readline()
    m = re.search(r"listening 127\.0\.0\.1:(\d+)", line)
    if m is None:
        p.kill()
        p.wait(5)
        pytest.fail(f"server did not start: {line!r}")
    return p, int(m.group(1))


def test_killed_simulator_process_detected_outputs_failsafe():
    proc, port = start_server_process()
    try:
        hal = SitlHal(fast_cfg(), port=port)
        hal.connect()
        exe = Executive(hal, load_executive_config())
        for name in exe.tasks:
            exe.bind(name, lambda t: None)
        ticks = []

        def out(t):
            ticks.append(t)
            if len(ticks) == 50:
                proc.send_signal(signal.SIGKILL)
                proc.wait(5)
            hal.write_actuators(U)

        exe.bind("actuator_output", out)
        hal.arm()
        stats = exe.run(max_ticks=80)
        assert not hal.link_ok and hal.link_losses == 1
        assert hal.failsafe_reason.startswith("sim link lost")
        assert np.array_equal(hal.outputs, hal.limits.failsafe)
        assert not hal.nav_valid()
        # The executive kept ticking on the fallback clock.
        assert stats["ticks"] == 80
        hal.close()
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.wait(5)


def test_server_shutdown_says_bye_and_reconnect_is_a_reset():
    proc, port = start_server_process()
    proc2 = None
    try:
        hal = SitlHal(fast_cfg(), port=port)
        hal.connect()
        fly(hal, 10)
        proc.send_signal(signal.SIGTERM)
        proc.wait(5)
        for k in range(11, 200):  # bounded; BYE arrives on the next exchange
            hal.write_actuators(U)
            hal.sleep_until(k * 0.01)
            if not hal.link_ok:
                break
        assert hal.last_bye == ByeReason.SHUTDOWN and not hal.link_ok
        assert hal.in_failsafe
        # A new server on the same port: the HAL reconnects; that is a reset.
        proc2, _ = start_server_process_on(port)
        t = hal.time_s()
        for _ in range(400):  # bounded wall time: reconnect_interval 0.05 s
            t += 0.01
            hal.sleep_until(t)
            if hal.link_ok:
                break
        assert hal.link_ok and hal.reset_count == 1
        assert hal.in_failsafe  # stays latched until re-armed
        hal.arm()
        hal.write_actuators(U)
        hal.sleep_until(hal.time_s() + 0.01)
        assert np.allclose(hal.read_nav()[NAV_X][3], 0.5)  # the fake's U after one step
        hal.close()
    finally:
        for p in (proc, proc2):
            if p is not None and p.poll() is None:
                p.kill()
                p.wait(5)


def start_server_process_on(port):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    p = subprocess.Popen([sys.executable, "-m", "sim.serve", "--fake", "--port", str(port),
                          "--idle-exit", "20"],
                         stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
                         cwd=ROOT, env=env)
    assert "listening" in p.stdout.readline()
    return p, port


def test_connect_times_out_without_server():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]  # bound, silent: nobody answers
    hal = SitlHal(fast_cfg(connect_timeout_s=0.2), port=port)
    try:
        with pytest.raises(Exception, match="no WELCOME"):
            hal.connect()
        assert hal.in_failsafe
    finally:
        hal.close()
        s.close()


def test_inproc_hal_detects_external_reset():
    sim = FakeSimulator(dt=0.01)
    hal = InprocHal(sim)
    fly(hal, 10)
    sim.reset()
    hal.sleep_until(0.01)
    assert hal.reset_count == 1


def test_real_model_over_sitl_matches_inproc():
    import sim.model as model

    sim_a = model.Simulator("default", dt=0.01)
    u_trim = sim_a.default_trim().u0.copy()
    # compile the model's step first (as `sim serve` does before it listens): a
    # cold numba cache takes seconds, longer than the client's link timeout
    sim_a.step(u_trim)
    sim_a.reset()
    with ServerThread(sim=sim_a) as st:
        hal = SitlHal(fast_cfg(timeout_s=0.5), port=st.port)
        try:
            hal.connect()
            fly(hal, 50, u=u_trim)
            nav_sitl = hal.read_nav().copy()
        finally:
            hal.close()
    ref = InprocHal(model.Simulator("default", dt=0.01), limits=hal.limits)
    fly(ref, 50, u=u_trim)
    assert np.array_equal(ref.read_nav(), nav_sitl)  # float64 on the wire: bit-exact
    assert nav_sitl[NAV_T] == pytest.approx(0.5)


def test_python_m_sim_serve_with_the_model():
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    p = subprocess.Popen([sys.executable, "-m", "sim", "serve", "--port", "0", "--lockstep",
                          "--idle-exit", "20", "--seed", "1"],
                         stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
                         cwd=ROOT, env=env)
    try:
        m = re.search(r"listening 127\.0\.0\.1:(\d+)", p.stdout.readline())
        assert m is not None
        hal = SitlHal(fast_cfg(timeout_s=0.5, connect_timeout_s=30.0), port=int(m.group(1)))
        hal.connect()
        fly(hal, 10, u=np.array([0.0, 0.16, 0.16, 0.0, 0.58]))
        assert hal.time_s() == pytest.approx(0.1) and hal.nav_valid()
        assert hal.read_nav()[NAV_X][2] < -4000.0  # default start: level at 5000 m
        hal.close()
    finally:
        p.terminate()
        p.wait(10)
