# Ground link (issue 10): MAVLink 2 over UDP. flightsw/link/service.py loads
# and validates this file (every error names the file and the key);
# docs/link.md explains each choice.
link:
  system_id: 1                 # this vehicle's MAVLink system id
  component_id: 1              # MAV_COMP_ID_AUTOPILOT1 (the only value accepted)
  # The one UDP socket the vehicle receives on (and sends from).
  bind:
    host: 0.0.0.0
    port: 14580
  # Ground stations the vehicle sends to from the start (PX4's SITL defaults).
  # A station heard from any other address is answered there too.
  endpoints:
    - {name: qgroundcontrol, host: 127.0.0.1, port: 14550}
    - {name: api, host: 127.0.0.1, port: 14540}     # MAVSDK, pymavlink scripts
  peer_timeout_s: 10.0         # a station not heard for this long is no longer answered
  # Bounded input per poll: whatever is beyond is left in the socket buffer
  # for the next poll (counted as deferred), never read in a loop.
  max_datagrams_per_poll: 256
  max_bytes_per_poll: 262144
  # Frames checked per poll (CRC, signature; valid or not): bounds a poll's
  # cost when datagrams are crafted to be full of frame headers.
  max_frames_per_poll: 128
  # ... and per datagram: the work between two socket reads (each releases the
  # GIL: what the link thread can keep the control chain waiting, about 0.3 ms)
  max_frames_per_datagram: 32
  # Messages passed on per poll (decoded and answered: the costly part). No
  # datagram is read once this is spent; the rest waits for the next poll.
  max_msgs_per_poll: 8
  # Per source address (host and port): a station sending faster than this has
  # its datagrams dropped unread, so one flooding address neither costs parsing
  # nor crowds the others out of max_datagrams_per_poll. Ground stations send a
  # few to tens of datagrams a second (a mission upload: one per item).
  rate_limit:
    datagrams_per_s: 200.0
    burst: 100.0               # datagrams at once after a quiet spell
    max_sources: 64            # buckets kept (the one heard longest ago goes first)
  max_peers: 8                 # stations streamed to besides the endpoints (each costs every stream)
  # A request the vehicle has not completed after this long is answered FAILED.
  ticket_timeout_s: 1.0
  statustext_per_poll: 8       # events sent per poll at most (the rest wait)
  # WGS84 position of the NED origin (altitude AMSL). The simulator's altitude
  # is above sea level, so alt_m is 0; latitude as in config/airframe (gravity).
  home:
    lat_deg: 45.0
    lon_deg: 0.0
    alt_m: 0.0
  # AUTOPILOT_VERSION: this software's own version (major, minor, patch).
  # QGroundControl warns once for a PX4-identified vehicle below 1.4.1.
  version: [0, 1, 0]
  uid: 0                       # AUTOPILOT_VERSION.uid (0: none)
  # Parameter values in PARAM_VALUE: bytewise (PX4's convention, what MAVSDK
  # decodes for a PX4 autopilot) or c_cast. The parameter service's own
  # ENCODING attribute overrides this when it has one.
  param_encoding: bytewise
  # Default stream rates, Hz (0: only on request). SET_MESSAGE_INTERVAL
  # changes them at run time; interval 0 restores these.
  streams:
    HEARTBEAT: 1.0
    SYS_STATUS: 1.0
    ATTITUDE: 10.0
    ATTITUDE_QUATERNION: 0.0
    GLOBAL_POSITION_INT: 5.0
    GPS_RAW_INT: 1.0
    LOCAL_POSITION_NED: 5.0
    VFR_HUD: 4.0
    SERVO_OUTPUT_RAW: 2.0
    EXTENDED_SYS_STATE: 1.0
    HOME_POSITION: 0.2
    NAMED_VALUE_INT: 1.0       # "HEALTH": the vehicle's health word
    AUTOPILOT_VERSION: 0.0
  max_stream_rate_hz: 50.0     # SET_MESSAGE_INTERVAL faster than this is refused
  # SERVO_OUTPUT_RAW maps surface angles over these airframe limits to PWM.
  airframe: default
  # MAVLink 2 message signing (docs/link.md, "Signing"). key_file: the 32-byte
  # secret key as 64 hexadecimal characters, relative to this file's folder or
  # absolute; null: signing off. `flightsw sitl --signing-key FILE` replaces it.
  signing:
    key_file: null
    link_id: 0                 # our signature's link id
    # accepted without a valid signature (they command nothing; an unsigned
    # HEARTBEAT is not a ground station's proof of life). Only these two may be named.
    allow_unsigned: [HEARTBEAT, RADIO_STATUS]
    # a signed stream first heard may be this far behind our timestamp (the
    # spec's one minute); an older one is refused as a replay
    new_stream_window_s: 60.0
  # Mission protocol (flightsw/link/mission.py validates this section).
  mission:
    retry_timeout_s: 0.25      # an item not received within this is requested again
    transfer_timeout_s: 3.0    # an upload silent for this long is given up
    max_items: 500             # a larger MISSION_COUNT is answered NO_SPACE
    current_interval_s: 1.0    # MISSION_CURRENT period (and at every leg change)
    load_timeout_s: 1.0        # the vehicle not done loading the mission within this: ERROR
    track_interval_s: 0.1      # the flown leg read from the record this often (ITEM_REACHED latency)
