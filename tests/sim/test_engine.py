"""Engine: lapse, exact lag, forces, against analytic numbers and the thesis."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from sim.engine import (
    engine_forces,
    engine_params,
    engine_step,
    engine_thrust_rate,
    max_thrust,
)
from src_common.config import load_airframe

CFG = load_airframe("default").engine
RHO_SL = 1.2250  # USSA-1976 Table I, sea level
RHO_5KM = 7.3643e-01  # USSA-1976 Table I, 5000 m


def _params(**kw: float) -> np.ndarray:
    return engine_params(replace(CFG, **kw), rho_sl=RHO_SL)


def test_static_thrust_and_lapse() -> None:
    p = _params()
    assert max_thrust(RHO_SL, p) == pytest.approx(3500.0, rel=1e-12)  # thesis 4.2.4
    assert max_thrust(RHO_5KM, p) == pytest.approx(3500.0 * (RHO_5KM / RHO_SL) ** 0.7,
                                                   rel=1e-12)
    # n = 0: altitude-independent; n = 1: proportional to density.
    assert max_thrust(RHO_5KM, _params(lapse_exponent=0.0)) == pytest.approx(3500.0)
    assert max_thrust(RHO_5KM, _params(lapse_exponent=1.0)) == pytest.approx(
        3500.0 * RHO_5KM / RHO_SL)


@pytest.mark.parametrize("dt", [0.001, 0.01, 0.1, 0.5])
def test_lag_is_exact_first_order_step_response(dt: float) -> None:
    p = _params()
    tau = CFG.time_constant_s
    T = 0.0
    n = round(3.0 / dt)
    for k in range(1, n + 1):
        T = engine_step(T, 0.6, RHO_SL, dt, p)
        t = k * dt
        assert T == pytest.approx(0.6 * 3500.0 * (1.0 - math.exp(-t / tau)), rel=1e-10)


def test_lag_follows_changing_command_and_decays() -> None:
    # Spool down from full thrust: T(t) = T0 exp(-t / tau).
    p = _params()
    T = 3500.0
    for _ in range(100):
        T = engine_step(T, 0.0, RHO_SL, 0.01, p)
    assert T == pytest.approx(3500.0 * math.exp(-1.0), rel=1e-10)


def test_throttle_clipped_to_idle_and_full() -> None:
    p = _params(idle_throttle=0.05, time_constant_s=0.0)
    assert engine_step(0.0, 2.0, RHO_SL, 0.01, p) == pytest.approx(3500.0)
    assert engine_step(0.0, -1.0, RHO_SL, 0.01, p) == pytest.approx(0.05 * 3500.0)


def test_rate_matches_step_for_small_dt() -> None:
    p = _params()
    T0, dt = 1000.0, 1e-6
    T1 = engine_step(T0, 0.8, RHO_5KM, dt, p)
    assert (T1 - T0) / dt == pytest.approx(engine_thrust_rate(T0, 0.8, RHO_5KM, p), rel=1e-5)


def test_forces_thesis_b_matrix_sign_and_size() -> None:
    # Thesis (5.13): throttle column X = 4000 N, M = +400 N m (nose up), engine
    # 0.1 m below the c.g.
    out = np.full(6, np.nan)
    engine_forces(4000.0, _params(thrust_offset_z_m=0.1), out)
    np.testing.assert_allclose(out, [4000.0, 0.0, 0.0, 0.0, 400.0, 0.0], rtol=1e-12)
    # Same as r x F with r = (0, 0, dz) in body axes (z down).
    r, F = np.array([0.0, 0.0, 0.1]), np.array([4000.0, 0.0, 0.0])
    np.testing.assert_allclose(out[3:], np.cross(r, F), atol=1e-12)
