# Thesis 6.2.2: 2.7 m/s (500 ft/min) descent for 300 m.
# Flight condition (5.12): 5000 m, Mach 0.45 (about 140 m/s: U = 140,
# W = 7.5 m/s in the trim of (5.12); ISA would give 144 m/s at 5000 m).
name: thesis-descent-2p7
start:
  north_m: 0.0
  east_m: 0.0
  altitude_m: 5000.0
  airspeed_m_s: 140.2
  heading_deg: 0.0
trim:
  # (5.12): theta = 0.05352 rad in level flight, W/U = 7.5/140: alpha = 3.07 deg.
  # The controller normally supplies trim(airspeed, altitude, gamma, bank).
  alpha_deg: 3.066
limits:
  min_altitude_m: 100.0
  max_bank_deg: 45.0
# Leg transitions (the thesis' proposed "filtered reference", 6.2.2): quintic
# blends no faster than these limits. 10 m/s -> 18.8 s blend, 2.7 m/s -> 5.6 s,
# a 300 s turn (1.2 deg/s) -> 11.3 s.
smoothing:
  vertical_accel_max_m_s2: 1.0
  vertical_jerk_max_m_s3: 0.5
  turn_accel_max_deg_s2: 0.2
  turn_jerk_max_deg_s3: 0.1
# Engagement capture (flightsw/guidance.py, docs/turbulence.md 5): the
# reference starts where the aircraft is and blends onto the path. The motion
# of the air the aircraft is carried with at engagement is stopped within the
# air_vertical limits (0.5 g: a 2-sigma gust of 5 m/s in 4.4 s, the reference
# 4-5 m off the path), every horizontal offset within the horizontal ones;
# the aircraft's own flight path and position within the smoothing limits.
capture:
  air_vertical_accel_max_m_s2: 5.0
  air_vertical_jerk_max_m_s3: 10.0
  horizontal_accel_max_m_s2: 1.0
  horizontal_jerk_max_m_s3: 0.5
legs:
  - {type: hold, duration_s: 15.0}
  - {type: descent, rate_m_s: 2.7, by_m: 300.0}   # 6.2.2: 500 ft/min for 300 m
  - {type: hold, duration_s: 30.0}
