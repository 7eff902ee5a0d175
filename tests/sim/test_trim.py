"""Trim of the full nonlinear model against the thesis (6.1.3, (5.12)) and physics."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.model import Plant
from sim.trim import trim, trim_climb, trim_level, trim_turn
from src_common.atmosphere import isa

D = math.pi / 180.0


@pytest.fixture(scope="module")
def plant() -> Plant:
    return Plant.from_name("thesis")


def _report(tag: str, tr) -> None:
    print(f"\n{tag}: alpha {tr.alpha / D:.3f} deg, theta {tr.theta / D:.3f} deg, "
          f"phi {tr.phi / D:.3f} deg, elevons {tr.elevon_left / D:.3f}/{tr.elevon_right / D:.3f}"
          f" deg, rudder {tr.rudder / D:.3f} deg, thrust {tr.thrust:.1f} N, "
          f"throttle {tr.throttle:.3f}")


def _assert_steady(plant: Plant, tr, omega: float = 0.0) -> None:
    xdot, _ = plant.derivatives(tr.x0, tr.u0[:4], tr.thrust)
    assert np.abs(xdot[3:6]).max() < 1e-8
    assert np.abs(xdot[9:12]).max() < 1e-8
    assert np.abs(xdot[6:8]).max() < 1e-12
    assert xdot[8] == pytest.approx(omega, abs=1e-12)
    assert -xdot[2] == pytest.approx(tr.climb_rate, abs=1e-8)


def test_level_5000m_thesis(plant: Plant) -> None:
    tr = trim_level(plant, 5000.0, tas=140.0)
    _report("level 5000 m 140 m/s (thesis: 1500 N, theta 3.07 deg at (5.12))", tr)
    assert tr.success, tr.message
    _assert_steady(plant, tr)
    assert tr.thrust == pytest.approx(1500.0, rel=0.15)  # thesis 6.1.3
    assert 1.5 < tr.theta / D < 3.5
    assert tr.alpha == pytest.approx(tr.theta, abs=1e-12)  # level, wings level
    assert abs(tr.phi) < 1e-9 and abs(tr.elevon_diff) < 1e-9  # symmetric airframe
    assert 0.0 < tr.throttle < 1.0


def test_level_1000m_thesis(plant: Plant) -> None:
    tr = trim_level(plant, 1000.0, tas=140.0)
    _report("level 1000 m 140 m/s (thesis: 2000 N)", tr)
    assert tr.success, tr.message
    assert tr.thrust == pytest.approx(2000.0, rel=0.15)  # thesis 6.1.3
    assert tr.thrust > trim_level(plant, 5000.0, tas=140.0).thrust  # denser air, more drag


def test_mach_input(plant: Plant) -> None:
    tr = trim(plant, 5000.0, mach=0.45)
    assert tr.success
    assert tr.tas == pytest.approx(0.45 * isa(5000.0)[3])
    assert tr.mach == pytest.approx(0.45)


def test_climb_needs_the_weight_component(plant: Plant) -> None:
    lvl = trim_level(plant, 3000.0, tas=140.0)
    for rate in (5.0, -5.0):
        tr = trim_climb(plant, 3000.0, rate, tas=140.0)
        _report(f"climb {rate:+.0f} m/s at 3000 m", tr)
        assert tr.success, tr.message
        _assert_steady(plant, tr)
        # thrust - drag = W sin(gamma): the thrust change is the weight component
        # (plus a small drag change from the different alpha)
        W = plant.airframe.mass_kg * 9.79
        assert tr.thrust - lvl.thrust == pytest.approx(W * rate / 140.0, rel=0.1)
        assert tr.theta - tr.alpha == pytest.approx(math.asin(rate / 140.0), abs=1e-9)


def test_coordinated_turn(plant: Plant) -> None:
    omega = 3.0 * D
    tr = trim_turn(plant, 5000.0, omega, tas=140.0)
    _report("turn 3 deg/s at 5000 m", tr)
    assert tr.success, tr.message
    _assert_steady(plant, tr, omega)
    # coordinated: tan(phi) = V omega / g (exactly so for a point mass)
    assert tr.phi == pytest.approx(math.atan(140.0 * omega / 9.79), rel=0.02)
    assert tr.thrust > trim_level(plant, 5000.0, tas=140.0).thrust  # load factor > 1
    assert tr.x0[4] == 0.0  # zero sideslip
