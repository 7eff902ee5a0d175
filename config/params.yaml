# Parameter table of the ground link (issue 10): every tunable the parameter
# protocol serves (PARAM_REQUEST_LIST / _READ / PARAM_SET / PARAM_VALUE).
# flightsw/link/params.py loads and validates it (errors name the file and the
# key); docs/link.md "Parameters" is generated from it (a test checks they agree).
#   name   MAVLink param_id, <= 16 characters, upper case
#   type   REAL32 or INT32 (MAV_PARAM_TYPE_*)
#   min, max, units, description
#   key    the config value it mirrors, file:section.key (its default, read at load)
#   apply  link: applied inside the link (stream rates);
#          vehicle: port.submit("set_param"), applied between control ticks
params:
  # --- navigation gate (config/vehicle.yaml navgate; stale < coast, stale < timeout)
  - {name: NAV_STALE_S, type: REAL32, min: 0.005, max: 0.2, units: s, apply: vehicle,
     key: "vehicle.yaml:navgate.stale_s",
     description: "nav sample older than this is a dropout"}
  - {name: NAV_COAST_S, type: REAL32, min: 0.0, max: 0.5, units: s, apply: vehicle,
     key: "vehicle.yaml:navgate.coast_s",
     description: "attitude predicted from the last rates for at most this long"}
  - {name: NAV_TIMEOUT_S, type: REAL32, min: 0.05, max: 2.0, units: s, apply: vehicle,
     key: "vehicle.yaml:navgate.timeout_s",
     description: "no good nav data this long: the gate's action is due"}
  # --- ground commands (config/vehicle.yaml ground_commands)
  - {name: GC_CLIMB_RATE, type: REAL32, min: 0.5, max: 20.0, units: m/s, apply: vehicle,
     key: "vehicle.yaml:ground_commands.climb_rate_m_s",
     description: "DO_CHANGE_ALTITUDE climb/descent rate of the hold"}
  # --- LQ weights: Bryson maxima of the weight set the vehicle flies (the
  # default shown is `ours-gust`, the SITL's). A change re-designs the gain off the
  # control path (flightsw/control/resolve.py) at the current flight condition,
  # and again as it moves; the new gain flies from the design's completion.
  - {name: LQ_MAX_ALT, type: REAL32, min: 0.02, max: 10.0, units: m, apply: vehicle,
     key: "control/lq.yaml:sets.ours-gust.max_position_m[2]",
     description: "Bryson maximum of the altitude error (smaller: tighter altitude)"}
  - {name: LQ_MAX_XTRACK, type: REAL32, min: 0.05, max: 50.0, units: m, apply: vehicle,
     key: "control/lq.yaml:sets.ours-gust.max_position_m[1]",
     description: "Bryson maximum of the cross-track error"}
  - {name: LQ_MAX_ALT_INT, type: REAL32, min: 0.01, max: 100.0, units: m s, apply: vehicle,
     key: "control/lq.yaml:sets.ours-gust.integrators.alt",
     description: "Bryson maximum of the altitude integrator"}
  - {name: LQ_MAX_ELEVON, type: REAL32, min: 0.5, max: 20.0, units: deg, apply: vehicle,
     key: "control/lq.yaml:sets.ours-gust.max_inputs.elevon_deg",
     description: "Bryson maximum of each elevon's LQ input (larger: softer pitch)"}
  # --- telemetry stream rates (config/link.yaml link.streams; 0 = on request only)
  - {name: SR_SYS_STATUS, type: REAL32, min: 0.0, max: 50.0, units: Hz, apply: link,
     key: "link.yaml:link.streams.SYS_STATUS", description: "SYS_STATUS rate"}
  - {name: SR_ATTITUDE, type: REAL32, min: 0.0, max: 50.0, units: Hz, apply: link,
     key: "link.yaml:link.streams.ATTITUDE", description: "ATTITUDE rate"}
  - {name: SR_ATT_QUAT, type: REAL32, min: 0.0, max: 50.0, units: Hz, apply: link,
     key: "link.yaml:link.streams.ATTITUDE_QUATERNION", description: "ATTITUDE_QUATERNION rate"}
  - {name: SR_GLOBAL_POS, type: REAL32, min: 0.0, max: 50.0, units: Hz, apply: link,
     key: "link.yaml:link.streams.GLOBAL_POSITION_INT", description: "GLOBAL_POSITION_INT rate"}
  - {name: SR_GPS_RAW, type: REAL32, min: 0.0, max: 50.0, units: Hz, apply: link,
     key: "link.yaml:link.streams.GPS_RAW_INT", description: "GPS_RAW_INT rate"}
  - {name: SR_LOCAL_POS, type: REAL32, min: 0.0, max: 50.0, units: Hz, apply: link,
     key: "link.yaml:link.streams.LOCAL_POSITION_NED", description: "LOCAL_POSITION_NED rate"}
  - {name: SR_VFR_HUD, type: REAL32, min: 0.0, max: 50.0, units: Hz, apply: link,
     key: "link.yaml:link.streams.VFR_HUD", description: "VFR_HUD rate"}
  - {name: SR_SERVO_OUT, type: REAL32, min: 0.0, max: 50.0, units: Hz, apply: link,
     key: "link.yaml:link.streams.SERVO_OUTPUT_RAW", description: "SERVO_OUTPUT_RAW rate"}
  - {name: SR_EXT_STATE, type: REAL32, min: 0.0, max: 50.0, units: Hz, apply: link,
     key: "link.yaml:link.streams.EXTENDED_SYS_STATE", description: "EXTENDED_SYS_STATE rate"}
  - {name: SR_HOME_POS, type: REAL32, min: 0.0, max: 50.0, units: Hz, apply: link,
     key: "link.yaml:link.streams.HOME_POSITION", description: "HOME_POSITION rate"}
  - {name: SR_HEALTH, type: REAL32, min: 0.0, max: 50.0, units: Hz, apply: link,
     key: "link.yaml:link.streams.NAMED_VALUE_INT", description: "NAMED_VALUE_INT HEALTH rate"}
