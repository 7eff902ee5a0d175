"""Telemetry built from a per-tick record, checked against independent numbers."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as M
from pymavlink.quaternion import Quaternion

from flightsw import health as H
from flightsw.commander import InAirConfig, Mode
from flightsw.link import identity
from flightsw.link.streams import MSG_ID, StreamContext, Streams, servo_ranges
from flightsw.record import RECORD_DTYPE
from src_common.geo import GeoOrigin
from src_common.state import NAV_ALT, NAV_VT
from tests.geodesy import meridian_arc as _meridian_arc
from tests.geodesy import vincenty_inverse as _vincenty

DEG = math.pi / 180
RUD, ELV, FMIN, FMAX = 25 * DEG, 20 * DEG, 0.0, 40 * DEG
RATES = {"HEARTBEAT": 1.0, "ATTITUDE": 10.0, "GLOBAL_POSITION_INT": 5.0}


def _streams(lat=45.0, lon=7.0, alt=100.0) -> Streams:
    ctx = StreamContext(home=GeoOrigin(lat, lon, alt), servos=servo_ranges(RUD, ELV, FMIN, FMAX),
                        in_air=InAirConfig(15.0, 5.0, 0.0), t0=0.0)
    return Streams(M.MAVLink(None, srcSystem=1, srcComponent=1), ctx, RATES, 50.0)


def _rec(n=0.0, e=0.0, alt=1000.0, u=100.0, phi=0.0, theta=0.0, psi=0.0, mode=Mode.HOLD,
         armed=True, health=0):
    r = np.zeros((), dtype=RECORD_DTYPE)
    x = r["nav"][1:13]
    x[0], x[1], x[2], x[3] = n, e, -alt, u
    x[6], x[7], x[8] = phi, theta, psi
    r["nav"][NAV_ALT] = alt
    r["nav"][NAV_VT] = u
    r["mode"], r["armed"], r["health"] = int(mode), armed, health
    return r


def _wire(msg):
    """Pack and decode as a ground station would (field scaling, types)."""
    mav = M.MAVLink(None, srcSystem=1, srcComponent=1)
    return M.MAVLink(None).decode(bytearray(msg.pack(mav)))


def test_global_position_north_offset_matches_the_meridian_arc():
    s = _streams(lat=45.0, lon=7.0, alt=100.0)
    s.update(_rec(n=5000.0, alt=0.0), 1.0)
    m = _wire(s.build(MSG_ID["GLOBAL_POSITION_INT"]))
    lat = m.lat * 1e-7
    assert m.lon == 70000000
    # at the aircraft's altitude (home 100 m AMSL): 1e-7 deg is 1.1 cm
    assert _meridian_arc(45.0, lat, h=100.0) == pytest.approx(5000.0, abs=0.012)


def test_global_position_diagonal_offset_matches_the_geodesic():
    s = _streams(lat=45.0, lon=7.0, alt=0.0)
    s.update(_rec(n=3000.0, e=4000.0, alt=0.0), 1.0)
    m = _wire(s.build(MSG_ID["GLOBAL_POSITION_INT"]))
    d, az = _vincenty(45.0, 7.0, m.lat * 1e-7, m.lon * 1e-7)
    assert d == pytest.approx(5000.0, abs=0.012)
    assert az == pytest.approx(math.atan2(4000.0, 3000.0), abs=3e-6)
    # haversine on the mean sphere: within its own 0.5 % approximation
    p1, p2 = math.radians(45.0), math.radians(m.lat * 1e-7)
    dl = math.radians(m.lon * 1e-7 - 7.0)
    h = math.sin((p2 - p1) / 2) ** 2 + math.cos(p1) * math.cos(p2) * math.sin(dl / 2) ** 2
    assert 2 * 6371008.8 * math.asin(math.sqrt(h)) == pytest.approx(5000.0, rel=5e-3)


def test_altitudes_and_velocity():
    s = _streams(alt=100.0)
    s.update(_rec(alt=1000.0, u=100.0, theta=0.1, psi=math.pi / 2), 2.5)
    g = _wire(s.build(MSG_ID["GLOBAL_POSITION_INT"]))
    assert g.alt == 1100000 and g.relative_alt == 1000000  # mm AMSL, mm above home
    assert g.time_boot_ms == 2500
    assert g.hdg == 9000
    # body u along heading 90 deg, pitched up 0.1 rad: east and up
    assert g.vx == 0 and g.vy == round(100 * 100 * math.cos(0.1))
    assert g.vz == round(-100 * 100 * math.sin(0.1))
    loc = _wire(s.build(MSG_ID["LOCAL_POSITION_NED"]))
    assert loc.z == pytest.approx(-1000.0) and loc.vy == pytest.approx(100 * math.cos(0.1))
    hud = _wire(s.build(M.MAVLINK_MSG_ID_VFR_HUD))
    assert hud.airspeed == pytest.approx(100.0) and hud.heading == 90
    assert hud.climb == pytest.approx(100 * math.sin(0.1), rel=1e-6)
    assert hud.alt == pytest.approx(1100.0)


def test_attitude_quaternion_matches_pymavlink():
    s = _streams()
    phi, theta, psi = 0.3, -0.2, 2.5
    s.update(_rec(phi=phi, theta=theta, psi=psi), 0.0)
    q = _wire(s.build(MSG_ID["ATTITUDE_QUATERNION"]))
    ref = Quaternion([phi, theta, psi]).q
    sign = 1 if ref[0] * q.q1 >= 0 else -1
    assert [q.q1, q.q2, q.q3, q.q4] == pytest.approx([sign * c for c in ref], abs=1e-6)
    a = _wire(s.build(MSG_ID["ATTITUDE"]))
    assert (a.roll, a.pitch, a.yaw) == pytest.approx((phi, theta, psi), abs=1e-6)


def test_heartbeat_decodes_with_pymavlink_px4_modes():
    s = _streams()
    for mode, name in ((Mode.MISSION, "MISSION"), (Mode.HOLD, "LOITER")):
        s.update(_rec(mode=mode, armed=True), 0.0)
        hb = _wire(s.build(M.MAVLINK_MSG_ID_HEARTBEAT))
        assert hb.autopilot == M.MAV_AUTOPILOT_PX4 and hb.type == M.MAV_TYPE_FIXED_WING
        assert mavutil.mode_string_v10(hb) == name
        assert hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
        assert hb.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        assert hb.system_status == M.MAV_STATE_ACTIVE
    s.update(_rec(mode=Mode.STANDBY, armed=False), 0.0)
    hb = _wire(s.build(M.MAVLINK_MSG_ID_HEARTBEAT))
    assert not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
    assert (hb.custom_mode >> 16) & 0xFF == mavutil.PX4_CUSTOM_MAIN_MODE_AUTO
    assert hb.custom_mode >> 24 == mavutil.PX4_CUSTOM_SUB_MODE_AUTO_READY
    assert hb.system_status == M.MAV_STATE_STANDBY
    s.update(_rec(mode=Mode.TERMINATE, armed=True), 0.0)
    hb = _wire(s.build(M.MAVLINK_MSG_ID_HEARTBEAT))
    assert hb.custom_mode == 10 << 16 and identity.mode_name(hb.custom_mode) == "TERMINATION"
    assert hb.system_status == M.MAV_STATE_FLIGHT_TERMINATION
    s.update(_rec(mode=Mode.HOLD, health=H.NAV_TIMEOUT), 0.0)
    assert _wire(s.build(M.MAVLINK_MSG_ID_HEARTBEAT)).system_status == M.MAV_STATE_CRITICAL


def test_mode_requests_round_trip_through_pymavlink_px4_map():
    for name, mode in (("MISSION", Mode.MISSION), ("LOITER", Mode.HOLD)):
        base, main, sub = mavutil.px4_map[name]
        assert identity.decode_mode_request(base, main, sub) == mode
    with pytest.raises(identity.ModeRequestError, match="POSCTL not available"):
        identity.decode_mode_request(*mavutil.px4_map["POSCTL"])
    with pytest.raises(identity.ModeRequestError, match="CUSTOM_MODE_ENABLED"):
        identity.decode_mode_request(0, 4, 4)
    with pytest.raises(identity.ModeRequestError, match="integers"):
        identity.decode_mode_request(1, math.nan, 4)


def test_servo_output_pwm_over_the_limits():
    s = _streams()
    r = _rec()
    r["u_out"][:] = [RUD, -ELV, 0.0, FMAX / 2, 0.25]
    s.update(r, 0.0)
    m = _wire(s.build(MSG_ID["SERVO_OUTPUT_RAW"]))
    assert (m.servo1_raw, m.servo2_raw, m.servo3_raw, m.servo4_raw, m.servo5_raw) == (
        2000, 1000, 1500, 1500, 1250)
    r["u_out"][:] = [-2 * RUD, ELV / 2, math.nan, FMIN, 1.0]
    s.update(r, 0.0)
    m = _wire(s.build(MSG_ID["SERVO_OUTPUT_RAW"]))
    assert (m.servo1_raw, m.servo2_raw, m.servo3_raw, m.servo4_raw, m.servo5_raw) == (
        1000, 1750, 0, 1000, 2000)


def test_landed_state_and_health():
    s = _streams()
    s.update(_rec(u=100.0, alt=1000.0), 0.0)
    assert _wire(s.build(MSG_ID["EXTENDED_SYS_STATE"])).landed_state == M.MAV_LANDED_STATE_IN_AIR
    s.update(_rec(u=0.0, alt=0.0, armed=False, mode=Mode.STANDBY), 0.0)
    assert (_wire(s.build(MSG_ID["EXTENDED_SYS_STATE"])).landed_state
            == M.MAV_LANDED_STATE_ON_GROUND)
    word = H.NAV_TIMEOUT | H.ALLOC_UNMET
    s.update(_rec(health=word), 0.0)
    ss = _wire(s.build(MSG_ID["SYS_STATUS"]))
    assert ss.onboard_control_sensors_present & M.MAV_SYS_STATUS_SENSOR_GPS
    assert not ss.onboard_control_sensors_health & M.MAV_SYS_STATUS_SENSOR_GPS
    assert not ss.onboard_control_sensors_health & M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    assert ss.onboard_control_sensors_health & M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
    nv = _wire(s.build(MSG_ID["NAMED_VALUE_INT"]))
    assert nv.name == "HEALTH" and nv.value == word


def test_sys_status_prearm_check_follows_the_vehicles_prearm_verdict():
    """MAV_SYS_STATUS_PREARM_CHECK: present and enabled; healthy when the
    pre-arm checks pass (what MAVSDK's health.is_armable reads)."""
    s = _streams()
    r = _rec(armed=False, mode=Mode.STANDBY)
    for ok in (False, True):
        r["prearm_ok"] = ok
        s.update(r, 0.0)
        ss = _wire(s.build(MSG_ID["SYS_STATUS"]))
        bit = M.MAV_SYS_STATUS_PREARM_CHECK
        assert ss.onboard_control_sensors_present & bit
        assert ss.onboard_control_sensors_enabled & bit
        assert bool(ss.onboard_control_sensors_health & bit) is ok


def test_schedule_rates_and_set_interval():
    s = _streams()
    s.update(_rec(), 0.0)

    def count(t0, t1, mid, dt=0.02):
        n = 0
        for k in range(round((t1 - t0) / dt)):
            n += s.due(t0 + k * dt).count(mid)
        return n

    att = MSG_ID["ATTITUDE"]
    assert count(0.0, 10.0, att) == 100
    assert s.set_interval(att, 200000, 10.0) == ""
    assert count(10.0, 20.0, att) == 50
    assert s.interval_us(att) == 200000
    assert s.set_interval(att, -1, 20.0) == ""
    assert count(20.0, 30.0, att) == 0 and s.interval_us(att) == -1
    assert s.set_interval(att, 0, 30.0) == ""
    assert count(30.0, 40.0, att) == 100
    assert "faster than 50 Hz" in s.set_interval(att, 10000, 40.0)
    assert s.set_interval(M.MAVLINK_MSG_ID_ODOMETRY, 1e5, 40.0) == "unsupported"
    # on request only by default
    assert count(40.0, 50.0, MSG_ID["AUTOPILOT_VERSION"]) == 0
