# SITL with the calm-air weight set `ours` (python -m flightsw sitl --config sitl-ours):
# the same flight as sitl.yaml with the flap at zero and a four-input allocation.
# Enough in calm air and only there: in light turbulence it departs on some seeds
# (seed 3 within 10 s), and an elevon stuck at its trim is not recoverable (the
# flap on its 0 deg stop can only pitch nose-down; docs/allocation_guidance.md,
# "Stuck surfaces"). Kept to compare the two designs (python -m flightsw margins
# --config sitl-ours --schedule).
hal: sitl
mission: default
airframe: default
arch: lq-alloc
actuators: realistic
weights: ours
schedule:
  alt_m: [4000, 5000, 6000]
  mach: [0.40, 0.45, 0.50]
