# SITL with the scenarios' weight set (python -m flightsw sitl --config sitl-gust):
# the same flight as sitl.yaml with `ours-gust`, whose allocation flies the split
# flap as a secondary pitch effector from trim. With it an elevon stuck at its
# trim is flown around (the flap takes pitch); with `ours` the flap rests on its
# 0 deg stop and can only pitch nose-down, and the aircraft departs
# (docs/allocation_guidance.md, "Stuck surfaces"). Its stability margins are
# thinner than ours' (issue 14).
hal: sitl
mission: default
airframe: default
arch: lq-alloc
actuators: realistic
weights: ours-gust
schedule:
  alt_m: [4000, 5000, 6000]
  mach: [0.40, 0.45, 0.50]
