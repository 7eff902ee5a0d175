"""Guidance references: smooth leg changes, descents, the 300 s turn, mission validation."""

from __future__ import annotations

import math

import numpy as np
import pytest
import yaml

from flightsw.guidance import (
    DEG,
    FF_ALT,
    FF_ALT_ACCEL,
    FF_ALT_JERK,
    FF_ALT_RATE,
    FF_BANK,
    FF_GAMMA,
    FF_LEG,
    FF_TRACK,
    FF_TURN_ACCEL,
    FF_TURN_RATE,
    Guidance,
    Mission,
    load_mission,
)
from src_common.config import ConfigError, config_dir

MISSIONS = ("default", "thesis_descent_10", "thesis_descent_2p7", "thesis_turn")


def sample(g: Guidance, t: float) -> tuple[np.ndarray, np.ndarray]:
    x, f = g.reference(t)
    return x.copy(), f.copy()


def dcm_body_to_ned(phi: float, theta: float, psi: float) -> np.ndarray:
    cf, sf, ct, st, cp, sp = (math.cos(phi), math.sin(phi), math.cos(theta), math.sin(theta),
                              math.cos(psi), math.sin(psi))
    return np.array([
        [ct * cp, sf * st * cp - cf * sp, cf * st * cp + sf * sp],
        [ct * sp, sf * st * sp + cf * cp, cf * st * sp - sf * cp],
        [-st, sf * ct, cf * ct],
    ])


def mission_dict(name: str = "default") -> dict:
    return yaml.safe_load((config_dir() / "missions" / f"{name}.yaml").read_text())


@pytest.mark.parametrize("name", MISSIONS)
def test_shipped_missions_load(name):
    m = load_mission(name)
    assert m.duration_s > 0 and len(m.legs) >= 2


@pytest.mark.parametrize("name", MISSIONS)
def test_continuous_at_every_joint(name):
    """Altitude, its rate, acceleration and jerk, position and attitude: no steps."""
    g = Guidance(name)
    joints = g.mission.segments[1:, 0]
    e = 1e-7
    for tj in joints:
        a, fa = sample(g, tj - e)
        b, fb = sample(g, tj + e)
        assert abs(fa[FF_ALT] - fb[FF_ALT]) < 1e-4
        for k in (FF_ALT_RATE, FF_ALT_ACCEL, FF_ALT_JERK, FF_TURN_RATE, FF_TURN_ACCEL,
                  FF_BANK):
            assert abs(fa[k] - fb[k]) < 1e-5, (tj, k, fa[k], fb[k])
        assert np.all(np.abs(a[:3] - b[:3]) < 1e-4)  # 140 m/s * 2e-7 s
        assert np.all(np.abs(a[3:] - b[3:]) < 1e-5)


@pytest.mark.parametrize("name", MISSIONS)
def test_rate_limits_respected_and_derivatives_consistent(name):
    g = Guidance(name)
    m = g.mission
    sm = m.smoothing
    ts = np.arange(0.0, m.duration_s + 20.0, 0.05)
    F = np.array([sample(g, t)[1] for t in ts])
    X = np.array([sample(g, t)[0] for t in ts])
    assert np.all(np.abs(F[:, FF_ALT_ACCEL]) <= sm.vertical_accel_max * (1 + 1e-9))
    assert np.all(np.abs(F[:, FF_ALT_JERK]) <= sm.vertical_jerk_max * (1 + 1e-9))
    assert np.all(np.abs(F[:, FF_TURN_ACCEL]) <= sm.turn_accel_max * (1 + 1e-9))
    # the reported rates are the derivatives of the reported values
    dt = ts[1] - ts[0]
    np.testing.assert_allclose(np.gradient(F[:, FF_ALT], dt)[1:-1], F[1:-1, FF_ALT_RATE],
                               atol=2e-3)
    np.testing.assert_allclose(np.gradient(F[:, FF_ALT_RATE], dt)[1:-1], F[1:-1, FF_ALT_ACCEL],
                               atol=2e-3)
    np.testing.assert_allclose(np.gradient(F[:, FF_TRACK], dt)[1:-1], F[1:-1, FF_TURN_RATE],
                               atol=1e-6)
    # positions are the integral of the path velocity
    vh = m.airspeed * np.cos(F[:, FF_GAMMA])
    np.testing.assert_allclose(np.gradient(X[:, 0], dt)[1:-1],
                               (vh * np.cos(F[:, FF_TRACK]))[1:-1], atol=2e-3)
    np.testing.assert_allclose(np.gradient(X[:, 1], dt)[1:-1],
                               (vh * np.sin(F[:, FF_TRACK]))[1:-1], atol=2e-3)


@pytest.mark.parametrize("name", MISSIONS)
def test_body_velocity_and_rates_consistent_with_path(name):
    """R(phi, theta, psi) [U V W] is the path velocity; PQR from the Euler rates."""
    g = Guidance(name)
    for t in np.linspace(0, g.mission.duration_s, 97):
        x, f = sample(g, t)
        v_ned = dcm_body_to_ned(x[6], x[7], x[8]) @ x[3:6]
        V, gam, chi = f[8], f[FF_GAMMA], f[FF_TRACK]
        expect = V * np.array([math.cos(gam) * math.cos(chi), math.cos(gam) * math.sin(chi),
                               -math.sin(gam)])
        np.testing.assert_allclose(v_ned, expect, atol=1e-9)
        assert x[4] == 0.0  # coordinated: no sideslip


def test_descent_10_reaches_1000_m_at_commanded_rate():
    g = Guidance("thesis_descent_10")
    m = g.mission
    leg = m.legs[1]
    t0, t1 = m.leg_start_s[1], m.leg_start_s[2]
    assert t0 == 15.0
    assert t1 - t0 == pytest.approx(4000.0 / 10.0 + leg.blend_s)
    _, f = sample(g, t1)
    assert f[FF_ALT] == pytest.approx(1000.0, abs=1e-9)
    assert f[FF_ALT_RATE] == 0.0 and f[FF_ALT_ACCEL] == pytest.approx(0.0, abs=1e-12)
    for t in np.linspace(t0 + leg.blend_s, t1 - leg.blend_s, 50):
        assert sample(g, t)[1][FF_ALT_RATE] == pytest.approx(-10.0, abs=1e-12)
    # ... and stays there
    assert sample(g, t1 + 1000.0)[1][FF_ALT] == pytest.approx(1000.0, abs=1e-9)
    assert sample(g, 10.0)[1][FF_ALT] == 5000.0


def test_descent_2p7_for_300_m():
    g = Guidance("thesis_descent_2p7")
    m = g.mission
    leg = m.legs[1]
    _, f = sample(g, m.leg_start_s[2])
    assert f[FF_ALT] == pytest.approx(4700.0, abs=1e-9)
    mid = m.leg_start_s[1] + 0.5 * leg.duration_s
    assert sample(g, mid)[1][FF_ALT_RATE] == pytest.approx(-2.7, abs=1e-12)
    # the flight-path angle of a 2.7 m/s descent at 140.2 m/s
    assert sample(g, mid)[1][FF_GAMMA] == pytest.approx(-math.asin(2.7 / 140.2), abs=1e-12)


def test_turn_closes_circle_in_period_with_right_radius_and_bank():
    d = mission_dict("thesis_turn")
    d["legs"][1]["heading_change_deg"] = 720.0  # two circles: a full period at steady rate
    g = Guidance(Mission.from_dict(d, "two_circles"))
    m = g.mission
    V, T = m.airspeed, 300.0
    omega = 2 * math.pi / T
    t0 = m.leg_start_s[1] + m.legs[1].blend_s + 1.0
    a, fa = sample(g, t0)
    b, fb = sample(g, t0 + T)
    np.testing.assert_allclose(a[:3], b[:3], atol=1e-6)  # back where it was, one period on
    assert fb[FF_TRACK] - fa[FF_TRACK] == pytest.approx(2 * math.pi, abs=1e-9)
    # radius from the circle through three points
    pts = np.array([sample(g, t0 + s)[0][:2] for s in (0.0, 70.0, 160.0)])
    A = 2 * (pts[1:] - pts[0])
    c = np.linalg.solve(A, np.sum(pts[1:] ** 2 - pts[0] ** 2, axis=1))
    radius = np.linalg.norm(pts - c, axis=1)
    np.testing.assert_allclose(radius, V * T / (2 * math.pi), rtol=1e-9)
    # bank of a coordinated level turn: atan(V omega / g); 16.67 deg at 140.2 m/s
    bank = math.atan(V * omega / m.gravity)
    assert fa[FF_BANK] == pytest.approx(bank, abs=1e-12)
    assert bank / DEG == pytest.approx(16.67, abs=0.01)
    # steady-turn body rates from the Euler-rate kinematics
    phi, th = a[6], a[7]
    np.testing.assert_allclose(a[9:12], omega * np.array(
        [-math.sin(th), math.cos(th) * math.sin(phi), math.cos(th) * math.cos(phi)]),
        atol=1e-12)
    assert a[6] > 0 and a[11] > 0  # right turn: right bank, nose-right yaw rate


def test_trim_callable_sets_pitch():
    calls = []

    def trim(V, h, gamma, bank):
        calls.append((V, h, gamma, bank))
        return 0.05 / math.cos(bank)  # more alpha in the turn

    g = Guidance("thesis_turn", trim=trim)
    x, _ = g.reference(5.0)
    assert x[7] == pytest.approx(0.05, abs=1e-12)  # level: theta = alpha
    assert x[5] == pytest.approx(140.2 * math.sin(0.05))
    assert calls


def test_reference_writes_into_the_same_arrays_and_ignores_nan():
    g = Guidance("default")
    x1, f1 = g.reference(10.0)
    keep = x1.copy()
    x2, f2 = g.reference(float("nan"))
    assert x1 is x2 and f1 is f2
    np.testing.assert_array_equal(x2, keep)
    x3, _ = g.reference(-5.0)
    assert x3[2] == -5000.0 and x3[0] == 0.0
    # going back in time works too (segment search both ways)
    a = sample(g, 300.0)[0]
    g.reference(20.0)
    np.testing.assert_array_equal(sample(g, 300.0)[0], a)


@pytest.mark.parametrize("edit, key", [
    (lambda d: d["legs"][1].update(type="loop"), "legs[1].type"),
    (lambda d: d["legs"][1].update(rate_m_s=-10.0), "legs[1].rate_m_s"),
    (lambda d: d["legs"][0].pop("duration_s"), "legs[0].duration_s"),
    (lambda d: d["start"].pop("altitude_m"), "start.altitude_m"),
    (lambda d: d["legs"][1].update(by_m=6000.0), "legs[1].by_m"),
    (lambda d: d["legs"][1].update(by_m=20.0), "legs[1].by_m"),
    (lambda d: d["legs"][3].update(period_s=30.0), "legs[3].period_s"),
    (lambda d: d["legs"][3].update(perod_s=30.0), "legs[3].perod_s"),
    (lambda d: d["legs"][1].update(to_altitude_m=4000.0), "legs[1].to_altitude_m"),
    (lambda d: d.update(legs=[]), "legs"),
    (lambda d: d["smoothing"].pop("vertical_jerk_max_m_s3"), "smoothing.vertical_jerk_max_m_s3"),
])
def test_bad_mission_rejected_whole_and_previous_kept(tmp_path, edit, key):
    g = Guidance("thesis_turn")
    before = g.mission
    x_before = sample(g, 100.0)[0]
    d = mission_dict("default")
    edit(d)
    p = tmp_path / "bad.yaml"
    p.write_text(yaml.safe_dump(d))
    with pytest.raises(ConfigError) as exc:
        g.load(p)
    assert exc.value.key == key, str(exc.value)
    assert str(p) in str(exc.value)
    assert g.mission is before
    np.testing.assert_array_equal(sample(g, 100.0)[0], x_before)


def test_good_mission_replaces():
    g = Guidance("thesis_turn")
    m = g.load("thesis_descent_2p7")
    assert g.mission is m and m.name == "thesis-descent-2p7"


# ---- modes and bumpless switches (hold, mission start, engagement capture)

G0 = 9.80665


def nav_state(V: float, alpha: float, north: float = 0.0, east: float = 0.0,
              alt: float = 5000.0, psi: float = 0.0, phi: float = 0.0, gamma: float = 0.0,
              gust_body=(0.0, 0.0, 0.0)) -> np.ndarray:
    """A nav vector (src_common.state layout) of an aircraft flying ``V`` through the air
    on flight path ``gamma``, wings at ``phi``, zero sideslip, inside an air mass moving
    at ``gust_body`` (body axes): its inertial velocity is the air-relative one plus that."""
    nav = np.zeros(26)
    theta = gamma + alpha  # wings level (the banked test sets its own attitude)
    gb = np.asarray(gust_body, float)
    nav[1:13] = [north, east, -alt, V * math.cos(alpha) + gb[0], gb[1],
                 V * math.sin(alpha) + gb[2], phi, theta, psi, 0.0, 0.0, 0.0]
    nav[13], nav[14], nav[15] = alpha, 0.0, V  # alpha, beta, airspeed
    return nav


def ned_velocity(x: np.ndarray) -> np.ndarray:
    return dcm_body_to_ned(x[6], x[7], x[8]) @ x[3:6]


def test_capture_time_is_the_hand_computed_bound():
    from flightsw.guidance import capture_time

    # a velocity offset alone: max(3.9402 v / a, sqrt(36 v / j)); 5 m/s within 5 m/s^2,
    # 10 m/s^3: the jerk binds, T = sqrt(18) s
    assert capture_time(0.0, 5.0, 5.0, 10.0) == pytest.approx(math.sqrt(18.0), rel=1e-12)
    assert capture_time(0.0, 5.0, 1.0, 10.0) == pytest.approx(3.9402339529697 * 5.0, rel=1e-9)
    # a position offset alone: max(sqrt(5.7735 d / a), cbrt(60 d / j))
    assert capture_time(100.0, 0.0, 1.0, 0.5) == pytest.approx(
        max(math.sqrt(10 / math.sqrt(3) * 100.0), (60 * 100.0 / 0.5) ** (1 / 3)), rel=1e-9)
    assert capture_time(0.0, 0.0, 1.0, 1.0) == 0.0


def test_hold_from_level_flight_is_level_at_the_entry_state():
    g = Guidance("default")
    a = g.mission.alpha_rad
    nav = nav_state(150.0, a, north=1000.0, east=-2000.0, alt=4321.0, psi=30 * DEG)
    t0 = 37.5
    g.enter_hold(t0, nav)
    assert g.mode == "hold" and not g.mission_done(t0 + 1e4)
    x, f = sample(g, t0)
    np.testing.assert_allclose(x[:9], nav[1:10], atol=1e-9)  # starts at the aircraft
    # ... and is straight and level there at 150 m/s on 30 deg
    for dt in (0.0, 10.0, 300.0):
        x, f = sample(g, t0 + dt)
        assert f[FF_ALT] == pytest.approx(4321.0, abs=1e-9) and x[2] == pytest.approx(-4321.0)
        assert f[FF_TRACK] == pytest.approx(30 * DEG, abs=1e-12)
        assert f[8] == 150.0 and f[FF_BANK] == 0.0
        np.testing.assert_allclose(x[:2], [1000.0 + 150.0 * dt * math.cos(30 * DEG),
                                           -2000.0 + 150.0 * dt * math.sin(30 * DEG)],
                                   atol=1e-6)
        np.testing.assert_allclose(ned_velocity(x), [150.0 * math.cos(30 * DEG),
                                                     150.0 * math.sin(30 * DEG), 0.0],
                                   atol=1e-9)


def test_hold_entered_in_a_climb_levels_off_within_the_smoothing_limits():
    g = Guidance("default")
    sm = g.mission.smoothing
    V, a = 140.2, g.mission.alpha_rad
    gam = math.asin(5.0 / V)  # climbing at 5 m/s
    nav = nav_state(V, a, alt=4000.0, gamma=gam)
    g.enter_hold(0.0, nav)
    x, f = sample(g, 0.0)
    np.testing.assert_allclose(x[:9], nav[1:10], atol=1e-9)
    assert f[FF_ALT_RATE] == pytest.approx(5.0, abs=1e-9)
    # the quintic level-off: 5 m/s in max(15/8 * 5 / 1, sqrt(10/sqrt(3) * 5 / 0.5)) = 9.375 s,
    # climbing 5 * 9.375 / 2 m on the way
    T = 9.375
    for t in (T, T + 100.0):
        _, f = sample(g, t)
        assert f[FF_ALT] == pytest.approx(4000.0 + 5.0 * T / 2, abs=1e-6)
        assert f[FF_ALT_RATE] == pytest.approx(0.0, abs=1e-12)
    F = np.array([sample(g, t)[1] for t in np.arange(0.0, T + 1.0, 0.01)])
    assert np.max(np.abs(F[:, FF_ALT_ACCEL])) <= sm.vertical_accel_max * (1 + 1e-9)
    assert np.max(np.abs(F[:, FF_ALT_JERK])) <= sm.vertical_jerk_max * (1 + 1e-9)


def test_hold_entered_in_a_turn_rolls_out_on_the_turned_track():
    g = Guidance("default")
    sm = g.mission.smoothing
    V, a = 140.2, g.mission.alpha_rad
    w = 2 * math.pi / 300.0  # the thesis' 300 s turn
    phi = math.atan(V * w / G0)
    nav = nav_state(V, a, psi=0.0, phi=phi)
    # a banked body at incidence flies a little off its nose: start from the
    # reference's own attitude of that coordinated turn so only the roll-out is tested
    d = mission_dict("thesis_turn")
    turn = Guidance(Mission.from_dict(d, "turn"))
    xt, _ = sample(turn, turn.mission.leg_start_s[1] + turn.mission.legs[1].blend_s + 5.0)
    nav[7:10] = xt[6:9]
    nav[4:7] = xt[3:6]
    g.enter_hold(0.0, nav)
    x, f = sample(g, 0.0)
    np.testing.assert_allclose(x[6:9], nav[7:10], atol=1e-9)  # bank and heading continuous
    assert f[FF_TURN_RATE] == pytest.approx(w, rel=1e-9)
    T = max(15 / 8 * w / sm.turn_accel_max, math.sqrt(10 / math.sqrt(3) * w / sm.turn_jerk_max))
    _, f = sample(g, T + 50.0)
    track0 = math.atan2(*ned_velocity(xt)[1::-1])
    assert f[FF_TRACK] == pytest.approx(track0 + w * T / 2, abs=1e-9)
    assert f[FF_BANK] == 0.0 and f[FF_TURN_RATE] == 0.0


def test_mode_change_while_flying_continues_the_reference():
    """Mission -> hold mid-descent without nav: the reference is continuous at the
    switch (position, velocity, attitude), then levels off from the descent."""
    g = Guidance("default")
    m = g.mission
    sm = m.smoothing
    t = m.leg_start_s[1] + 30.0  # in the 10 m/s descent
    before = sample(g, t)[0]
    h = sample(g, t)[1][FF_ALT]
    g.enter_hold(t, None)
    x, f = sample(g, t)
    np.testing.assert_allclose(x[:3], before[:3], atol=1e-9)
    np.testing.assert_allclose(ned_velocity(x), ned_velocity(before), atol=1e-9)
    np.testing.assert_allclose(x[6:9], before[6:9], atol=1e-12)
    # a hair later: still continuous (no jump hidden in the first tick)
    a, _ = sample(g, t + 1e-4)
    assert np.all(np.abs(a[:3] - x[:3]) < 0.02) and np.all(np.abs(a[3:9] - x[3:9]) < 1e-5)
    T = max(15 / 8 * 10.0 / sm.vertical_accel_max,
            math.sqrt(10 / math.sqrt(3) * 10.0 / sm.vertical_jerk_max))  # 18.75 s
    _, f = sample(g, t + T + 5.0)
    assert f[FF_ALT] == pytest.approx(h - 10.0 * T / 2, abs=1e-6)
    assert f[FF_ALT_RATE] == 0.0
    # and back to the mission: continuous again, flown from its start where the hold is
    xh = sample(g, t + 60.0)[0]
    g.start_mission(t + 60.0, None)
    assert g.mode == "mission"
    x, f = sample(g, t + 60.0)
    np.testing.assert_allclose(x[:3], xh[:3], atol=1e-6)
    np.testing.assert_allclose(ned_velocity(x), ned_velocity(xh), atol=1e-6)
    np.testing.assert_allclose(x[6:9], xh[6:9], atol=1e-9)


def test_mission_started_from_the_current_state_is_anchored_there():
    g = Guidance("default")
    m = g.mission
    V, a = m.airspeed, m.alpha_rad
    t0 = 100.0
    nav = nav_state(V, a, north=500.0, east=700.0, alt=5000.0, psi=90 * DEG)
    g.start_mission(t0, nav)
    assert g.mode == "mission"
    x, f = sample(g, t0)
    np.testing.assert_allclose(x[:9], nav[1:10], atol=1e-9)
    # the first leg (15 s level) now runs east from (500, 700)
    x, f = sample(g, t0 + 10.0)
    np.testing.assert_allclose(x[:3], [500.0, 700.0 + V * 10.0, -5000.0], atol=1e-6)
    assert f[FF_TRACK] == pytest.approx(90 * DEG, abs=1e-12)
    assert sample(g, t0 + 16.0)[1][FF_LEG] == 1  # the descent, 15 s after the start
    assert not g.mission_done(t0 + m.duration_s - 1.0)
    assert g.mission_done(t0 + m.duration_s)


def test_mission_started_off_its_altitude_is_captured_onto_it():
    g = Guidance("thesis_hold")
    m = g.mission
    sm = m.smoothing
    nav = nav_state(m.airspeed, m.alpha_rad, alt=5040.0)
    g.start_mission(0.0, nav)
    x, f = sample(g, 0.0)
    assert f[FF_ALT] == pytest.approx(5040.0, abs=1e-9)
    # 40 m within 1 m/s^2 and 0.5 m/s^3: max(sqrt(5.7735 * 40), cbrt(60 * 40 / 0.5)) s
    T = max(math.sqrt(10 / math.sqrt(3) * 40.0 / sm.vertical_accel_max),
            (60 * 40.0 / sm.vertical_jerk_max) ** (1 / 3))
    F = np.array([sample(g, t)[1] for t in np.arange(0.0, T + 0.5, 0.01)])
    assert np.max(np.abs(F[:, FF_ALT_ACCEL])) <= sm.vertical_accel_max * (1 + 1e-9)
    assert np.all(np.diff(F[:, FF_ALT]) <= 1e-12)  # straight down onto it, no overshoot
    assert sample(g, T)[1][FF_ALT] == 5000.0


def test_engagement_inside_a_gust_moves_with_the_air_then_returns():
    """The aircraft trimmed in a 4 m/s updraft and a 3 m/s side gust: the reference
    starts with its inertial velocity, hands the air-mass velocity to the controller
    (gust_ref), keeps the attitude, and is back on the path after the capture."""
    g = Guidance("thesis_hold")
    m = g.mission
    cp = m.capture
    V, a = m.airspeed, m.alpha_rad
    # updraft of 4 m/s (NED down -4) and 3 m/s to the right, in body axes at theta = a
    gust_ned = np.array([0.0, 3.0, -4.0])
    gb = dcm_body_to_ned(0.0, a, 0.0).T @ gust_ned
    nav = nav_state(V, a, gust_body=gb)
    assert g.engage(0.0, nav)
    x, f = sample(g, 0.0)
    np.testing.assert_allclose(x[:12], nav[1:13], atol=1e-9)
    np.testing.assert_allclose(g.gust_ref, gb, atol=1e-12)
    np.testing.assert_allclose(ned_velocity(x), [V, 3.0, -4.0], atol=1e-9)
    # vertical: 4 m/s stopped within the air limits; the reference's climb peaks at
    # 16/81 v T (the return profile's peak, x = 1/3) and comes back
    Tu = max(3.9402339529697 * 4.0 / cp.air_vertical_accel_max,
             math.sqrt(36 * 4.0 / cp.air_vertical_jerk_max))
    ts = np.arange(0.0, Tu + 0.01, 0.005)
    F = np.array([sample(g, t)[1] for t in ts])
    assert F[:, FF_ALT].max() - 5000.0 == pytest.approx(16 / 81 * 4.0 * Tu, rel=1e-4)
    assert np.max(np.abs(F[:, FF_ALT_ACCEL])) <= cp.air_vertical_accel_max * (1 + 1e-9)
    assert np.max(np.abs(F[:, FF_ALT_JERK])) <= cp.air_vertical_jerk_max * (1 + 1e-9)
    assert np.all(np.abs(F[:, FF_GAMMA]) < 1e-12)  # the air mass does not tilt the path
    # lateral: within the horizontal limits, longer; the attitude never moves
    Tc = max(3.9402339529697 * 3.0 / cp.horizontal_accel_max,
             math.sqrt(36 * 3.0 / cp.horizontal_jerk_max))
    X = np.array([sample(g, t)[0] for t in np.arange(0.0, Tc, 0.1)])
    np.testing.assert_allclose(X[:, 6:9], np.tile(nav[7:10], (len(X), 1)), atol=1e-9)
    x, f = sample(g, Tc + 0.01)
    assert not g.gust_ref.any()
    np.testing.assert_allclose(x[:3], [V * (Tc + 0.01), 0.0, -5000.0], atol=1e-6)


def test_capture_reference_is_kinematically_consistent():
    """During a capture the reported rates are the derivatives of the reported values."""
    g = Guidance("default")
    m = g.mission
    gust_ned = np.array([-2.0, 1.5, -3.0])
    gb = dcm_body_to_ned(0.0, m.alpha_rad, 0.0).T @ gust_ned
    nav = nav_state(m.airspeed + 3.0, m.alpha_rad, north=20.0, east=-5.0, alt=5010.0,
                    gamma=math.asin(2.0 / m.airspeed), gust_body=gb)
    g.engage(0.0, nav)
    dt = 0.01
    ts = np.arange(0.0, 25.0, dt)
    S = [sample(g, t) for t in ts]
    X = np.array([s[0] for s in S])
    F = np.array([s[1] for s in S])
    V_ned = np.array([ned_velocity(x) for x in X])
    for i in range(3):
        np.testing.assert_allclose(np.gradient(X[:, i], dt)[1:-1], V_ned[1:-1, i], atol=2e-3)
    np.testing.assert_allclose(np.gradient(F[:, FF_ALT], dt)[1:-1], F[1:-1, FF_ALT_RATE],
                               atol=2e-3)
    np.testing.assert_allclose(np.gradient(F[:, FF_ALT_RATE], dt)[1:-1],
                               F[1:-1, FF_ALT_ACCEL], atol=2e-2)  # C2: jerk steps
    np.testing.assert_allclose(-X[:, 2], F[:, FF_ALT], atol=1e-9)


def test_a_state_that_is_no_state_is_not_captured():
    g = Guidance("default")
    before = sample(g, 3.0)[0]
    nav = nav_state(140.2, g.mission.alpha_rad)
    nav[15] = float("nan")  # no airspeed
    assert not g.engage(3.0, nav)
    np.testing.assert_array_equal(sample(g, 3.0)[0], before)
    g.enter_hold(3.0, nav)  # falls back on the reference
    np.testing.assert_allclose(sample(g, 3.0)[0][:9], before[:9], atol=1e-9)


def test_mission_started_at_its_own_start_is_the_first_engagement_bit_for_bit():
    # what an application that starts the mission at engagement flies must be
    # what the chain's implicit first-tick engagement flies (the scenario figures)
    m = load_mission("default")
    gb = dcm_body_to_ned(0.0, m.alpha_rad, 0.0).T @ np.array([0.0, 3.0, -4.0])
    nav = nav_state(m.airspeed, m.alpha_rad, gust_body=gb)
    a, b = Guidance(m), Guidance(m)
    a.engage(0.0, nav)
    b.start_mission(0.0, nav)
    assert b.active is m  # not re-anchored: it is already there
    for t in np.arange(0.0, 30.0, 0.37):
        np.testing.assert_array_equal(sample(a, t)[0], sample(b, t)[0])
        np.testing.assert_array_equal(a.gust_ref, b.gust_ref)


# ---------------------------------------------------------------- ground targets
def test_hold_altitude_target_climbs_at_the_rate_and_ends_exactly_there():
    from flightsw.guidance import blend_time

    m = load_mission("default")
    g = Guidance(m)
    g.reference(10.0)
    g.enter_hold(10.0, altitude_m=5100.0, climb_rate_m_s=2.7)
    sm = m.smoothing
    tb = blend_time(2.7, sm.vertical_accel_max, sm.vertical_jerk_max)
    # mid-climb: the rate itself; the whole change takes 100 / 2.7 + tb (as a leg)
    _, f = g.reference(10.0 + 0.5 * (100.0 / 2.7 + tb))
    assert f[FF_ALT_RATE] == pytest.approx(2.7, abs=1e-12)
    x, f = g.reference(10.0 + 100.0 / 2.7 + tb + 1e-6)
    assert -x[2] == 5100.0 and f[FF_ALT_RATE] == 0.0
    # a descent to a lower target the same way
    g.enter_hold(200.0, altitude_m=5000.0, climb_rate_m_s=2.7)
    x, _ = g.reference(200.0 + 100.0 / 2.7 + tb + 1e-6)
    assert -x[2] == 5000.0


def test_hold_altitude_target_too_close_for_the_rate_slows_down_to_fit_the_blends():
    from flightsw.guidance import blend_time

    m = load_mission("default")
    sm = m.smoothing
    g = Guidance(m)
    g.reference(0.0)
    g.enter_hold(0.0, altitude_m=5001.0, climb_rate_m_s=2.7)
    rates = [g.reference(t)[1][FF_ALT_RATE] for t in np.arange(0.0, 20.0, 0.01)]
    peak = max(rates)
    # two blends alone make the 1 m: r * blend_time(r) = 1 m at the peak rate r
    assert peak * blend_time(peak, sm.vertical_accel_max, sm.vertical_jerk_max) == \
        pytest.approx(1.0, rel=1e-3)
    assert -g.reference(30.0)[0][2] == 5001.0


def test_hold_speed_target_blends_monotonically_without_overshoot():
    m = load_mission("default")
    g = Guidance(m)
    g.reference(10.0)
    g.enter_hold(10.0, airspeed_m_s=150.0)
    ts = np.arange(10.0, 150.0, 0.1)
    speed = []
    for t in ts:
        x, f = g.reference(t)
        speed.append(float(np.hypot(np.hypot(x[3], x[4]), x[5])))
    speed = np.array(speed)
    assert speed[0] == pytest.approx(140.2, abs=1e-9)
    assert np.all(np.diff(speed) >= -1e-9) and speed.max() <= 150.0 + 1e-9
    assert speed[-1] == pytest.approx(150.0, abs=1e-9)


def test_mission_from_a_leg_starts_at_that_legs_altitude():
    m = load_mission("default")
    sub = m.from_leg(3)  # the turn, after the 500 m descent
    assert sub.start["altitude_m"] == 4500.0 and sub.legs == m.legs[3:]
    assert m.from_leg(0) is m
    with pytest.raises(IndexError):
        m.from_leg(len(m.legs))
