# The delay margin flown (issue 14): the altitude hold in moderate turbulence with
# the nav input delayed by 0 to 4 steps (0-40 ms), the shipped ours-gust (with the
# pitch compensator) beside ours-gust-v2 (the same K without it), over the pitch
# uncertainties that move the divergence (Cm_alpha, Cm_q) and the elevons' power.
# The delay grid times the two designs, every run on its own turbulence seed.
#   python -m flightsw campaign nav-delay --workers 2 --out out/campaign-nav-delay
# 200 runs took 40 min on one (niced) worker of a busy machine; results in the README.
kind: campaign
name: nav-delay
description: ours-gust with and without the pitch compensator, 60 s of the hold in moderate turbulence, nav delay 0 to 40 ms, pitch dispersions
seed: 1417
runs: 200
parameters:
  scenario: hold
  arch: lq-alloc
  actuators: realistic
  turbulence.level: moderate
  weights: {dist: grid, values: [ours-gust, ours-gust-v2]}
  nav.delay_s: {dist: grid, values: [0.0, 0.01, 0.02, 0.03, 0.04]}
  factors.cm_alpha: {dist: uniform, low: 0.8, high: 1.2}
  factors.cm_q: {dist: uniform, low: 0.8, high: 1.2}
  factors.elevon_power: {dist: uniform, low: 0.8, high: 1.2}
criteria:
  departed: {equals: false}
  lost_control: {equals: false}
  max_alt_error_m: {max: 2.0}
  limit_violations: {max: 0}
report:
  worst: 10
  rank_by: max_alt_error_m
  group_by: [weights, nav.delay_s]
