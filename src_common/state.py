"""Index constants shared by the simulator, the wire protocol and the flight software.

State order is the thesis' (5.4): earth position, body velocity, Euler
angles, body rates.
"""

from __future__ import annotations

import numpy as np

# --- 12-state vector, thesis order
XN, YE, ZE, U, V, W, PHI, THETA, PSI, P, Q, R = range(12)
N_STATE = 12
STATE_NAMES = ("Xn", "Ye", "Ze", "U", "V", "W", "phi", "theta", "psi", "P", "Q", "R")

# --- actuator vector
RUDDER, ELEVON_L, ELEVON_R, FLAP, THROTTLE = range(5)
N_ACT = 5
ACT_NAMES = ("rudder", "elevon_left", "elevon_right", "flap", "throttle")

# --- navigation output of the simulator (what an INS/air-data suite would give)
# [t, x(12), alpha, beta, airspeed, mach, alt, qbar, thrust,
#  actuator positions (5: rudder, eL, eR, flap, throttle-state), clamp mask]
NAV_T = 0
NAV_X = slice(1, 13)
NAV_ALPHA, NAV_BETA, NAV_VT, NAV_MACH, NAV_ALT, NAV_QBAR, NAV_THRUST = range(13, 20)
NAV_ACT = slice(20, 25)
NAV_CLAMP = 25
N_NAV = 26
#: names of the nav vector's elements, in order (logs, CSV columns, messages)
NAV_NAMES: tuple[str, ...] = (
    ("t",) + STATE_NAMES
    + ("alpha", "beta", "airspeed", "mach", "alt", "qbar", "thrust")
    + ("rudder_pos", "elevon_left_pos", "elevon_right_pos", "flap_pos", "throttle_pos", "clamp")
)
assert len(NAV_NAMES) == N_NAV


def empty_nav() -> np.ndarray:
    return np.zeros(N_NAV)
