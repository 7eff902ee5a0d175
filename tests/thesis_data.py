"""Numbers printed in the thesis, shared by several tests (independent of our code)."""

import math

import numpy as np

DEG = math.pi / 180.0

# (5.13), per degree for the surfaces and per unit throttle; rows X Y Z L M N,
# columns rudder, left elevon, right elevon, throttle. The PDF text lost the
# signs; worked out from 5.6 and our conventions:
# - throttle: thrust along +x (4000 N), 0.1 m below the c.g. gives +M (400);
# - elevons (trailing edge down): more lift (Z < 0), nose-down (M < 0), drag
#   (X < 0); left down rolls right (L > 0 for left, < 0 for right) with
#   adverse yaw (N < 0 for left, > 0 for right);
# - rudder (trailing edge left): side force to the right (+Y) on a fin aft
#   of the c.g., so nose-left (N < 0).
B513_DEG = np.array([
    [0.0, -7.4026, -7.4026, 4000.0],
    [166.41, 0.0, 0.0, 0.0],
    [0.0, -141.53, -141.53, 0.0],
    [0.0, 71.751, -71.751, 0.0],
    [0.0, -114.26, -114.26, 400.0],
    [-178.57, -8.3345, 8.3345, 0.0],
])
B513 = B513_DEG.copy()
B513[:, :3] /= DEG  # SI: per rad


def thesis_point() -> np.ndarray:
    """The thesis' operating point (5.12): 5000 m, U 140, W 7.5 m/s, theta 0.05352 rad."""
    x = np.zeros(12)
    x[2] = -5000.0
    x[3], x[5] = 140.0, 7.5
    x[7] = 0.05352
    return x
