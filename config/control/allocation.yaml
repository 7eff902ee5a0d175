# Control allocation (flightsw/control/allocation.py).
#
# Inputs: the thesis removes the flap from use at high speed (5.2) and
# allocates rudder, both elevons and throttle; so does the actuator-input LQ
# (flightsw/control/lq.py). Columns of B follow this order, which is the
# actuator order of every interface (rudder, elevon_left, elevon_right, flap,
# throttle; a subset keeps it: checked on load).
inputs: [rudder, elevon_left, elevon_right, throttle]
# Rows of B: body forces and moments, as (5.13).
axes: [X, Y, Z, L, M, N]
# virtual: demand is tau (forces/moments about the operating point);
# actuator: demand is du from an LQ designed on actuator inputs.
demand_space: virtual

# Position and rate limits. Same as config/airframe/default.yaml (20 deg on
# rudder and elevons, Appendix A; 120 deg/s, 6.3): the allocator must never
# command past what the actuator can do. The throttle rate is ours (the
# thesis gives none): full range in 1 s, about the engine's time constant.
limits:
  rudder:       {min_deg: -20.0, max_deg: 20.0, rate_deg_s: 120.0}
  elevon_left:  {min_deg: -20.0, max_deg: 20.0, rate_deg_s: 120.0}
  elevon_right: {min_deg: -20.0, max_deg: 20.0, rate_deg_s: 120.0}
  throttle:     {min: 0.0, max: 1.0, rate_per_s: 1.0}
  # flap, if listed in inputs: {min_deg: 0.0, max_deg: 40.0, rate_deg_s: 120.0}

weights:
  # W_v = 1 / typical magnitude per axis: the thesis' Bryson maxima of its
  # force/moment input weighting R (6.2.1): 1500 1000 2000 3000 2000 1000 (N, N m).
  axis: {X: 6.667e-4, Y: 1.0e-3, Z: 5.0e-4, L: 3.333e-4, M: 5.0e-4, N: 1.0e-3}
  # W_u = 1 / range per input (rad^-1 for surfaces: 1 / 20 deg).
  input: {rudder: 2.865, elevon_left: 2.865, elevon_right: 2.865, throttle: 1.0}
  # eps: small, so the demand dominates and the preferred command only picks
  # the solution in the null space of B.
  regularization: 1.0e-6
  # mu: row weight holding higher-priority axes while lower ones are allocated.
  preserve: 1000.0

# Lexicographic priority, highest first. Pitch (the airframe is statically
# unstable in pitch, 5.2) and roll first; then axial force, lift and yaw
# share the freedom left; side force last (six demands, four controls: 5.7).
priorities:
  - [M, L]
  - [X, Z, N]
  - [Y]

solver:
  max_iterations: 30   # per level; n = 4 needs a handful
  tolerance: 1.0e-6    # relative unmet demand reported as "met"

# Anti-windup of the LQ integrators (flightsw/control/lq_alloc.py): an axis'
# demand counts as unmet when more than this fraction of its typical magnitude
# (1 / the axis weight above: 15 N of X, 20 N of Z, 20 N m of M, ...) is left; the
# altitude integrator holds while X, Z or M is unmet, the cross-track one
# while Y, L or N is.
unmet_threshold: 0.01

# Stuck surfaces (flightsw/control/stuck.py, docs/allocation_guidance.md): a
# surface whose measured position (the nav's actuator feedback) has stayed
# within still_deg of one value while being more than residual_deg away from
# the servo model of its commands, both for persist_s, is stuck: the allocator
# pins it where it is and re-allocates the others around it. Measured margins
# are in docs/allocation_guidance.md ("Stuck surfaces").
stuck:
  detect: true
  residual_deg: 0.1
  still_deg: 0.01
  persist_s: 0.2
  # the servo model's sub-step (wn h at most this), as the simulator's
  model_substep_wn_h: 0.1
  # flown while a surface is stuck when the allocation above has no flap (the
  # weight set `ours`): the split flap takes pitch (5.7: the fifth control
  # makes up for the lost one). "" to fly the configured one.
  allocation_variant: flap-secondary
  # when the last stuck surface is freed, that allocation flies on (the flap
  # preferring its trim, the freed elevons taking the pitch back at their
  # rates) until the flap is within this of its trim; then the configured
  # allocation takes over without a step in the flap command
  release_flap_deg: 0.05

# Variants, merged over the settings above (mappings key by key, lists replaced)
# when a weight set names one (`allocation_variant` in config/control/lq.yaml).
variants:
  # The split flap as a secondary pitch effector ("daisy chain"), for `ours-gust`
  # (docs/turbulence.md). The LQ still designs on rudder, elevons and throttle;
  # the allocator adds the flap as a fifth input, preferred at its scheduled
  # trim, so it moves only when the elevons cannot deliver the pitch moment
  # (their position or rate box binds). The elevons are allocated
  # over their *effective* range: DATCOM's symmetric-elevon data end at -15 deg
  # and its moment is flat from 15 to 20 deg (dCM -0.0407 / -0.0417), so travel
  # beyond 15 deg produces almost nothing, and an allocator that believed the
  # linear slope out to 20 deg would report the demand met when it is not.
  flap-secondary:
    inputs: [rudder, elevon_left, elevon_right, flap, throttle]
    limits:
      elevon_left:  {min_deg: -15.0, max_deg: 15.0, rate_deg_s: 120.0}
      elevon_right: {min_deg: -15.0, max_deg: 15.0, rate_deg_s: 120.0}
      # config/airframe/default.yaml: 0..40 deg; same servo as the elevons
      flap:         {min_deg: 0.0, max_deg: 40.0, rate_deg_s: 120.0}
    weights:
      # the elevons' weight: no priority needs it, since while the elevons can
      # reach the LQ's command that command is exact and costs nothing, so the
      # flap stays at its trim (a heavy flap weight would only let the
      # regularisation eat into the pitch moment once the flap is needed)
      input: {flap: 2.865}
    # pitch strictly first: the airframe diverges in pitch (+15.6 rad/s), not in
    # roll, and with the flap there is pitch authority to spare for it
    priorities:
      - [M]
      - [L]
      - [X, Z, N]
      - [Y]
