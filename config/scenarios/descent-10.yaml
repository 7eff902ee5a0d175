kind: closed-loop
name: descent-10
description: 10 m/s descent from 5000 m to 1000 m after 15 s level (thesis Figures 6.4 to 6.6)
mission: thesis_descent_10
airframe: default
# Turbulence (--turbulence) starts with the Dryden filters at rest, as the
# Simulink blocks the thesis flew (4.2.2): the gust grows from zero over a few
# L/V (3.8 s at 5000 m). `--turbulence-start stationary` starts the aircraft
# inside a gust of the stationary record instead (docs/turbulence.md).
turbulence_start: rest
duration_s: 470.0
weights: {thesis-force: thesis-level, thesis-pinv: thesis-level, lq-alloc: ours-gust}
schedule: {alt_m: [500, 1000, 2000, 3000, 4000, 5000, 6000], mach: [0.38, 0.42, 0.46, 0.50]}
metrics: {settle_from_s: 0.0, settle_band_deg: 1.0, steady_window_s: 10.0}
thesis:
  force-input: "within 10 m of the reference (Fig 6.5); thrust 1500 N at 5000 m, 2000 N at 1000 m (Fig 6.6)"
