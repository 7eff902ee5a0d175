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
    FF_TRACK,
    FF_TURN_ACCEL,
    FF_TURN_RATE,
    Guidance,
    Mission,
    load_mission,
)
from sim.config import ConfigError, config_dir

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
