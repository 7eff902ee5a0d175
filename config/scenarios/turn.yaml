kind: closed-loop
name: turn
description: 300 s coordinated turn at 5000 m, Mach 0.45 after 15 s level (thesis Figures 6.13 to 6.16)
mission: thesis_turn
airframe: default
# Turbulence (--turbulence) starts with the Dryden filters at rest, as the
# Simulink blocks the thesis flew (4.2.2): the gust grows from zero over a few
# L/V (3.8 s at 5000 m). `--turbulence-start stationary` starts the aircraft
# inside a gust of the stationary record instead (docs/turbulence.md).
turbulence_start: rest
duration_s: 340.0
weights: {thesis-force: thesis-turn, thesis-pinv: thesis-turn, lq-alloc: ours-gust}
schedule: {alt_m: [4000, 5000, 6000], mach: [0.40, 0.45, 0.50]}
metrics: {settle_from_s: 15.0, settle_band_deg: 0.5, steady_window_s: 10.0}
thesis:
  pseudo-inverse: "path error below 10 m per axis, 12 m absolute (Fig 6.15); attitude settles in about 90 s; bank about 19 deg"
