"""WGS84 normal gravity, Taylor-series method (thesis 4.2.3).

The thesis uses the Aerospace Blockset "WGS84 Gravity Model" block with its
Taylor-series option at 45 deg latitude. That method is NIMA TR8350.2:

1. normal gravity on the ellipsoid from the closed Somigliana formula (eq. 4-1)::

       g0(phi) = g_e (1 + k sin^2 phi) / sqrt(1 - e^2 sin^2 phi)

2. carried to height ``h`` above the ellipsoid with the second-order Taylor
   series (eq. 4-3)::

       g(h, phi) = g0(phi) [1 - 2/a (1 + f + m - 2 f sin^2 phi) h + 3 h^2 / a^2]

   where ``m = omega^2 a^2 b / GM``.

The result is the magnitude of normal gravity (gravitation plus centrifugal),
directed along the ellipsoid normal, i.e. NED +z to within the deflection of
the normal, which the simulator ignores. Between 0 and 20 km the series
differs from the exact closed-form normal gravity by less than 1.5e-6 m/s^2
(the series is first order in flattening, and drops the cubic term
-4 g (h/a)^3); tests/sim/test_gravity.py checks it against the closed form.
"""

from __future__ import annotations

import math

from src_common.jit import njit

# --- WGS84 defining and derived constants (NIMA TR8350.2, Tables 3.1 and 3.3)
A_WGS84 = 6378137.0  # m, semi-major axis
F_WGS84 = 1.0 / 298.257223563  # flattening
GM_WGS84 = 3986004.418e8  # m^3/s^2, earth's gravitational constant (with atmosphere)
OMEGA_WGS84 = 7292115.0e-11  # rad/s, angular velocity
B_WGS84 = 6356752.3142  # m, semi-minor axis
E2_WGS84 = 6.69437999014e-3  # first eccentricity squared
GAMMA_E = 9.7803253359  # m/s^2, normal gravity at the equator
GAMMA_P = 9.8321849378  # m/s^2, normal gravity at the poles
K_SOMIGLIANA = 0.00193185265241  # (b gamma_p) / (a gamma_e) - 1
M_WGS84 = OMEGA_WGS84**2 * A_WGS84**2 * B_WGS84 / GM_WGS84  # 0.00344978650684


@njit
def somigliana(lat_rad: float) -> float:
    """Normal gravity on the WGS84 ellipsoid at geodetic latitude ``lat_rad`` (m/s^2)."""
    s2 = math.sin(lat_rad) ** 2
    return GAMMA_E * (1.0 + K_SOMIGLIANA * s2) / math.sqrt(1.0 - E2_WGS84 * s2)


@njit
def wgs84_gravity(h_m: float, lat_rad: float) -> float:
    """WGS84 normal gravity by the Taylor-series method (TR8350.2 eq. 4-3).

    Parameters
    ----------
    h_m : float
        Height above the ellipsoid, m (the simulator passes altitude ``-Ze``).
    lat_rad : float
        Geodetic latitude, rad.

    Returns
    -------
    float
        Magnitude of normal gravity, m/s^2 (positive, acts along NED +z).
    """
    s2 = math.sin(lat_rad) ** 2
    g0 = GAMMA_E * (1.0 + K_SOMIGLIANA * s2) / math.sqrt(1.0 - E2_WGS84 * s2)
    c1 = 2.0 / A_WGS84 * (1.0 + F_WGS84 + M_WGS84 - 2.0 * F_WGS84 * s2)
    return g0 * (1.0 - c1 * h_m + 3.0 * h_m * h_m / (A_WGS84 * A_WGS84))
