"""Telemetry: MAVLink messages built from the newest per-tick record, at set rates.

:class:`Streams` keeps one schedule per streamed message (default rates from
``config/link.yaml``, changed with ``MAV_CMD_SET_MESSAGE_INTERVAL``) and
builds any of its messages on request (``MAV_CMD_REQUEST_MESSAGE``). Time is
the caller's ``t``: the same ``t`` sequence gives the same messages, and a
stream that fell behind sends once and is rescheduled from now (no bursts).

What each message carries (docs/link.md, "Telemetry streams"):

* positions: NED from the record's nav state, latitude/longitude from the
  configured home by :mod:`flightsw.link.geo`; altitude AMSL = home altitude
  + the nav altitude; ``relative_alt`` = the nav altitude (above home);
* SERVO_OUTPUT_RAW: ``u_out`` in actuator order (rudder, elevon left,
  elevon right, flap, throttle) as PWM, 1500 us at zero deflection and
  1000/2000 us at the airframe's limits (flap: 1000 at its minimum, 2000 at
  its maximum; throttle 1000 + 1000 * throttle);
* SYS_STATUS: the health word's flags mapped onto sensor/controller groups,
  NAMED_VALUE_INT ``HEALTH``: the health word itself.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from flightsw import health as H
from flightsw.commander import InAirConfig, Mode, in_air_nav
from flightsw.link import identity
from flightsw.record import RECORD_DTYPE
from src_common.geo import GeoOrigin
from src_common.state import N_STATE, NAV_ALT, NAV_VT

M = mavlink2
_U16 = 0xFFFF

#: streamable messages by name (the keys of ``streams:`` in config/link.yaml)
STREAM_NAMES = ("HEARTBEAT", "SYS_STATUS", "ATTITUDE", "ATTITUDE_QUATERNION",
                "GLOBAL_POSITION_INT", "GPS_RAW_INT", "LOCAL_POSITION_NED", "VFR_HUD",
                "SERVO_OUTPUT_RAW", "EXTENDED_SYS_STATE", "HOME_POSITION", "NAMED_VALUE_INT",
                "AUTOPILOT_VERSION")
MSG_ID = {n: getattr(M, f"MAVLINK_MSG_ID_{n}") for n in STREAM_NAMES}
_NEEDS_RECORD = frozenset(MSG_ID[n] for n in STREAM_NAMES
                          if n not in ("HEARTBEAT", "HOME_POSITION", "AUTOPILOT_VERSION"))

# SYS_STATUS groups: (MAV_SYS_STATUS_SENSOR bits, health flags that clear them)
_NAV_BITS = (M.MAV_SYS_STATUS_SENSOR_3D_GYRO | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL
             | M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
             | M.MAV_SYS_STATUS_SENSOR_DIFFERENTIAL_PRESSURE | M.MAV_SYS_STATUS_SENSOR_GPS)
_CTRL_BITS = (M.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
              | M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
              | M.MAV_SYS_STATUS_SENSOR_YAW_POSITION | M.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
              | M.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL)
SYS_STATUS_GROUPS = (
    (_NAV_BITS, H.NAV_DROPOUT | H.NAV_TIMEOUT | H.SIM_LINK),
    (M.MAV_SYS_STATUS_AHRS, H.NAV_DROPOUT | H.NAV_TIMEOUT | H.NAV_OUT_OF_ENVELOPE | H.SIM_LINK),
    (_CTRL_BITS, H.CHAIN_FAULT | H.TASK_FAULT | H.TASK_STALE | H.TASK_UNBOUND | H.SLIPS
     | H.OVERRUNS),
    (M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS, H.CHAIN_FAULT | H.ALLOC_UNMET),
)
_PRESENT = (_NAV_BITS | M.MAV_SYS_STATUS_AHRS | _CTRL_BITS | M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
            | M.MAV_SYS_STATUS_PREARM_CHECK)

FIRMWARE_VERSION_TYPE_DEV = 0


@dataclass(frozen=True)
class ServoRange:
    """PWM map of one output: ``lo`` -> 1000 us, ``hi`` -> 2000 us (linear, clipped)."""

    lo: float
    hi: float

    def pwm(self, v: float) -> int:
        if not math.isfinite(v):
            return 0
        f = (v - self.lo) / (self.hi - self.lo)
        return int(round(1000.0 + 1000.0 * min(1.0, max(0.0, f))))


def servo_ranges(rudder_limit_rad: float, elevon_limit_rad: float, flap_min_rad: float,
                 flap_max_rad: float) -> tuple[ServoRange, ...]:
    """Output ranges in actuator order (rudder, elevon L, elevon R, flap, throttle)."""
    r, e = rudder_limit_rad, elevon_limit_rad
    return (ServoRange(-r, r), ServoRange(-e, e), ServoRange(-e, e),
            ServoRange(flap_min_rad, flap_max_rad), ServoRange(0.0, 1.0))


@dataclass
class StreamContext:
    """What the messages need beside the record."""

    home: GeoOrigin
    servos: tuple[ServoRange, ...]
    in_air: InAirConfig
    t0: float = 0.0
    capabilities: int = 0
    version: tuple[int, int, int] = (0, 1, 0)
    uid: int = 0
    #: link quality for SYS_STATUS: a callable returning (drop_rate_c_percent, errors)
    link_quality: object = None
    extra: dict = field(default_factory=dict)


def euler_to_quaternion(phi: float, theta: float, psi: float) -> tuple[float, float, float, float]:
    """(w, x, y, z) of the ZYX (yaw, pitch, roll) Euler angles, body to NED."""
    cr, sr = math.cos(phi / 2), math.sin(phi / 2)
    cp, sp = math.cos(theta / 2), math.sin(theta / 2)
    cy, sy = math.cos(psi / 2), math.sin(psi / 2)
    return (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy)


def body_to_ned(phi: float, theta: float, psi: float, u: float, v: float,
                w: float) -> tuple[float, float, float]:
    """Body-axis velocity (u, v, w) in NED."""
    cf, sf = math.cos(phi), math.sin(phi)
    ct, st = math.cos(theta), math.sin(theta)
    cs, ss = math.cos(psi), math.sin(psi)
    n = ct * cs * u + (sf * st * cs - cf * ss) * v + (cf * st * cs + sf * ss) * w
    e = ct * ss * u + (sf * st * ss + cf * cs) * v + (cf * st * ss - sf * cs) * w
    d = -st * u + sf * ct * v + cf * ct * w
    return n, e, d


def _wrap_pi(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def _i16(x: float) -> int:
    return int(max(-32768, min(32767, round(x)))) if math.isfinite(x) else 0


def _i32(x: float) -> int:
    return int(max(-2**31, min(2**31 - 1, round(x)))) if math.isfinite(x) else 0


class Streams:
    """Stream schedule and message builders.

    Parameters
    ----------
    mav : pymavlink MAVLink
        Encoder (for the ``*_encode`` constructors; packing happens on send).
    ctx : StreamContext
    rates_hz : dict
        Default rate per message name (0: on request only).
    max_rate_hz : float
        SET_MESSAGE_INTERVAL faster than this is refused.
    """

    def __init__(self, mav: M.MAVLink, ctx: StreamContext, rates_hz: dict[str, float],
                 max_rate_hz: float = 50.0):
        self.mav = mav
        self.ctx = ctx
        self.max_rate_hz = float(max_rate_hz)
        self.default_interval: dict[int, float] = {}
        for name in STREAM_NAMES:
            hz = float(rates_hz.get(name, 0.0))
            self.default_interval[MSG_ID[name]] = 1.0 / hz if hz > 0 else 0.0
        self.interval = dict(self.default_interval)  # s; 0 = not streamed
        self._next: dict[int, float] = dict.fromkeys(self.interval, -math.inf)
        self._order = [MSG_ID[n] for n in STREAM_NAMES]
        self.rec = np.zeros((), dtype=RECORD_DTYPE)
        self.have_record = False
        self.t = 0.0
        self._d: dict[str, float] = {}
        self._builders = {MSG_ID[n]: getattr(self, f"_b_{n.lower()}") for n in STREAM_NAMES}

    # ------------------------------------------------------------- schedule
    def supported(self, msg_id: int) -> bool:
        return msg_id in self._builders

    def set_interval(self, msg_id: int, interval_us: float, t: float) -> str:
        """Apply a SET_MESSAGE_INTERVAL; "" when done, else why not.

        -1 disables, 0 restores the default, > 0 is the interval in us.
        """
        if msg_id not in self._builders:
            return "unsupported"
        if interval_us == -1:
            self.interval[msg_id] = 0.0
        elif interval_us == 0:
            self.interval[msg_id] = self.default_interval[msg_id]
        elif interval_us > 0:
            dt = interval_us * 1e-6
            if 1.0 / dt > self.max_rate_hz * (1 + 1e-9):
                return (f"interval {interval_us:.0f} us is faster than "
                        f"{self.max_rate_hz:g} Hz")
            self.interval[msg_id] = dt
        else:
            return f"interval must be -1, 0 or > 0 us, got {interval_us:g}"
        self._next[msg_id] = t  # first one at the next poll
        return ""

    def set_rate(self, name: str, hz: float) -> str:
        """Set a stream's default rate (a ``SR_*`` parameter) and its current one; "" or why not."""
        mid = MSG_ID.get(name)
        if mid is None:
            return f"no stream {name!r}"
        if not (math.isfinite(hz) and 0.0 <= hz <= self.max_rate_hz):
            return f"{name} rate must be 0..{self.max_rate_hz:g} Hz, got {hz:g}"
        dt = 1.0 / hz if hz > 0 else 0.0
        self.default_interval[mid] = dt
        self.interval[mid] = dt
        self._next[mid] = self.t
        return ""

    def interval_us(self, msg_id: int) -> int:
        """MESSAGE_INTERVAL's value: us, -1 when off, 0 when not available."""
        if msg_id not in self._builders:
            return 0
        dt = self.interval[msg_id]
        return int(round(dt * 1e6)) if dt > 0 else -1

    def any_due(self, t: float) -> bool:
        """Some stream is due at ``t`` (nothing rescheduled)."""
        nxt, iv = self._next, self.interval
        for mid in self._order:
            if iv[mid] > 0.0 and t + 1e-9 >= nxt[mid]:
                return True
        return False

    def due(self, t: float) -> list[int]:
        """Message ids due at ``t`` (and reschedule them)."""
        out = []
        for mid in self._order:
            dt = self.interval[mid]
            if dt <= 0.0:
                continue
            nxt = self._next[mid]
            if t + 1e-9 >= nxt:
                if mid in _NEEDS_RECORD and not self.have_record:
                    continue
                out.append(mid)
                nxt = nxt + dt if nxt > -math.inf else t + dt
                if nxt <= t:
                    nxt = t + dt
                self._next[mid] = nxt
        return out

    # --------------------------------------------------------------- state
    def update(self, rec: np.ndarray | None, t: float) -> None:
        """Take the newest record (``None``: none yet) and derive what the messages share."""
        self.t = t
        if rec is None:
            return
        self.rec[...] = rec
        self.have_record = True
        r = self.rec
        nav = r["nav"]
        x = nav[1:1 + N_STATE]
        phi, theta, psi = float(x[6]), float(x[7]), float(x[8])
        vn, ve, vd = body_to_ned(phi, theta, psi, float(x[3]), float(x[4]), float(x[5]))
        alt_rel = float(nav[NAV_ALT])
        lat, lon, alt = self.ctx.home.to_geodetic(float(x[0]), float(x[1]), alt_rel)
        d = self._d
        d.update(n=float(x[0]), e=float(x[1]), dn=float(x[2]), vn=vn, ve=ve, vd=vd,
                 phi=phi, theta=theta, psi=_wrap_pi(psi), p=float(x[9]), q=float(x[10]),
                 r=float(x[11]), lat=lat, lon=lon, alt=alt, alt_rel=alt_rel,
                 vt=float(nav[NAV_VT]), gs=math.hypot(vn, ve))

    def build(self, msg_id: int) -> M.MAVLink_message | None:
        """The message ``msg_id`` now (None: unsupported, or it needs a record not yet here)."""
        b = self._builders.get(msg_id)
        if b is None or (msg_id in _NEEDS_RECORD and not self.have_record):
            return None
        return b()

    def _ms(self) -> int:
        return int((self.t - self.ctx.t0) * 1000.0) & 0xFFFFFFFF

    def _us(self) -> int:
        return int((self.t - self.ctx.t0) * 1e6) & 0xFFFFFFFFFFFFFFFF

    # ------------------------------------------------------------ builders
    def _b_heartbeat(self) -> M.MAVLink_message:
        if not self.have_record:
            return self.mav.heartbeat_encode(identity.VEHICLE_TYPE, identity.AUTOPILOT,
                                             M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                                             identity.custom_mode(Mode.STANDBY),
                                             M.MAV_STATE_BOOT)
        r = self.rec
        mode, armed = int(r["mode"]), bool(r["armed"])
        return self.mav.heartbeat_encode(identity.VEHICLE_TYPE, identity.AUTOPILOT,
                                         identity.base_mode(mode, armed),
                                         identity.custom_mode(mode),
                                         identity.system_status(mode, armed, int(r["health"])))

    def _b_sys_status(self) -> M.MAVLink_message:
        r = self.rec
        hw = int(r["health"])
        healthy = _PRESENT
        for bits, flags in SYS_STATUS_GROUPS:
            if hw & flags:
                healthy &= ~bits
        enabled = _NAV_BITS | M.MAV_SYS_STATUS_AHRS | M.MAV_SYS_STATUS_PREARM_CHECK
        if bool(r["armed"]):
            enabled |= _CTRL_BITS | M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
        # PREARM_CHECK healthy: the vehicle's pre-arm checks pass (PX4's meaning;
        # MAVSDK's health.is_armable and health_all_ok read it)
        if not bool(r["prearm_ok"]):
            healthy &= ~M.MAV_SYS_STATUS_PREARM_CHECK
        drop, errors = (0, 0)
        if self.ctx.link_quality is not None:
            drop, errors = self.ctx.link_quality()
        return self.mav.sys_status_encode(
            _PRESENT, enabled, healthy, 0, _U16, -1, -1, min(10000, int(drop)),
            min(_U16, int(errors)), min(_U16, int(r["slips"])), min(_U16, int(r["overruns"])),
            min(_U16, int(r["events"])), 0)

    def _b_attitude(self) -> M.MAVLink_message:
        d = self._d
        return self.mav.attitude_encode(self._ms(), d["phi"], d["theta"], d["psi"],
                                        d["p"], d["q"], d["r"])

    def _b_attitude_quaternion(self) -> M.MAVLink_message:
        d = self._d
        w, x, y, z = euler_to_quaternion(d["phi"], d["theta"], d["psi"])
        return self.mav.attitude_quaternion_encode(self._ms(), w, x, y, z, d["p"], d["q"], d["r"])

    def _hdg_cdeg(self) -> int:
        return int(round(math.degrees(self._d["psi"]) * 100.0)) % 36000

    def _b_global_position_int(self) -> M.MAVLink_message:
        d = self._d
        return self.mav.global_position_int_encode(
            self._ms(), _i32(d["lat"] * 1e7), _i32(d["lon"] * 1e7), _i32(d["alt"] * 1000.0),
            _i32(d["alt_rel"] * 1000.0), _i16(d["vn"] * 100.0), _i16(d["ve"] * 100.0),
            _i16(d["vd"] * 100.0), self._hdg_cdeg())

    def _b_gps_raw_int(self) -> M.MAVLink_message:
        d = self._d
        fix = M.GPS_FIX_TYPE_3D_FIX if int(self.rec["nav_status"]) == 0 else M.GPS_FIX_TYPE_NO_FIX
        cog = int(round(math.degrees(math.atan2(d["ve"], d["vn"])) * 100.0)) % 36000
        return self.mav.gps_raw_int_encode(
            self._us(), fix, _i32(d["lat"] * 1e7), _i32(d["lon"] * 1e7),
            _i32(d["alt"] * 1000.0), _U16, _U16, min(_U16 - 1, int(round(d["gs"] * 100.0))),
            cog, 255)

    def _b_local_position_ned(self) -> M.MAVLink_message:
        d = self._d
        return self.mav.local_position_ned_encode(self._ms(), d["n"], d["e"], d["dn"],
                                                  d["vn"], d["ve"], d["vd"])

    def _b_vfr_hud(self) -> M.MAVLink_message:
        d = self._d
        thr = float(self.rec["u_out"][4])
        thr_pct = int(round(100.0 * min(1.0, max(0.0, thr)))) if math.isfinite(thr) else 0
        return self.mav.vfr_hud_encode(d["vt"], d["gs"], self._hdg_cdeg() // 100, thr_pct,
                                       d["alt"], -d["vd"])

    def _b_servo_output_raw(self) -> M.MAVLink_message:
        u = self.rec["u_out"]
        s = self.ctx.servos
        pw = [s[i].pwm(float(u[i])) for i in range(5)]
        return self.mav.servo_output_raw_encode(self._us() & 0xFFFFFFFF, 0, *pw, 0, 0, 0)

    def _b_extended_sys_state(self) -> M.MAVLink_message:
        # the commander's own in-air rule (airspeed or height above its ground)
        air = in_air_nav(self.rec["nav"], self.ctx.in_air)
        landed = M.MAV_LANDED_STATE_IN_AIR if air else M.MAV_LANDED_STATE_ON_GROUND
        return self.mav.extended_sys_state_encode(M.MAV_VTOL_STATE_UNDEFINED, landed)

    def _b_home_position(self) -> M.MAVLink_message:
        h = self.ctx.home
        return self.mav.home_position_encode(
            _i32(h.lat_deg * 1e7), _i32(h.lon_deg * 1e7), _i32(h.alt_m * 1000.0),
            0.0, 0.0, 0.0, (1.0, 0.0, 0.0, 0.0), 0.0, 0.0, 0.0, self._us())

    def _b_named_value_int(self) -> M.MAVLink_message:
        return self.mav.named_value_int_encode(self._ms(), b"HEALTH", int(self.rec["health"]))

    def _b_autopilot_version(self) -> M.MAVLink_message:
        c = self.ctx
        a, b, p = c.version
        sw = ((a & 0xFF) << 24) | ((b & 0xFF) << 16) | ((p & 0xFF) << 8) | FIRMWARE_VERSION_TYPE_DEV
        z8 = (0,) * 8
        return self.mav.autopilot_version_encode(c.capabilities, sw, 0, 0, 0, z8, z8, z8, 0, 0,
                                                 c.uid)
