"""``python -m sim serve``: the simulated airframe as its own process, over UDP.

The server owns one simulator object and speaks the protocol of
:mod:`src_common.wire` (docs/wire.md) on 127.0.0.1 with one flight-software client:

- **lockstep**: each new ACTUATORS datagram steps the simulator exactly one
  ``dt`` and is answered by one STATE carrying the same sequence number. A
  repeated sequence number (the client resending after a lost reply) is
  answered with the cached STATE, without stepping. Nothing happens between
  datagrams, so a run is deterministic and as fast as the CPU allows.
- **realtime**: the server paces itself at wall-clock rate times ``speed``,
  steps with the latest command received, and pushes a STATE after every
  step. Paused until the first HELLO.

:class:`SimServer` takes the simulator and the socket as arguments so tests
inject a fake simulator; ``--fake`` selects :class:`FakeSimulator` on the
command line (for tests that need a real server process without the
aerodynamic model).

``--mavlink-nav HOST:PORT`` adds a faked autopilot (:class:`FakeAutopilot`): the
simulator's truth as the MAVLink stream of a Pixhawk-class autopilot used as
the INS (ATTITUDE_QUATERNION, LOCAL_POSITION_NED, GLOBAL_POSITION_INT,
VFR_HUD, ...), at the rates of ``config/hal/sitl.yaml``'s ``fake_autopilot:``,
on its own socket, sent before each STATE so that in lockstep the messages of
a step are queued at the flight software before its reply
(docs/mavlink_nav.md).
"""

from __future__ import annotations

import argparse
import errno
import math
import os
import select
import signal
import socket
import struct
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from src_common import wire
from src_common.config import ConfigError, Section, load_yaml, resolve_config
from src_common.state import (
    N_ACT,
    N_NAV,
    N_STATE,
    NAV_ACT,
    NAV_ALPHA,
    NAV_BETA,
    NAV_T,
    NAV_VT,
    NAV_X,
    THETA,
    Q,
    U,
)
from src_common.state import THROTTLE as THROTTLE_I
from src_common.wire import ByeReason, Header, Mode, MsgType, VectorPacket, WireError


class FakeSimulator:
    """A deterministic toy with the ``sim.model.Simulator`` surface.

    Not an aircraft: forward speed follows throttle through a first-order
    lag, pitch rate follows the symmetric elevon. Enough for wire and
    executive tests to see the commands act on the state.
    """

    def __init__(self, dt: float = 0.01, seed: int = 0, **_: Any):
        self.dt = float(dt)
        self.seed = seed
        self.x = np.zeros(N_STATE)
        self.nav = np.zeros(N_NAV)
        self.t = 0.0
        self.steps = 0
        self.reset(seed=seed)

    def reset(self, x0: np.ndarray | None = None, u0: np.ndarray | None = None,
              thrust0: float | None = None, seed: int | None = None) -> None:
        self.t = 0.0
        self.steps = 0
        if seed is not None:
            self.seed = seed
        self.x[:] = 0.0 if x0 is None else x0
        self._u = np.zeros(N_ACT) if u0 is None else np.asarray(u0, float).copy()
        self._update_nav()

    def step(self, u5: np.ndarray) -> None:
        self._u[:] = u5
        self.x[U] += (100.0 * u5[4] - self.x[U]) * self.dt
        self.x[Q] += (-(u5[1] + u5[2]) - self.x[Q]) * self.dt
        self.x[THETA] += self.x[Q] * self.dt
        self.steps += 1
        self.t = self.steps * self.dt  # no accumulated rounding
        self._update_nav()

    def _update_nav(self) -> None:
        self.nav[NAV_T] = self.t
        self.nav[NAV_X] = self.x
        self.nav[NAV_VT] = abs(self.x[U])
        self.nav[NAV_ACT] = self._u


# --------------------------------------------------------------------------- fake autopilot

#: the messages the faked autopilot can send (rates in sitl.yaml fake_autopilot.rates_hz)
FAKE_AUTOPILOT_MESSAGES = ("HEARTBEAT", "ATTITUDE_QUATERNION", "ATTITUDE", "LOCAL_POSITION_NED",
                           "GLOBAL_POSITION_INT", "GPS_GLOBAL_ORIGIN", "VFR_HUD",
                           "SCALED_PRESSURE", "WIND_COV")


@dataclass(frozen=True)
class FakeAutopilotConfig:
    """``fake_autopilot:`` of ``config/hal/sitl.yaml``."""

    sysid: int
    compid: int
    boot_time_s: float  # the autopilot's uptime when the simulation starts
    origin_lat_deg: float
    origin_lon_deg: float
    origin_alt_m: float  # EKF origin, AMSL
    wind_tau_s: float  # the wind estimate: the simulator's wind through this lag
    rates_hz: dict[str, float]


def load_fake_autopilot_config(name_or_path: str = "sitl") -> FakeAutopilotConfig:
    """``fake_autopilot:`` of the SITL config (every error names the file and key)."""
    path = resolve_config(name_or_path, "hal")
    sec = Section(load_yaml(path), path).section("fake_autopilot")
    sec.only(("sysid", "compid", "boot_time_s", "origin", "wind_tau_s", "rates_hz"))
    org = sec.section("origin")
    org.only(("lat_deg", "lon_deg", "alt_m"))
    rates = sec.section("rates_hz")
    rates.only(FAKE_AUTOPILOT_MESSAGES)
    ids = []
    for key in ("sysid", "compid"):
        v = sec.int(key, min=1)
        if v > 255:
            raise ConfigError(path, f"fake_autopilot.{key}", f"must be <= 255, got {v}")
        ids.append(v)
    return FakeAutopilotConfig(
        sysid=ids[0], compid=ids[1], boot_time_s=sec.float("boot_time_s", min=0.0),
        origin_lat_deg=org.float("lat_deg", min=-90.0, max=90.0),
        origin_lon_deg=org.float("lon_deg", min=-180.0, max=180.0),
        origin_alt_m=org.float("alt_m"), wind_tau_s=sec.float("wind_tau_s", positive=True),
        rates_hz={k: rates.float(k, min=0.0, max=1000.0) for k in FAKE_AUTOPILOT_MESSAGES
                  if rates.has(k)})


class FakeAutopilot:
    """The simulator's truth as a Pixhawk-class autopilot's MAVLink stream.

    What PX4's or ArduPilot's estimator would send about the simulated
    aircraft, with the messages' own units and integer scaling
    (GLOBAL_POSITION_INT in 1e-7 deg, mm and cm/s; VFR_HUD's calibrated
    airspeed; SCALED_PRESSURE in hPa) and time stamps on the autopilot's boot
    clock (``boot_time_s`` + simulated time, ``time_boot_ms`` a wrapping u32).
    A message is sent when simulated time reaches its next period, so rates
    are exact in simulated time in lockstep. The local position is relative to
    the EKF origin (``origin``); the flight software's NED frame is the
    simulator's, whose down axis is minus the altitude above sea level.
    The wind estimate is the simulator's wind (inertial less air-relative
    velocity) through a first-order lag of ``wind_tau_s``: an estimator
    follows the mean wind, not the gusts.
    """

    def __init__(self, cfg: FakeAutopilotConfig, sock: socket.socket,
                 dest: tuple[str, int]):
        from pymavlink.dialects.v20 import ardupilotmega as mavlink2

        from src_common.geo import GeoOrigin

        self.cfg = cfg
        self.sock = sock
        self.dest = dest
        self.mav = mavlink2.MAVLink(None, srcSystem=cfg.sysid, srcComponent=cfg.compid)
        self.geo = GeoOrigin(cfg.origin_lat_deg, cfg.origin_lon_deg, cfg.origin_alt_m)
        self._periods = {k: 1.0 / r for k, r in cfg.rates_hz.items() if r > 0}
        self.sent = 0
        self.unencodable = 0
        self.reset()

    def reset(self) -> None:
        """From the start again (a simulator reset: the autopilot rebooted with it)."""
        self._next = dict.fromkeys(self._periods, 0.0)
        self._wind = None
        self._t_wind = 0.0

    def _send(self, msg: Any) -> None:
        mav = self.mav
        try:
            buf = msg.pack(mav)
        except (OverflowError, struct.error):
            # a diverged simulation: a value beyond the field's type (float32, int)
            self.unencodable += 1
            return
        try:
            self.sock.sendto(buf, self.dest)
        except OSError:
            pass  # nobody listening yet: UDP
        mav.seq = (mav.seq + 1) % 256
        self.sent += 1

    def emit(self, nav: np.ndarray, t: float) -> None:
        """Send the messages due at simulated time ``t`` about the nav vector ``nav``."""
        due = [k for k, nxt in self._next.items() if t >= nxt - 1e-9]
        if not due:
            return
        for k in due:
            per = self._periods[k]
            nxt = self._next[k]
            while nxt <= t + 1e-9:
                nxt += per
            self._next[k] = nxt
        self._emit(due, np.asarray(nav, float), t)

    def _emit(self, due: list[str], nav: np.ndarray, t: float) -> None:
        from src_common.atmosphere import A_SL, P_SL, isa

        m = self.mav
        cfg = self.cfg
        tb = cfg.boot_time_s + float(nav[NAV_T])
        ms = int(round(tb * 1000.0)) & 0xFFFFFFFF
        us = int(round(tb * 1e6))
        xn, ye, ze, u, v, w, phi, theta, psi, p, q, r = (float(a) for a in nav[NAV_X])
        c = _dcm_body_to_ned(phi, theta, psi)
        vn, ve, vd = c @ np.array([u, v, w])
        alt = -ze
        vt = float(nav[NAV_VT])
        a_, b_ = float(nav[NAV_ALPHA]), float(nav[NAV_BETA])
        # the air's velocity: inertial less air-relative, in NED; the estimator's lag on it
        air_b = vt * np.array([math.cos(a_) * math.cos(b_), math.sin(b_),
                               math.sin(a_) * math.cos(b_)])
        wind = c @ (np.array([u, v, w]) - air_b)
        if self._wind is None:
            self._wind = wind
        else:
            k = 1.0 - math.exp(-max(0.0, t - self._t_wind) / cfg.wind_tau_s)
            self._wind = self._wind + (wind - self._wind) * k
        self._t_wind = t
        hdg = math.degrees(psi) % 360.0
        for name in due:
            if name == "HEARTBEAT":
                # MAV_TYPE_FIXED_WING, MAV_AUTOPILOT_GENERIC, armed-custom, MAV_STATE_ACTIVE
                self._send(m.heartbeat_encode(1, 0, 128 | 1, 0, 4))
            elif name == "ATTITUDE_QUATERNION":
                qq = _quat(phi, theta, psi)
                self._send(m.attitude_quaternion_encode(ms, *qq, p, q, r))
            elif name == "ATTITUDE":
                yaw = (psi + math.pi) % (2.0 * math.pi) - math.pi
                self._send(m.attitude_encode(ms, phi, theta, yaw, p, q, r))
            elif name == "LOCAL_POSITION_NED":
                self._send(m.local_position_ned_encode(ms, xn, ye, ze + cfg.origin_alt_m,
                                                       vn, ve, vd))
            elif name == "GLOBAL_POSITION_INT":
                lat, lon, h = self.geo.to_geodetic(xn, ye, alt - cfg.origin_alt_m)
                self._send(m.global_position_int_encode(
                    ms, int(round(lat * 1e7)), int(round(lon * 1e7)), int(round(h * 1000.0)),
                    int(round((h - cfg.origin_alt_m) * 1000.0)), _i16(vn * 100.0),
                    _i16(ve * 100.0), _i16(vd * 100.0), int(round(hdg * 100.0)) % 36000))
            elif name == "GPS_GLOBAL_ORIGIN":
                self._send(m.gps_global_origin_encode(
                    int(round(cfg.origin_lat_deg * 1e7)), int(round(cfg.origin_lon_deg * 1e7)),
                    int(round(cfg.origin_alt_m * 1000.0)), us))
            elif name in ("VFR_HUD", "SCALED_PRESSURE"):
                T, pres, _, a = isa(alt)
                mach = vt / a
                qc = pres * ((1.0 + 0.2 * mach * mach) ** 3.5 - 1.0)
                if name == "VFR_HUD":
                    cas = A_SL * math.sqrt(5.0 * ((qc / P_SL + 1.0) ** (2.0 / 7.0) - 1.0))
                    thr = float(nav[NAV_ACT][THROTTLE_I])
                    self._send(m.vfr_hud_encode(cas, math.hypot(vn, ve), int(hdg) % 360,
                                                max(0, min(100, int(round(thr * 100.0)))),
                                                alt, -vd))
                else:
                    self._send(m.scaled_pressure_encode(ms, pres / 100.0, qc / 100.0,
                                                        _i16((T - 273.15) * 100.0), 0))
            elif name == "WIND_COV":
                wn, we, wd = (float(x) for x in self._wind)
                self._send(m.wind_cov_encode(us, wn, we, wd, 0.0, 0.0, alt, 0.0, 0.0))


def _i16(x: float) -> int:
    return max(-32768, min(32767, int(round(x))))


def _dcm_body_to_ned(phi: float, theta: float, psi: float) -> np.ndarray:
    cf, sf, ct, st = math.cos(phi), math.sin(phi), math.cos(theta), math.sin(theta)
    cp, sp = math.cos(psi), math.sin(psi)
    return np.array([[ct * cp, sf * st * cp - cf * sp, cf * st * cp + sf * sp],
                     [ct * sp, sf * st * sp + cf * cp, cf * st * sp - sf * cp],
                     [-st, sf * ct, cf * ct]])


def _quat(phi: float, theta: float, psi: float) -> tuple[float, float, float, float]:
    cr, sr = math.cos(0.5 * phi), math.sin(0.5 * phi)
    cp, sp = math.cos(0.5 * theta), math.sin(0.5 * theta)
    cy, sy = math.cos(0.5 * psi), math.sin(0.5 * psi)
    return (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy)


def _new_session() -> int:
    # Non-zero so that 0 can mean "no session yet" on the client side.
    return int.from_bytes(os.urandom(4), "little") or 1


class SimServer:
    """Serve one simulator over a bound UDP socket.

    Parameters
    ----------
    sim
        Simulator object (``t``, ``dt``, ``nav``, ``step(u5)``, ``reset(seed=)``).
    sock
        A bound UDP socket (the server does not own the address choice).
    mode
        ``Mode.LOCKSTEP`` or ``Mode.REALTIME``.
    speed
        Real time only: simulated seconds per wall-clock second.
    client_timeout_s
        Real time only: a client silent this long is reported (the last
        command is held).
    idle_exit_s
        Exit when no datagram has arrived for this long (0: never). Keeps a
        stray test server from outliving its test.
    clock
        Wall clock for real-time pacing (injectable).
    """

    def __init__(self, sim: Any, sock: socket.socket, mode: Mode = Mode.LOCKSTEP,
                 speed: float = 1.0, client_timeout_s: float = 2.0, idle_exit_s: float = 0.0,
                 clock: Callable[[], float] = time.monotonic,
                 log: Callable[[str], None] | None = None,
                 freeze_nav_at_s: float | None = None,
                 autopilot: FakeAutopilot | None = None):
        self.sim = sim
        # the faked autopilot's MAVLink stream of the truth (--mavlink-nav), or None
        self.autopilot = autopilot
        # fault injection: from this simulated time on, every STATE carries the
        # nav of that time (an INS that froze; its own time stamp stops too)
        self.freeze_nav_at_s = freeze_nav_at_s
        self._frozen: np.ndarray | None = None
        self.sock = sock
        self.mode = Mode(mode)
        self.speed = float(speed)
        self.client_timeout_s = client_timeout_s
        self.idle_exit_s = idle_exit_s
        self.clock = clock
        self.log = log or (lambda msg: print(msg, file=sys.stderr, flush=True))
        self.session = _new_session()
        self.client: tuple[str, int] | None = None
        self.last_seq = 0
        # The command held until the client's first ACTUATORS: the simulator's
        # own actuator state (its trim), so a real-time server stepping before
        # the first command arrives flies trimmed rather than at idle.
        self.u = np.zeros(N_ACT)
        self._hold_sim_actuators()
        self.state = VectorPacket(MsgType.STATE)
        self._rx = bytearray(wire.MAX_SIZE + 64)
        self._hdr = Header()
        self._running = False
        self._last_rx = clock()
        self._client_silent_reported = False
        self.faulted = False
        # Counters (reported at exit; tests read them).
        self.steps = 0
        self.duplicates = 0
        self.stale = 0
        self.bad = 0
        self.resyncs = 0
        self.slips = 0
        # Where the server's time goes (sim serve stats at exit; benchmarks).
        self.step_s = 0.0  # inside sim.step
        self.busy_s = 0.0  # handling datagrams (lockstep: includes the step)
        self.datagrams = 0
        self._cache_state()

    def _hold_sim_actuators(self) -> None:
        act = np.asarray(self.sim.nav, float)[NAV_ACT]
        self.u[:] = act if np.all(np.isfinite(act)) else 0.0

    # ------------------------------------------------------------ messages
    def _cache_state(self) -> None:
        """Put the simulator's current nav into the STATE packet for ``last_seq``."""
        t = float(self.sim.t)
        fz = self.freeze_nav_at_s
        if fz is not None and t >= fz - 1e-9:
            if self._frozen is None:
                self._frozen = np.array(self.sim.nav, dtype=float)
            self.state.vec[:] = self._frozen
        else:
            self.state.vec[:] = self.sim.nav
        self.state.stamp(self.session, self.last_seq, t)
        if self.autopilot is not None:
            # before the STATE goes out: in lockstep the step's messages are queued
            # at the client when its reply arrives
            self.autopilot.emit(self.state.vec, t)

    def _send(self, data: bytes | bytearray, addr: tuple[str, int]) -> None:
        try:
            self.sock.sendto(data, addr)
        except OSError:
            pass  # the client went away; UDP has nothing to retry

    def _welcome(self, addr: tuple[str, int]) -> None:
        """Start a sequence space: WELCOME, then STATE seq 0 (the initial nav)."""
        self.client = addr
        self.last_seq = 0
        self._cache_state()
        self._send(wire.encode_welcome(self.session, float(self.sim.t), self.mode,
                                       float(self.sim.dt), self.speed), addr)
        self._send(self.state.buf, addr)

    def handle(self, data: bytes | bytearray | memoryview, n: int,
               addr: tuple[str, int]) -> None:
        """Process one datagram of ``n`` bytes from ``addr``."""
        hdr = self._hdr
        try:
            wire.unpack_header(data, n, hdr)
        except WireError as exc:
            self.bad += 1
            if exc.reason == ByeReason.VERSION_MISMATCH:
                self._send(wire.encode_bye(0, ByeReason.VERSION_MISMATCH), addr)
            return  # garbage is not answered
        mtype = hdr.type
        if mtype == MsgType.ACTUATORS:
            self._on_actuators(data, hdr, addr)
        elif mtype == MsgType.HELLO:
            n_act, n_nav, _ = wire.decode_body(data, mtype)
            if n_act != N_ACT or n_nav != N_NAV:
                self._send(wire.encode_bye(self.session, ByeReason.VERSION_MISMATCH), addr)
                return
            self.log(f"sim serve: client {addr[0]}:{addr[1]} connected")
            self._welcome(addr)
        elif mtype == MsgType.RESET:
            seed, flags = wire.decode_body(data, mtype)
            self.sim.reset(seed=seed if flags & wire.RESET_SEED_GIVEN else None)
            self.session = _new_session()
            self.faulted = False  # only a reset revives a faulted simulation
            self._frozen = None  # a new session's nav freezes afresh (fault injection)
            if self.autopilot is not None:
                self.autopilot.reset()  # the autopilot reboots with the simulation
            self._hold_sim_actuators()
            self.log(f"sim serve: reset, session {self.session:08x}")
            self._welcome(addr)
        elif mtype == MsgType.BYE:
            if addr == self.client:
                self.log("sim serve: client said bye")
                self.client = None
        # WELCOME and STATE from a client are ignored.

    def _on_actuators(self, data: Any, hdr: Header, addr: tuple[str, int]) -> None:
        if hdr.session != self.session or addr != self.client:
            # A client of an earlier session (we were restarted or reset):
            # resynchronise instead of stepping on its command.
            self.resyncs += 1
            self._welcome(addr)
            return
        delta = (hdr.seq - self.last_seq) & 0xFFFFFFFF
        if delta == 0:
            self.duplicates += 1
            self._send(self.state.buf, addr)  # the reply was lost: same STATE
            return
        if delta >= 0x80000000:
            self.stale += 1  # older than what we have: a reordered datagram
            return
        wire.unpack_vector_into(data, self.u)
        self.last_seq = hdr.seq
        if self.mode == Mode.LOCKSTEP:
            if self._step():
                self._send(self.state.buf, addr)

    def _step(self) -> bool:
        if self.faulted:
            return False
        p0 = time.perf_counter()
        try:
            self.sim.step(self.u)
        except Exception as exc:  # noqa: BLE001 - any model failure ends the session
            self.faulted = True
            self.log(f"sim serve: simulator raised {type(exc).__name__}: {exc}; "
                     "waiting for RESET")
            if self.client is not None:
                self._send(wire.encode_bye(self.session, ByeReason.SIM_FAULT,
                                           float(self.sim.t)), self.client)
            return False
        self.step_s += time.perf_counter() - p0
        self.steps += 1
        self._cache_state()
        return True

    # ----------------------------------------------------------------- loops
    def _recv_for(self, timeout: float) -> bool:
        """Handle datagrams for up to ``timeout`` s; False when idle-exit is due."""
        r, _, _ = select.select([self.sock], [], [], max(0.0, timeout))
        now = self.clock()
        if not r:
            if self.idle_exit_s > 0 and now - self._last_rx > self.idle_exit_s:
                self.log("sim serve: idle, exiting")
                return False
            return True
        while True:
            try:
                n, addr = self.sock.recvfrom_into(self._rx)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                break  # e.g. ICMP port unreachable from a vanished client
            self._last_rx = now
            self._client_silent_reported = False
            self.handle(self._rx, n, addr)
        return True

    def serve(self, max_wall_s: float | None = None) -> None:
        """Run until stopped (:meth:`stop`, idle exit, or ``max_wall_s``)."""
        self.sock.setblocking(False)
        self._running = True
        self._last_rx = self.clock()
        t_end = math.inf if max_wall_s is None else self.clock() + max_wall_s
        period = float(self.sim.dt) / self.speed
        next_step = None
        if self.mode == Mode.LOCKSTEP and self._serve_lockstep(t_end):
            return
        while self._running and self.clock() < t_end:
            if self.mode == Mode.LOCKSTEP:
                if not self._recv_for(0.2):
                    break
                continue
            # Real time: steps on absolute deadlines; a whole missed period
            # is counted and skipped, never caught up in a burst.
            if self.client is None:
                next_step = None
                if not self._recv_for(0.2):
                    break
                continue
            now = self.clock()
            if next_step is None:
                next_step = now + period
            if not self._recv_for(next_step - now):
                break
            now = self.clock()
            if now < next_step:
                continue
            late = now - next_step
            if late >= period:
                missed = int(late // period)
                self.slips += missed
                next_step += missed * period
            next_step += period
            if self._step() and self.client is not None:
                self._send(self.state.buf, self.client)
            if (not self._client_silent_reported
                    and now - self._last_rx > self.client_timeout_s):
                self._client_silent_reported = True
                self.log("sim serve: client silent, holding the last command")

    def _serve_lockstep(self, t_end: float, idle_poll_s: float = 0.2) -> bool:
        """Lockstep loop on a blocking socket with a kernel receive timeout.

        One ``recvfrom`` per datagram (no ``select`` before it, no empty
        read after it): the per-step cost that matters when the two
        processes take turns. Returns False, having changed nothing, when
        the socket cannot do it (a test double): the caller then polls.
        """
        sock = self.sock
        try:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVTIMEO,
                            struct.pack("@ll", 0, int(idle_poll_s * 1e6)))
            sock.setblocking(True)
        except (AttributeError, OSError, TypeError):
            return False
        recv = sock.recvfrom_into
        rx = self._rx
        handle = self.handle
        clock = self.clock
        perf = time.perf_counter
        while self._running:
            try:
                n, addr = recv(rx)
            except (BlockingIOError, InterruptedError, TimeoutError):
                # SO_RCVTIMEO expired: nothing for idle_poll_s
                now = clock()
                if now >= t_end:
                    break
                if self.idle_exit_s > 0 and now - self._last_rx > self.idle_exit_s:
                    self.log("sim serve: idle, exiting")
                    break
                continue
            except OSError:
                continue  # e.g. ICMP port unreachable from a vanished client
            p0 = perf()
            now = clock()
            self._last_rx = now
            self.datagrams += 1
            handle(rx, n, addr)
            self.busy_s += perf() - p0
            if now >= t_end:
                break
        return True

    def stats(self) -> dict[str, Any]:
        """Counters and where the time went (printed as ``sim serve stats:`` at exit)."""
        return {"steps": self.steps, "duplicates": self.duplicates, "resyncs": self.resyncs,
                "bad": self.bad, "stale": self.stale, "slips": self.slips,
                "datagrams": self.datagrams, "step_s": self.step_s, "busy_s": self.busy_s,
                "step_mean_us": self.step_s / self.steps * 1e6 if self.steps else 0.0,
                "busy_mean_us": self.busy_s / self.datagrams * 1e6 if self.datagrams else 0.0,
                "mavlink_sent": self.autopilot.sent if self.autopilot is not None else 0}

    def stop(self) -> None:
        self._running = False

    def say_bye(self) -> None:
        if self.client is not None:
            self._send(wire.encode_bye(self.session, ByeReason.SHUTDOWN,
                                       float(self.sim.t)), self.client)


def _make_sim(args: argparse.Namespace) -> Any:
    if args.fake:
        return FakeSimulator(dt=args.dt, seed=args.seed)
    from sim.model import Simulator
    from src_common.config import load_airframe  # the full model; not needed for --fake

    return Simulator(load_airframe(args.airframe), dt=args.dt,
                     turbulence=args.turbulence, seed=args.seed)


def _warm_up(sim: Any) -> None:
    """Step once and reset, before listening: the first step of a cold process
    compiles the model (seconds with an empty numba cache), and a client that
    has said HELLO must not wait that long for its first STATE."""
    trim = getattr(sim, "default_trim", None)
    if trim is None:
        return
    sim.reset()
    sim.step(np.asarray(trim().u0, dtype=float))
    sim.reset()


SERVE_DESCRIPTION = """\
Serve the simulated aircraft over UDP on 127.0.0.1 (software in the loop).

One flight-software client at a time (python -m flightsw run --config sitl, or
python -m flightsw sitl, which starts its own server). The first line on
stdout is "listening 127.0.0.1:PORT mode=... dt=..."; messages and, at exit,
the statistics go to stderr. The wire protocol is docs/wire.md.

  --lockstep   each command from the client steps the simulation once (dt);
               deterministic, as fast as both processes allow (the default)
  --realtime   the simulation runs on the wall clock times --speed and sends
               its state after every step

Ctrl-C or SIGTERM stops it (exit code 0)."""

TURBULENCE_LEVELS = ("none", "light", "moderate", "severe")  # sim/turbulence.py LEVELS


def _finite(kind: str, lo: float, lo_ok: bool) -> Callable[[str], float]:
    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
        if not math.isfinite(v) or v < lo or (v == lo and not lo_ok):
            rel = ">=" if lo_ok else ">"
            raise argparse.ArgumentTypeError(f"expected a finite {kind} {rel} {lo:g}, "
                                             f"got {text!r}")
        return v

    return parse


def _int_in(lo: int, hi: int) -> Callable[[str], int]:
    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            v = lo - 1
        if not lo <= v <= hi:
            raise argparse.ArgumentTypeError(f"expected an integer {lo}..{hi}, got {text!r}")
        return v

    return parse


def _loopback_addr(text: str) -> tuple[str, int]:
    host, _, port = text.rpartition(":")
    if host not in ("127.0.0.1", "localhost") or not port.isdigit() or not 0 < int(port) < 65536:
        raise argparse.ArgumentTypeError(f"expected 127.0.0.1:PORT (loopback, port 1..65535), "
                                         f"got {text!r}")
    return "127.0.0.1", int(port)


def _stick_arg(text: str) -> tuple[str, float | None]:
    from sim.actuators import parse_stick

    try:
        return parse_stick(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


class _Parser(argparse.ArgumentParser):
    """One-line errors, exit code 2."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"{self.prog}: {message} (see {self.prog} --help)\n")


@dataclass(frozen=True)
class ServerDefaults:
    """The server's side of ``config/hal/sitl.yaml`` (the SITL link's one config)."""

    source: str
    port: int
    mode: str
    server_dt_s: float
    server_speed: float
    server_client_timeout_s: float


def load_server_defaults(name_or_path: str = "sitl") -> ServerDefaults:
    """Port, mode and ``server:`` keys of ``config/hal/sitl.yaml``.

    Read here with the shared loader (the flight software's HAL reads the
    rest of the file), so the simulator does not import the flight software.
    """
    path = resolve_config(name_or_path, "hal")
    root = Section(load_yaml(path), path)
    port = root.int("port", min=0)
    if port > 65535:
        raise ConfigError(path, "port", f"must be <= 65535, got {port}")
    srv = root.section("server")
    return ServerDefaults(
        source=str(path), port=port,
        mode=root.str("mode", "lockstep", choices=("lockstep", "realtime")),
        server_dt_s=srv.float("dt_s", positive=True),
        server_speed=srv.float("speed", 1.0, positive=True),
        server_client_timeout_s=srv.float("client_timeout_s", positive=True),
    )


def build_parser(parser: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    """Arguments of ``sim serve`` (``sim/cli.py`` can pass its sub-parser)."""
    cfg = load_server_defaults()
    p = parser or _Parser(prog=f"{_command()} serve", description=SERVE_DESCRIPTION,
                          formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--port", type=_int_in(0, 65535), default=cfg.port,
                   help=f"UDP port on 127.0.0.1 (0: any free port; default {cfg.port}, "
                        "config/hal/sitl.yaml)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--lockstep", dest="mode", action="store_const", const="lockstep",
                   help="step once per command from the client (default)")
    g.add_argument("--realtime", dest="mode", action="store_const", const="realtime",
                   help="pace at wall-clock rate times --speed")
    p.set_defaults(mode=cfg.mode)
    p.add_argument("--speed", type=_finite("factor", 0.0, False), default=cfg.server_speed,
                   metavar="X", help="real time: simulated seconds per wall second")
    p.add_argument("--airframe", default="default", metavar="NAME|FILE",
                   help="airframe: config/airframe/NAME.yaml or a file (default: default)")
    p.add_argument("--turbulence", default="none", choices=TURBULENCE_LEVELS,
                   help="Dryden turbulence level (default: none)")
    p.add_argument("--seed", type=_int_in(0, 0xFFFFFFFF), default=0, metavar="N",
                   help="turbulence seed, 0..4294967295 (default 0)")
    p.add_argument("--dt", type=_finite("step in seconds", 0.0, False), default=cfg.server_dt_s,
                   metavar="S", help=f"simulation step, s (default {cfg.server_dt_s:g})")
    p.add_argument("--fake", action="store_true",
                   help="serve a toy simulator (tests; no aerodynamic model)")
    p.add_argument("--idle-exit", type=_finite("number of seconds", 0.0, True), default=0.0,
                   metavar="S", help="exit after S seconds without a datagram (0: never)")
    p.add_argument("--freeze-nav-at", type=_finite("simulated time in seconds", 0.0, True),
                   default=None, metavar="S",
                   help="fault injection: from simulated time S on, every STATE carries the "
                        "nav of time S (a frozen INS, time stamp included); the aircraft "
                        "flies on")
    p.add_argument("--mavlink-nav", type=_loopback_addr, default=None, metavar="HOST:PORT",
                   help="also send the simulated aircraft's state as a Pixhawk-class "
                        "autopilot's MAVLink stream (attitude, local and global position, "
                        "air data, wind) to HOST:PORT on the loopback, at the rates of "
                        "config/hal/sitl.yaml fake_autopilot (docs/mavlink_nav.md)")
    p.add_argument("--start-flap-deg", type=_finite("flap angle in degrees", 0.0, True),
                   default=0.0, metavar="DEG",
                   help="the split flap held in the start trim (5000 m, 140 m/s): start "
                        "trimmed as the flight software's design trims (flightsw sitl passes "
                        "its schedule's flap trim); default 0")
    p.add_argument("--stuck", type=_stick_arg, action="append", default=None,
                   metavar="SURFACE[@T]",
                   help="fault injection: SURFACE (rudder, elevon_left, elevon_right, flap) "
                        "sticks at the position it has at simulated time T s (default 0) and "
                        "stays there whatever it is commanded; repeatable. The schedule "
                        "survives the client's reset")
    return p


def _command() -> str:
    base = os.path.basename(sys.argv[0]) if sys.argv and sys.argv[0] else ""
    return "src-sim" if base.startswith("src-sim") else "python -m sim"


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``python -m sim serve``; returns the exit status.

    0 after a stop (Ctrl-C, SIGTERM, idle exit); 2 for a bad argument or
    config, or a port in use (one line on stderr, before anything is built).
    """
    args = build_parser().parse_args(argv)
    prog = f"{_command()} serve"
    stopping: list[int] = []
    server: SimServer | None = None

    def _stop(signum: int, frame: Any) -> None:
        # before the server exists: end the start-up (no traceback); after: stop serving
        stopping.append(signum)
        if server is None:
            raise SystemExit(0)
        server.stop()

    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, _stop)
    cfg = load_server_defaults()
    autopilot = None
    if args.mavlink_nav is not None:
        try:
            ap_cfg = load_fake_autopilot_config()
        except ConfigError as exc:
            print(f"{prog}: {exc}", file=sys.stderr)
            return 2
        ap_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        ap_sock.bind(("127.0.0.1", 0))  # the autopilot's own port, as a real one has
        autopilot = FakeAutopilot(ap_cfg, ap_sock, args.mavlink_nav)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        # the port first: a port in use fails at once, before the model is built
        sock.bind(("127.0.0.1", args.port))
    except OSError as exc:
        sock.close()
        why = ("is in use (another simulator serving? choose --port, or 0 for any free port)"
               if exc.errno == errno.EADDRINUSE else f"cannot be bound: {exc.strerror}")
        print(f"{prog}: port {args.port} on 127.0.0.1 {why}", file=sys.stderr)
        return 2
    try:
        sim = _make_sim(args)
        if args.start_flap_deg:
            if not hasattr(sim, "set_start_flap"):
                print(f"{prog}: --start-flap-deg needs the full model (not --fake)",
                      file=sys.stderr)
                sock.close()
                return 2
            try:
                sim.set_start_flap(math.radians(args.start_flap_deg))
            except ValueError as exc:
                print(f"{prog}: --start-flap-deg: {exc}", file=sys.stderr)
                sock.close()
                return 2
            sim.reset()
        _warm_up(sim)
        for name, at in args.stuck or ():
            if not hasattr(sim, "stick_surface"):
                print(f"{prog}: --stuck needs the full model (not --fake)", file=sys.stderr)
                sock.close()
                return 2
            sim.stick_surface(name, 0.0 if at is None else at)
    except BaseException:
        sock.close()
        raise
    mode = Mode.LOCKSTEP if args.mode == "lockstep" else Mode.REALTIME
    server = SimServer(sim, sock, mode, speed=args.speed,
                       client_timeout_s=cfg.server_client_timeout_s,
                       idle_exit_s=args.idle_exit, freeze_nav_at_s=args.freeze_nav_at,
                       autopilot=autopilot)
    if stopping:
        server.stop()
    port = sock.getsockname()[1]
    # First stdout line is machine-readable: tests started with --port 0 read it.
    print(f"listening 127.0.0.1:{port} mode={args.mode} dt={sim.dt}", flush=True)
    try:
        if not stopping:
            server.serve()
    finally:
        server.say_bye()
        sock.close()
        if autopilot is not None:
            autopilot.sock.close()
        print(f"sim serve: {server.steps} steps, {server.duplicates} duplicates, "
              f"{server.resyncs} resyncs, {server.bad} bad datagrams, {server.slips} slips",
              file=sys.stderr, flush=True)
        import json

        print("sim serve stats: " + json.dumps(server.stats()), file=sys.stderr, flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
