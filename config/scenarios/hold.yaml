kind: closed-loop
name: hold
description: Altitude hold at 5000 m, Mach 0.45 (thesis Figures 6.1, 6.2, 6.7, 6.8, 7.1, 7.2)
mission: thesis_hold
airframe: default
# Turbulence (--turbulence) starts with the Dryden filters at rest, as the
# Simulink blocks the thesis flew (4.2.2): the gust grows from zero over a few
# L/V (3.8 s at 5000 m). `--turbulence-start stationary` starts the aircraft
# inside a gust of the stationary record instead (docs/turbulence.md).
turbulence_start: rest
duration_s: 60.0
weights: {thesis-force: thesis-level, thesis-pinv: thesis-level, lq-alloc: ours-gust}
schedule: {alt_m: [4000, 5000, 6000], mach: [0.40, 0.45, 0.50]}
metrics: {settle_from_s: 0.0, settle_band_deg: 0.5, steady_window_s: 10.0}
thesis:
  force-input: "steady-state error about 5 m (Fig 6.1); within 1 m of calm in moderate gusts (6.1.1)"
  pseudo-inverse: "+9 m steady error, settles in 30 s (Fig 6.7); up to 25 m in turbulence (Fig 6.8)"
  integral: "error decays to 0 (Fig 7.1)"
