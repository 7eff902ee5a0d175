# The default controller (lq-alloc, ours-gust weights) flying the default
# mission (config/scenarios/mission.yaml: hold, 10 m/s descent, hold, 300 s
# turn, hold, 2.7 m/s descent, hold; 590 s) over the default dispersions: the
# aerodynamic derivatives the thesis calls suspect (9.1) and the control power
# +-20 to 25 %, mass and inertia, engine and actuators, nav noise and delay,
# moderate turbulence on a new seed every run.
#   python -m flightsw campaign default --workers 2 --out out/campaign-default
# About 25 s of wall time per flight flown to the end per free core here (a
# departed run stops early); --resume finishes an interrupted campaign.
kind: campaign
name: default
description: lq-alloc (ours-gust) on the default mission, 300 runs over the default model, sensor and turbulence dispersions
seed: 13
runs: 300
parameters:
  scenario: mission
  arch: lq-alloc
  actuators: realistic
  turbulence.level: moderate
  # pitch: the static instability and its damping, and the elevons' power
  factors.cm_alpha: {dist: uniform, low: 0.8, high: 1.2}
  factors.cm_q: {dist: uniform, low: 0.8, high: 1.2}
  factors.elevon_power: {dist: uniform, low: 0.8, high: 1.2}
  factors.flap_power: {dist: uniform, low: 0.8, high: 1.2}
  # lateral-directional
  factors.cn_beta: {dist: uniform, low: 0.75, high: 1.25}
  factors.cl_beta: {dist: uniform, low: 0.75, high: 1.25}
  factors.cl_p: {dist: uniform, low: 0.8, high: 1.2}
  factors.cn_r: {dist: uniform, low: 0.8, high: 1.2}
  factors.cy_beta: {dist: uniform, low: 0.8, high: 1.2}
  factors.rudder_power: {dist: uniform, low: 0.8, high: 1.2}
  # lift and drag, mass properties, engine, actuators
  factors.lift: {dist: truncnormal, mean: 1.0, sigma: 0.05, low: 0.85, high: 1.15}
  factors.drag: {dist: truncnormal, mean: 1.0, sigma: 0.1, low: 0.7, high: 1.3}
  factors.mass: {dist: truncnormal, mean: 1.0, sigma: 0.03, low: 0.9, high: 1.1}
  factors.inertia: {dist: truncnormal, mean: 1.0, sigma: 0.05, low: 0.85, high: 1.15}
  factors.thrust: {dist: truncnormal, mean: 1.0, sigma: 0.05, low: 0.85, high: 1.15}
  factors.engine_lag: {dist: uniform, low: 0.8, high: 1.25}
  factors.actuator_rate: {dist: uniform, low: 0.9, high: 1.1}
  factors.actuator_bandwidth: {dist: uniform, low: 0.8, high: 1.2}
  # the nav input: white noise per 10 ms sample, and no delay or one step
  # (the delay is a whole number of steps; two steps, 20 ms, already costs
  # tens of metres of altitude on this pitch-unstable airframe)
  nav.delay_s: {dist: choice, values: [0.0, 0.01], p: [0.5, 0.5]}
  nav.noise.attitude_deg: {dist: uniform, low: 0.0, high: 0.05}
  nav.noise.rate_deg_s: {dist: uniform, low: 0.0, high: 0.1}
  nav.noise.velocity_mps: {dist: uniform, low: 0.0, high: 0.05}
  nav.noise.position_m: {dist: uniform, low: 0.0, high: 0.2}
  nav.noise.alpha_deg: {dist: uniform, low: 0.0, high: 0.1}
  nav.noise.beta_deg: {dist: uniform, low: 0.0, high: 0.1}
  nav.noise.airspeed_mps: {dist: uniform, low: 0.0, high: 0.2}
  # The INS's attitude, velocity and position are integrals of its inertial
  # sensors (blended with GPS): their errors wander rather than jump between
  # samples, so they are first-order Gauss-Markov with 1 s correlation (still
  # faster than an aided INS's errors). White per sample, 0.05 deg of attitude
  # noise would need about 7 deg/s of rate error from one 10 ms sample to the
  # next, beside the 0.1 deg/s the rate noise has; rates and air data stay white.
  nav.noise_tau_s.attitude_deg: 1.0
  nav.noise_tau_s.velocity_mps: 1.0
  nav.noise_tau_s.position_m: 1.0
criteria:
  departed: {equals: false}
  lost_control: {equals: false}
  max_alt_error_m: {max: 10.0}
  max_path_error_m: {max: 20.0}
  limit_violations: {max: 0}
report:
  worst: 10
  rank_by: max_alt_error_m
  metrics: [max_alt_error_m, rms_alt_error_m, max_path_error_m, max_bank_error_deg, time_at_limit_s, saturated_fraction]
