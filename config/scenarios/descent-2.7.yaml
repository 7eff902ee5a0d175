kind: closed-loop
name: descent-2.7
description: 2.7 m/s (500 ft/min) descent for 300 m (thesis Figures 6.9 to 6.12, 6.18, 7.3, 7.4)
mission: thesis_descent_2p7
airframe: default
# Turbulence (--turbulence) starts with the Dryden filters at rest, as the
# Simulink blocks the thesis flew (4.2.2): the gust grows from zero over a few
# L/V (3.8 s at 5000 m). `--turbulence-start stationary` starts the aircraft
# inside a gust of the stationary record instead (docs/turbulence.md).
turbulence_start: rest
duration_s: 170.0
weights: {thesis-force: thesis-level, thesis-pinv: thesis-level, lq-alloc: ours-gust}
schedule: {alt_m: [4000, 5000, 6000], mach: [0.40, 0.45, 0.50]}
metrics: {settle_from_s: 0.0, settle_band_deg: 1.0, steady_window_s: 10.0}
thesis:
  pseudo-inverse: "40 m error calm (Fig 6.10), 60 m in wind (Fig 6.12)"
  integral: "+4/-6 m, mean 1.67 m in wind (Fig 7.4)"
