"""Actuators against the analytic second-order response and the limits.

References computed here, independently of ``sim.actuators``: the closed-form
step response of a second-order system, and a fine-step (1e-5 s) integration
of the continuous rate- and position-limited model for the nonlinear cases.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from sim.actuators import Actuators
from src_common.config import load_airframe
from src_common.state import ELEVON_L, ELEVON_R, FLAP, RUDDER

CFG = load_airframe("default").actuators
DEG = math.pi / 180.0
DT = 0.01
RATE = 120.0 * DEG


def analytic_step(t: np.ndarray, A: float, wn: float, zeta: float) -> np.ndarray:
    """Underdamped second-order unit-gain step response of amplitude A."""
    wd = wn * math.sqrt(1.0 - zeta**2)
    return A * (1.0 - np.exp(-zeta * wn * t) * (np.cos(wd * t)
                                                + zeta / math.sqrt(1.0 - zeta**2)
                                                * np.sin(wd * t)))


def fine_reference(cmd_of_t, t_end: float, lo: float, hi: float, wn: float, zeta: float,
                   rate: float, dt_out: float, h: float = 1e-5) -> np.ndarray:
    """Continuous limited actuator by semi-implicit Euler at a tiny step."""
    x = v = 0.0
    n_out = round(t_end / dt_out)
    per = round(dt_out / h)
    out = np.empty(n_out)
    for k in range(n_out):
        c = min(max(cmd_of_t(k * dt_out), lo), hi)  # command held over the output step
        for _ in range(per):
            a = wn * wn * (c - x) - 2.0 * zeta * wn * v
            v = min(max(v + h * a, -rate), rate)
            x += h * v
            if x >= hi:
                x, v = hi, min(v, 0.0)
            elif x <= lo:
                x, v = lo, max(v, 0.0)
        out[k] = x
    return out


def run(act: Actuators, cmds: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    pos = np.empty_like(cmds)
    rate = np.empty_like(cmds)
    for k, c in enumerate(cmds):
        act.step(c)
        pos[k] = act.position
        rate[k] = act.rate
    return pos, rate


def test_small_step_matches_analytic_second_order() -> None:
    act = Actuators(CFG, DT)
    A = 1.0 * DEG  # peak rate ~ 0.55 A wn = 22 deg/s: well inside the rate limit
    n = 100
    cmds = np.zeros((n, 4))
    cmds[:, RUDDER] = A
    cmds[:, ELEVON_L] = -A
    cmds[:, ELEVON_R] = 0.5 * A
    cmds[:, FLAP] = 0.5 * A  # flap limits are 0..40 deg: positive deflection only
    pos, _ = run(act, cmds)
    t = DT * np.arange(1, n + 1)
    ref = analytic_step(t, 1.0, CFG.natural_frequency_rad_s, CFG.damping)
    for i, scale in ((RUDDER, A), (ELEVON_L, -A), (ELEVON_R, 0.5 * A), (FLAP, 0.5 * A)):
        np.testing.assert_allclose(pos[:, i], scale * ref, atol=1e-12 * A)


@pytest.mark.parametrize("dt", [0.001, 0.005, 0.02, 0.05])
def test_linear_response_independent_of_dt(dt: float) -> None:
    act = Actuators(CFG, dt)
    n = round(0.5 / dt)
    pos, _ = run(act, np.full((n, 4), 0.5 * DEG))
    t = dt * np.arange(1, n + 1)
    ref = analytic_step(t, 0.5 * DEG, CFG.natural_frequency_rad_s, CFG.damping)
    np.testing.assert_allclose(pos[:, RUDDER], ref, atol=1e-12)


def _check_limits(act: Actuators, pos: np.ndarray, rate: np.ndarray, dt: float) -> None:
    tol = 1e-12
    assert np.all(np.abs(rate) <= act.rate_limit * (1 + tol))
    prev = np.vstack([np.zeros((1, 4)), pos[:-1]])
    assert np.all(np.abs(pos - prev) / dt <= act.rate_limit * (1 + 1e-9))
    assert np.all(pos >= act.lower - tol) and np.all(pos <= act.upper + tol)


def test_large_step_is_rate_limited_and_matches_continuous_model() -> None:
    act = Actuators(CFG, DT)
    n = 100
    cmds = np.zeros((n, 4))
    cmds[:, ELEVON_L] = 15.0 * DEG
    cmds[:, RUDDER] = -12.0 * DEG
    pos, rate = run(act, cmds)
    _check_limits(act, pos, rate, DT)
    # Mid-slew the surface moves at exactly the rate limit.
    slope = (pos[6, ELEVON_L] - pos[3, ELEVON_L]) / (3 * DT)
    assert slope == pytest.approx(RATE, rel=1e-12)
    wn, z = CFG.natural_frequency_rad_s, CFG.damping
    lim = CFG.elevon_limit_rad
    ref = fine_reference(lambda t: 15.0 * DEG, n * DT, -lim, lim, wn, z, RATE, DT)
    # O(h) at saturation exit with h = 2.5 ms sub-steps (measured 0.007 deg).
    assert np.max(np.abs(pos[:, ELEVON_L] - ref)) < 0.03 * DEG
    assert pos[-1, ELEVON_L] == pytest.approx(15.0 * DEG, abs=1e-6)


def test_position_limit_never_exceeded_on_overshoot_and_overcommand() -> None:
    act = Actuators(CFG, DT)
    lim = CFG.elevon_limit_rad
    n = 100
    cmds = np.zeros((n, 4))
    cmds[:, ELEVON_L] = lim  # exactly at the stop: the linear overshoot would pass it
    cmds[:, ELEVON_R] = 2 * lim  # beyond the stop: clipped to it
    cmds[:, FLAP] = -10 * DEG  # below the flap's 0 deg minimum
    pos, rate = run(act, cmds)
    _check_limits(act, pos, rate, DT)
    assert pos[-1, ELEVON_L] == pytest.approx(lim, abs=1e-9)
    assert pos[-1, ELEVON_R] == pytest.approx(lim, abs=1e-9)
    assert np.all(pos[:, FLAP] == 0.0)


@pytest.mark.parametrize("freq_hz,amp_deg", [(0.5, 10.0), (2.0, 25.0), (8.0, 40.0)])
def test_sine_commands_respect_limits(freq_hz: float, amp_deg: float) -> None:
    act = Actuators(CFG, DT)
    t = DT * np.arange(300)
    s = amp_deg * DEG * np.sin(2 * np.pi * freq_hz * t)
    cmds = np.column_stack([s, s, -s, np.abs(s)])
    pos, rate = run(act, cmds)
    _check_limits(act, pos, rate, DT)
    if freq_hz == 2.0:  # fast enough to be rate limited: the limit is reached
        assert np.max(np.abs(rate)) == pytest.approx(RATE, rel=1e-12)
        lim = CFG.rudder_limit_rad
        ref = fine_reference(lambda tt: amp_deg * DEG * math.sin(2 * math.pi * freq_hz * tt),
                             3.0, -lim, lim, CFG.natural_frequency_rad_s, CFG.damping,
                             RATE, DT)
        assert np.max(np.abs(pos[:, RUDDER] - ref)) < 0.03 * DEG


def test_stable_at_100hz_with_high_bandwidth() -> None:
    # wn dt = 2 (beyond explicit-Euler stability) still settles.
    act = Actuators(replace(CFG, natural_frequency_rad_s=200.0), DT)
    pos, _ = run(act, np.full((50, 4), 2.0 * DEG))
    assert pos[-1, RUDDER] == pytest.approx(2.0 * DEG, abs=1e-9)


def test_instant_mode_is_clipped_command() -> None:
    act = Actuators(replace(CFG, mode="instant"), DT)
    cmd = np.array([30.0, -5.0, 25.0, -3.0, 0.7]) * DEG  # 5-vector: throttle ignored
    pos = act.step(cmd).copy()
    np.testing.assert_allclose(pos, np.array([20.0, -5.0, 20.0, 0.0]) * DEG)
    np.testing.assert_allclose(act.rate, pos / DT)


def test_reset_clips_and_zeroes_rate_and_views_are_read_only() -> None:
    act = Actuators(CFG, DT)
    act.step(np.full(4, 10 * DEG))
    act.reset(np.array([50.0, 1.0, -50.0, 5.0]) * DEG)
    np.testing.assert_allclose(act.position, np.array([20.0, 1.0, -20.0, 5.0]) * DEG)
    assert np.all(act.rate == 0.0)
    with pytest.raises(ValueError):
        act.position[0] = 1.0
