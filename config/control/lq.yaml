# LQ weight sets: Bryson maxima (thesis 5.1.1-5.1.3, 6.2.3, C.2).
# Design-state order: Xn Ye Ze (m), U V W (m/s), phi theta psi (deg),
# P Q R (deg/s), [thr (actuator model only)], then integrals (alt, xtrack).
# Integral maxima are in m s; Q = 1/max^2, so the
# thesis' Q_int = 0.001 (C.2.3) is a maximum of 31.6 m s.
# Trim feed-forward per architecture. The thesis' controller applied -K x_error
# alone (Figure B.14): without the trim forces the force-input loop settles with
# a standing error (the thesis' "roughly 5 m", Figure 6.1). With the
# pseudo-inverse and no trim term our loop diverges, so thesis-pinv keeps it and
# shows the thesis' "different equilibrium point" (6.2.1) instead. Ours always
# works about the scheduled trim.
trim_feedforward:
  thesis-force: false
  thesis-pinv: true
  lq-alloc: true
# Online re-design (flightsw/control/resolve.py; `python -m flightsw scenario
# --resolve`): re-trim, re-linearise and re-solve when the flight condition has
# moved this far from the last design point (the thesis re-solved every 0.4 s,
# 5.8); the new gains take over latency_s after the request.
online_resolve:
  d_alt_m: 250.0
  d_mach: 0.02
  latency_s: 0.4
sets:
  # C.2.1 "LEVEL FLIGHT, DIVE" (the code's PQR maxima 1, 5, 1 deg/s; 5.1.2's text says 1, 3, 1)
  thesis-level:
    model: force
    max_position_m: [5, 5, 5]
    max_velocity_mps: [2, 2, 8]
    max_euler_deg: [1, 3, 1]
    max_rates_deg_s: [1, 5, 1]
    max_inputs: [1500, 1000, 2000, 3000, 2000, 1000]
  # 6.2.3, the 300 s turn
  thesis-turn:
    model: force
    max_position_m: [5, 5, 5]
    max_velocity_mps: [2, 2, 10]
    max_euler_deg: [20, 10, 5]
    max_rates_deg_s: [10, 0.5, 5]
    max_inputs: [1500, 1000, 2000, 3000, 2000, 1000]
  # C.2.3, integral action on altitude (R's M entry 3000 there)
  thesis-integral:
    model: force
    max_position_m: [5, 5, 5]
    max_velocity_mps: [2, 2, 8]
    max_euler_deg: [1, 3, 1]
    max_rates_deg_s: [1, 5, 1]
    integrators: {alt: 31.6227766}
    max_inputs: [1500, 1000, 2000, 3000, 3000, 1000]
  # Ours: LQ on the actuators through the control-effectiveness matrix, engine
  # lag as a state, integral action on altitude and cross-track (the along-track
  # position already integrates the speed error: a speed integrator would duplicate it).
  # Issue 14 (docs/margins.md): the servo and engine states from the measured
  # surface positions and thrust, and Bryson maxima chosen for the stability
  # margins at the actuator inputs (a numerical search maximising the delay
  # margin with every loop at least 6 dB / 45 deg at the worst schedule nodes):
  # an expensive elevon (0.72 deg) and a tight vertical velocity (the pitch
  # loop's low-frequency gain, its downward gain margin), a loose pitch rate,
  # small servo-state maxima. The design before issue 14 is `ours-v1`.
  # `ours-v2` is that design; `ours` flies it with its own pitch compensator
  # (docs/margins.md: a search over the compensator for the delay margin with
  # every other margin kept at the worst nodes, 4000 m Mach 0.5, 5000 m Mach 0.5
  # and 6000 m Mach 0.4).
  ours-v2: &ours_v2
    model: actuator
    max_position_m: [3, 0.5, 0.3]
    max_velocity_mps: [1, 1, 0.22]
    max_euler_deg: [0.65, 1.75, 2]
    max_rates_deg_s: [2, 24, 2.2]
    max_thrust_state: 0.2
    integrators: {alt: 0.3, xtrack: 3.0}
    max_inputs: {rudder_deg: 1.4, elevon_deg: 0.72, throttle: 0.3}
    max_actuator_deg: 3.2
    max_actuator_rate_deg_s: 340
    actuator_feedback: measured
  ours:
    <<: *ours_v2
    pitch_compensator: {gain: 1.121, zeros_rad_s: [46.626, 29.03], poles_rad_s: [334.324, 14.298]}
  # Ours for turbulence (docs/turbulence.md): the Bryson maxima of `ours` but a
  # three times tighter altitude (0.1 m: with the flap as secondary pitch
  # effector there is the pitch authority for it; 0.3 m left the hold in
  # moderate turbulence at 1.5 m median, 2.2 m worst over 100 seeds, 0.1 m gives
  # 0.9 m and 1.24 m), plus
  # - the split flap as a scheduled pitch trim, so the elevon trims at 0 deg
  #   (with the flap at zero it trims near 9 deg, where DATCOM's elevon moment
  #   curve is about to flatten: only ~5 deg-equivalent of nose-down authority);
  # - the turbulence as a disturbance model (Dryden scale lengths): the
  #   measured gust (inertial minus air-data velocity) is fed forward;
  # - a command-rate design (frequency-shaped LQ): the elevon command rate is
  #   weighted, so gust and pitch-rate noise do not drive the 120 deg/s limit
  #   (rate saturation of the unstable short-period loop is what departs);
  # - the flap also as a secondary pitch effector (allocation variant).
  # Issue 14: the margins design of `ours` (measured actuator feedback, the same
  # Bryson maxima but 0.3 m/s of vertical velocity), the command-rate weights
  # loosened (rudder 20, elevon 300 deg/s: the command state rolls the loop off
  # above crossover; 15 deg/s capped the pitch loop), and the measured gust low-passed (50 ms) before its
  # feed-forward so the feed-forward does not drive the elevons' 120 deg/s rate
  # limit (outside the stabilising loop: no effect on the margins). The design
  # before issue 14 is `ours-gust-v1`.
  # `ours-gust-v2` is that design; `ours-gust` flies it with the pitch compensator
  # (flightsw/control/compensator.py, docs/margins.md): a lead-lag in series with
  # the LQ on the symmetric elevon command, for the delay margin.
  ours-gust-v2: &ours_gust_v2
    model: actuator
    max_position_m: [3, 0.5, 0.1]
    max_velocity_mps: [1, 1, 0.3]
    max_euler_deg: [0.65, 1.75, 2]
    max_rates_deg_s: [2, 24, 2.2]
    max_thrust_state: 0.2
    integrators: {alt: 0.3, xtrack: 3.0}
    max_inputs: {rudder_deg: 1.4, elevon_deg: 0.72, throttle: 0.3}
    max_actuator_deg: 3.2
    max_actuator_rate_deg_s: 340
    disturbance: dryden
    gust_filter_s: 0.05
    max_command_rate: {rudder_deg_s: 20, elevon_deg_s: 300, throttle_per_s: 1.0}
    actuator_feedback: measured
    flap_trim_elevon_deg: 0.0
    allocation_variant: flap-secondary
  ours-gust:
    <<: *ours_gust_v2
    pitch_compensator: {gain: 1.045, zeros_rad_s: [52.7, 24.3], poles_rad_s: [344.0, 15.6]}
  # The designs before issue 14 (the stability margins of docs/margins.md's
  # first tables: the servo and engine states from the controller's models).
  ours-v1:
    model: actuator
    max_position_m: [3, 0.5, 0.3]
    max_velocity_mps: [1, 1, 1]
    max_euler_deg: [2, 2, 2]
    max_rates_deg_s: [5, 5, 5]
    max_thrust_state: 0.2
    integrators: {alt: 0.3, xtrack: 3.0}
    max_inputs: {rudder_deg: 10, elevon_deg: 5, throttle: 0.3}
  ours-gust-v1:
    model: actuator
    max_position_m: [3, 0.5, 0.1]
    max_velocity_mps: [1, 1, 1]
    max_euler_deg: [2, 2, 2]
    max_rates_deg_s: [5, 5, 5]
    max_thrust_state: 0.2
    integrators: {alt: 0.3, xtrack: 3.0}
    max_inputs: {rudder_deg: 10, elevon_deg: 5, throttle: 0.3}
    disturbance: dryden
    max_command_rate: {rudder_deg_s: 15, elevon_deg_s: 15, throttle_per_s: 1.0}
    flap_trim_elevon_deg: 0.0
    allocation_variant: flap-secondary
