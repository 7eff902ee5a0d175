# The thesis' two architectures over the default campaign's dispersions, run
# for run: the same seed and parameter names give run i of this file the draws
# of run i of default.yaml (the model factors, nav noise and delay, the
# turbulence seed), so each thesis run has an lq-alloc run flown in the very
# same aircraft and air. Even indices fly thesis-pinv (the thesis' pseudo-
# inverse allocation, 5.9), odd ones thesis-force (its force-input airframe,
# 6.1: the forces and moments applied directly, no surfaces or servos); each
# flies the mission scenario's weights for it (thesis-turn).
#   python -m flightsw campaign default-thesis --workers 2 --out out/campaign-default-thesis
kind: campaign
name: default-thesis
extends: default
description: thesis-pinv and thesis-force on the default mission over the default dispersions, paired run for run with the default campaign's first 100 runs
runs: 100
parameters:
  arch: {dist: grid, values: [thesis-pinv, thesis-force]}
report:
  group_by: [arch]
