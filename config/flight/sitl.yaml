# The flight software's own configuration for a SITL flight (python -m flightsw sitl).
hal: sitl                      # binding: sitl | hardware (see config/hal/)
mission: default               # config/missions/default.yaml: hold, descent, turn legs
airframe: default              # the model the gains are designed on
arch: lq-alloc                 # thesis-force | thesis-pinv | lq-alloc
actuators: realistic           # design model: realistic servos (instant for the thesis' runs)
weights: ours-gust             # config/control/lq.yaml: the turbulence and stuck-surface
                               # design (flap deployed at trim as a second pitch effector);
                               # sitl-ours.yaml flies the calm-air set `ours`
schedule:                      # gain-schedule grid (alt, Mach) around the mission envelope
  alt_m: [4000, 5000, 6000]
  mach: [0.40, 0.45, 0.50]
