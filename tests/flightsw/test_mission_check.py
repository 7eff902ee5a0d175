"""Missions against the flight envelope (flightsw/mission_check.py).

Reference numbers are independent of our code: the U.S. Standard Atmosphere
1976 tables (density and speed of sound), hand-computed lift balances, the
thesis' (5.12) trim, and the grids of the aero tables themselves.
"""

import math

import numpy as np
import pytest

from flightsw.guidance import Mission, load_mission
from flightsw.mission_check import (
    DEG,
    Envelope,
    LiftTable,
    check_mission,
    isa_density_sound,
    load_flight_envelope,
    require_in_envelope,
)
from src_common.config import ConfigError, load_airframe

AF = load_airframe("default")
LIFT = LiftTable.for_airframe(AF)
ENV = Envelope(mach_min=0.08, mach_max=0.7, altitude_min_m=10.0, altitude_max_m=12000.0,
               alpha_min_rad=-2 * DEG, alpha_max_rad=20 * DEG, bank_max_rad=45 * DEG,
               source="test envelope")


def mission(airspeed=140.2, altitude=5000.0, legs=None, max_bank=60.0, max_alt=20000.0):
    data = {
        "name": "t", "start": {"altitude_m": altitude, "airspeed_m_s": airspeed},
        "limits": {"min_altitude_m": 0.0, "max_altitude_m": max_alt, "max_bank_deg": max_bank},
        "smoothing": {"vertical_accel_max_m_s2": 1.0, "vertical_jerk_max_m_s3": 0.5,
                      "turn_accel_max_deg_s2": 5.0, "turn_jerk_max_deg_s3": 5.0},
        "legs": legs or [{"type": "hold", "duration_s": 10.0}],
    }
    return Mission.from_dict(data, "/missions/t.yaml")


def problems(m, env=ENV):
    return check_mission(m, AF, env, LIFT)


@pytest.mark.parametrize("h, rho, a", [
    # USSA-1976, geometric altitude: density kg/m^3, speed of sound m/s
    (0.0, 1.2250, 340.294),
    (5000.0, 0.73643, 320.545),
    (11000.0, 0.36480, 295.154),
    (12000.0, 0.31194, 295.070),
])
def test_isa_against_the_standard(h, rho, a):
    r, s = isa_density_sound(h)
    assert r == pytest.approx(rho, rel=2e-4)
    assert s == pytest.approx(a, abs=0.01)


def test_envelope_config_is_where_the_tables_have_data():
    env = load_flight_envelope()
    assert (env.mach_min, env.mach_max) == pytest.approx((LIFT.mach[0], LIFT.mach[-1]))
    assert (env.altitude_min_m, env.altitude_max_m) == pytest.approx((LIFT.alt_m[0],
                                                                      LIFT.alt_m[-1]))
    assert (env.alpha_min_rad, env.alpha_max_rad) == pytest.approx((LIFT.alpha_rad[0],
                                                                    LIFT.alpha_rad[-1]))
    assert 0 < env.bank_max_rad < math.pi / 2


@pytest.mark.parametrize("name", ["default", "thesis_hold", "thesis_turn", "thesis_descent_10",
                                  "thesis_descent_2p7"])
def test_shipped_missions_are_inside(name):
    assert check_mission(load_mission(name), AF, load_flight_envelope(), LIFT) == []


def test_mach_limit_at_5000_m():
    # a = 320.545 m/s at 5000 m: Mach 0.7 is 224.4 m/s
    assert problems(mission(airspeed=223.0)) == []
    (p,) = problems(mission(airspeed=226.0))
    assert p.key == "legs[0] (hold)"
    assert "Mach 0.71" in p.problem and "0.08..0.7" in p.problem


def test_mach_2_hold_is_refused_naming_file_leg_and_limit():
    m = mission(airspeed=2.0 * 320.545)
    with pytest.raises(ConfigError) as e:
        require_in_envelope(m, AF, ENV, LIFT)
    msg = str(e.value)
    assert msg.startswith("/missions/t.yaml: key 'legs[0] (hold)'")
    assert "Mach 2.00" in msg and "Mach 0.08..0.7" in msg and "test envelope" in msg


def test_mach_along_a_climb_is_checked_at_its_top():
    # 215 m/s: Mach 0.671 at 5000 m but 0.729 at 11000 m (a = 295.15)
    legs = [{"type": "climb", "rate_m_s": 10.0, "to_altitude_m": 11000.0}]
    (p,) = problems(mission(airspeed=215.0, legs=legs))
    assert "Mach 0.7" in p.problem and "legs[0] (climb)" == p.key
    legs = [{"type": "climb", "rate_m_s": 10.0, "to_altitude_m": 6000.0}]
    assert problems(mission(airspeed=215.0, legs=legs)) == []


def test_low_mach_near_the_ground():
    # 25 m/s at 200 m: a = 339.5 m/s, Mach 0.074 < 0.08
    (p,) = problems(mission(airspeed=25.0, altitude=200.0))
    assert "Mach 0.07" in p.problem


def test_altitude_outside_the_tables():
    legs = [{"type": "climb", "rate_m_s": 10.0, "to_altitude_m": 12500.0}]
    (p,) = problems(mission(altitude=11000.0, airspeed=150.0, legs=legs))
    assert "altitude 11000..12500 m" in p.problem and "10..12000 m" in p.problem
    legs = [{"type": "descent", "rate_m_s": 5.0, "to_altitude_m": 5.0}]
    (p,) = problems(mission(altitude=300.0, airspeed=100.0, legs=legs))
    assert "300..5 m" in p.problem


def test_trim_alpha_estimate_against_the_thesis_trim():
    # (5.12): 5000 m, U = 140, W = 7.5 m/s: alpha = atan(7.5/140) = 3.07 deg
    rho, a = isa_density_sound(5000.0)
    V = math.hypot(140.0, 7.5)
    cl = AF.mass_kg * 9.80665 / (0.5 * rho * V * V * AF.ref.area_m2)
    alpha = LIFT.alpha_for(cl, 5000.0, V / a)
    assert alpha / DEG == pytest.approx(math.degrees(math.atan2(7.5, 140.0)), abs=0.5)


def test_alpha_limit_at_low_speed():
    # 5000 m, rho = 0.73643: CL needed = 700 * 9.80665 / (0.5 rho V^2 * 7.0686)
    # 50 m/s: CL 1.055, more than the tables' CL at 20 deg (1.03 at Mach 0.16)
    (p,) = problems(mission(airspeed=50.0))
    assert "trim alpha above the tables' highest alpha" in p.problem
    assert "lift coefficient 1.05" in p.problem and "-2..20 deg" in p.problem
    # 55 m/s: CL 0.872, between the tables' 15 deg (0.71) and 20 deg (1.03)
    assert problems(mission(airspeed=55.0)) == []
    col = LIFT.column(5000.0, 55.0 / 320.545)
    assert col[-2] < 0.872 < col[-1]


def test_bank_limit_of_the_envelope():
    # bank = atan(V omega / g); 140.2 m/s, 50 deg of bank: omega = 0.0835 rad/s
    omega = 9.80665 * math.tan(50 * DEG) / 140.2
    legs = [{"type": "turn", "rate_deg_s": math.degrees(omega), "heading_change_deg": 360.0}]
    m = mission(legs=legs, max_bank=60.0)  # the mission's own limit lets it through
    (p,) = problems(m)
    assert p.key == "legs[0] (turn)" and "50.0 deg of bank" in p.problem and "45 deg" in p.problem
    wide = Envelope(**{**ENV.__dict__, "bank_max_rad": 55 * DEG})
    assert problems(m, wide) == []


def test_bank_raises_the_lift_needed():
    # 60 m/s at 5000 m: CL 0.733 level, 0.733 / cos(40 deg) = 0.957 in a 40 deg turn
    rho, _ = isa_density_sound(5000.0)
    level = AF.mass_kg * 9.80665 / (0.5 * rho * 60.0**2 * AF.ref.area_m2)
    assert level == pytest.approx(0.733, abs=0.002)
    omega = 9.80665 * math.tan(40 * DEG) / 60.0
    legs = [{"type": "turn", "rate_deg_s": math.degrees(omega), "heading_change_deg": 360.0}]
    assert problems(mission(airspeed=60.0)) == []
    wide = Envelope(**{**ENV.__dict__, "alpha_max_rad": 15 * DEG, "bank_max_rad": 60 * DEG})
    # alpha for CL 0.957 is above 15 deg (CL 0.71 there): refused with the lower limit
    (p,) = problems(mission(airspeed=60.0, legs=legs), wide)
    assert "bank 40 deg" in p.problem and "-2..15 deg" in p.problem


def test_several_legs_outside_are_counted():
    legs = [{"type": "hold", "duration_s": 5.0}, {"type": "climb", "rate_m_s": 10.0,
                                                  "to_altitude_m": 12500.0}]
    m = mission(airspeed=641.0, legs=legs)
    assert [p.key for p in problems(m)] == ["legs[0] (hold)", "legs[1] (climb)"]
    with pytest.raises(ConfigError, match=r"\(and 1 more legs outside\)"):
        require_in_envelope(m, AF, ENV, LIFT)


def test_lift_column_interpolates_the_table_linearly():
    i, j = list(LIFT.alt_m).index(5000.0), list(LIFT.mach).index(0.4)
    mid = LIFT.column(5500.0, 0.45)
    corners = LIFT.cl[:, i:i + 2, j:j + 2]
    assert np.allclose(mid, corners.mean(axis=(1, 2)))


def test_hold_inside_envelope_clamps_to_the_margins_with_the_isa_speed_of_sound():
    import dataclasses

    from flightsw.mission_check import hold_inside_envelope

    env = dataclasses.replace(ENV, hold_altitude_margin_m=200.0, hold_mach_margin=0.02)
    # inside: unchanged, bit for bit
    assert hold_inside_envelope(5000.0, 140.0, env) == (5000.0, 140.0)
    # below the floor's margin and too slow: 210 m, Mach 0.10 there
    # (ISA at 210 m: T = 288.15 - 0.0065 * 210 K, a = sqrt(1.4 * 287.05287 T))
    h, v = hold_inside_envelope(50.0, 10.0, env)
    a = math.sqrt(1.4 * 287.05287 * (288.15 - 0.0065 * 210.0))
    assert h == 210.0 and v == pytest.approx(0.10 * a, rel=1e-4)
    # above the ceiling's margin and too fast: 11800 m (stratosphere from
    # 11000 m geopotential: 216.65 K), Mach 0.68
    h, v = hold_inside_envelope(12500.0, 400.0, env)
    a = math.sqrt(1.4 * 287.05287 * 216.65)
    assert h == 11800.0 and v == pytest.approx(0.68 * a, rel=1e-4)
