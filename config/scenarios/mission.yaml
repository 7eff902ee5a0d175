kind: closed-loop
name: mission
description: The default mission (config/missions/default.yaml) in one flight at 5000 m, Mach 0.45 - hold, 10 m/s descent, hold, 300 s turn, hold, 2.7 m/s descent, hold (the stuck-surface matrix, benchmarks/stuck_surfaces.py)
mission: default
airframe: default
turbulence_start: rest
duration_s: 590.0
weights: {thesis-force: thesis-turn, thesis-pinv: thesis-turn, lq-alloc: ours-gust}
schedule: {alt_m: [4000, 5000, 6000], mach: [0.40, 0.45, 0.50]}
metrics: {settle_from_s: 0.0, settle_band_deg: 0.5, steady_window_s: 10.0}
