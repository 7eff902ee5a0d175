# The flight software on the aircraft's onboard computer: the profile the
# systemd unit starts (deploy/src-flightsw.service; docs/deploy.md). Copy it to
# /etc/src-flightsw/onboard.yaml and edit the copy; relative paths below are
# taken from the folder of the file they are written in.
hal: hardware                  # the servo/ECU outputs and the INS of onboard.hal_config
mission: default               # config/missions/default.yaml
airframe: default              # the model the gains were designed on
arch: lq-alloc
actuators: realistic
weights: ours-gust              # config/control/lq.yaml (as sitl.yaml)
schedule:                      # the grid of the schedule built for this config
  alt_m: [4000, 5000, 6000]    # (python -m flightsw schedule build --config onboard)
  mach: [0.40, 0.45, 0.50]
onboard:
  # HAL binding: channel map (backend, channel, pulse range, trim, reversal),
  # failsafe positions (outputs: failsafe_deg), nav input. A name under
  # config/hal/, or a file: on the aircraft a copy beside this one (hal.yaml).
  hal_config: hardware
  # summary.json, the flight log (log/flight-NNNN.srclog) and executive_stats.json:
  # the default of --out (the unit's StateDirectory)
  log_dir: /var/lib/src-flightsw
  link:                        # the MAVLink ground link (config/link.yaml, docs/link.md)
    bind_port: 14580           # the vehicle's UDP port
    gcs: ["192.168.1.10:14550"]  # ground station(s) sent to from the start: HOST:PORT
    signing_key: null          # a key file (64 hex characters), e.g. signing.key; null: off
  preflight:                   # python -m flightsw preflight
    nav_wait_s: 2.0            # listen this long for nav frames
    gcs_wait_s: 5.0            # ... and for a ground station's HEARTBEAT
