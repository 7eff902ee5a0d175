"""NED position about a home point to WGS84 latitude, longitude and altitude.

The flat-earth NED offset is read as PX4's map projection reads a local
position: a ground distance and an azimuth from home (azimuthal
equidistant). The point at that distance and azimuth is found on the WGS84
ellipsoid with Vincenty's direct formula (sub-millimetre), after the
distance at the aircraft's altitude is scaled to the ellipsoid by Euler's
radius of curvature in that azimuth. Altitude is home AMSL + up.
docs/link.md, "Telemetry streams", gives the test numbers.

The one projection between NED and latitude/longitude: the link's telemetry
(flightsw/link/streams.py) and the mission items (src_common/mission_items.py)
both use it, so a waypoint a ground station plans lies on the track the
aircraft reports.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

#: WGS84 semi-major axis, m, and first eccentricity squared
WGS84_A = 6378137.0
WGS84_E2 = 6.69437999014e-3


@dataclass(frozen=True)
class GeoOrigin:
    """The NED origin on the ellipsoid, with its radii precomputed."""

    lat_deg: float
    lon_deg: float
    alt_m: float

    def __post_init__(self) -> None:
        s = math.sin(math.radians(self.lat_deg))
        w = 1.0 - WGS84_E2 * s * s
        object.__setattr__(self, "_rm", WGS84_A * (1.0 - WGS84_E2) / (w * math.sqrt(w)))
        object.__setattr__(self, "_rn", WGS84_A / math.sqrt(w))

    def to_geodetic(self, north_m: float, east_m: float, up_m: float) -> tuple[float, float, float]:
        """``(lat_deg, lon_deg, alt_m)`` of an NED offset (``up_m`` = -down).

        The horizontal offset is a distance and an azimuth from home
        (azimuthal equidistant, as PX4's map projection); its point is found
        on the ellipsoid by Vincenty's direct formula, the distance first
        scaled from the altitude down to the ellipsoid.
        """
        h = self.alt_m + up_m
        d = math.hypot(north_m, east_m)
        if d == 0.0:
            return self.lat_deg, self.lon_deg, h
        ca, sa = north_m / d, east_m / d
        r = 1.0 / (ca * ca / self._rm + sa * sa / self._rn)  # Euler's radius in that azimuth
        d *= r / (r + h) if r + h > 0.0 else 1.0
        lat, dlon = _vincenty_direct(math.radians(self.lat_deg), ca, sa, d)
        lon = (self.lon_deg + math.degrees(dlon) + 180.0) % 360.0 - 180.0
        return math.degrees(lat), lon, h

    def from_geodetic(self, lat_deg: float, lon_deg: float,
                      alt_m: float) -> tuple[float, float, float]:
        """``(north_m, east_m, up_m)`` of a WGS84 point: the inverse of :meth:`to_geodetic`
        (Vincenty's inverse formula for the distance and azimuth from home, the
        distance then scaled from the ellipsoid up to the point's altitude)."""
        up = alt_m - self.alt_m
        d, ca, sa = _vincenty_inverse(math.radians(self.lat_deg), math.radians(lat_deg),
                                      math.radians((lon_deg - self.lon_deg + 180.0) % 360.0
                                                   - 180.0))
        if d == 0.0:
            return 0.0, 0.0, up
        r = 1.0 / (ca * ca / self._rm + sa * sa / self._rn)
        d *= (r + alt_m) / r if r + alt_m > 0.0 else 1.0
        return d * ca, d * sa, up


_F = 1.0 / 298.257223563
_B = WGS84_A * (1.0 - _F)


def _vincenty_direct(phi1: float, cos_az: float, sin_az: float, s: float) -> tuple[float, float]:
    """Latitude (rad) and longitude change (rad) at geodesic distance ``s`` (m)
    from latitude ``phi1`` in the azimuth (cos, sin): Vincenty (1975), direct."""
    a, b, f = WGS84_A, _B, _F
    tu1 = (1.0 - f) * math.tan(phi1)
    cu1 = 1.0 / math.sqrt(1.0 + tu1 * tu1)
    su1 = tu1 * cu1
    sigma1 = math.atan2(tu1, cos_az)
    sin_alpha = cu1 * sin_az
    cos2_alpha = 1.0 - sin_alpha * sin_alpha
    u2 = cos2_alpha * (a * a - b * b) / (b * b)
    big_a = 1.0 + u2 / 16384.0 * (4096.0 + u2 * (-768.0 + u2 * (320.0 - 175.0 * u2)))
    big_b = u2 / 1024.0 * (256.0 + u2 * (-128.0 + u2 * (74.0 - 47.0 * u2)))
    sigma = s / (b * big_a)
    for _ in range(20):
        c2sm = math.cos(2.0 * sigma1 + sigma)
        ss, cs = math.sin(sigma), math.cos(sigma)
        ds = big_b * ss * (c2sm + big_b / 4.0 * (cs * (-1.0 + 2.0 * c2sm * c2sm)
                                                  - big_b / 6.0 * c2sm * (-3.0 + 4.0 * ss * ss)
                                                  * (-3.0 + 4.0 * c2sm * c2sm)))
        new = s / (b * big_a) + ds
        if abs(new - sigma) < 1e-12:
            sigma = new
            break
        sigma = new
    c2sm = math.cos(2.0 * sigma1 + sigma)
    ss, cs = math.sin(sigma), math.cos(sigma)
    t = su1 * ss - cu1 * cs * cos_az
    phi2 = math.atan2(su1 * cs + cu1 * ss * cos_az,
                      (1.0 - f) * math.sqrt(sin_alpha * sin_alpha + t * t))
    lam = math.atan2(ss * sin_az, cu1 * cs - su1 * ss * cos_az)
    c = f / 16.0 * cos2_alpha * (4.0 + f * (4.0 - 3.0 * cos2_alpha))
    dlon = lam - (1.0 - c) * f * sin_alpha * (
        sigma + c * ss * (c2sm + c * cs * (-1.0 + 2.0 * c2sm * c2sm)))
    return phi2, dlon


def _vincenty_inverse(phi1: float, phi2: float, dlon: float) -> tuple[float, float, float]:
    """Geodesic distance (m) and the cosine and sine of the initial azimuth from
    latitude ``phi1`` to ``phi2`` across a longitude change ``dlon`` (rad): Vincenty
    (1975), inverse (converges everywhere but near the antipode, far beyond a
    mission's scale)."""
    a, b, f = WGS84_A, _B, _F
    u1, u2 = math.atan((1.0 - f) * math.tan(phi1)), math.atan((1.0 - f) * math.tan(phi2))
    su1, cu1, su2, cu2 = math.sin(u1), math.cos(u1), math.sin(u2), math.cos(u2)
    lam = dlon
    ss = cs = sig = c2a = c2sm = 0.0
    for _ in range(50):
        sl, cl = math.sin(lam), math.cos(lam)
        ss = math.hypot(cu2 * sl, cu1 * su2 - su1 * cu2 * cl)
        if ss == 0.0:
            return 0.0, 1.0, 0.0  # the same point
        cs = su1 * su2 + cu1 * cu2 * cl
        sig = math.atan2(ss, cs)
        sin_a = cu1 * cu2 * sl / ss
        c2a = 1.0 - sin_a * sin_a
        c2sm = cs - 2.0 * su1 * su2 / c2a if c2a > 1e-15 else 0.0
        c = f / 16.0 * c2a * (4.0 + f * (4.0 - 3.0 * c2a))
        new = dlon + (1.0 - c) * f * sin_a * (
            sig + c * ss * (c2sm + c * cs * (-1.0 + 2.0 * c2sm * c2sm)))
        if abs(new - lam) < 1e-13:
            lam = new
            break
        lam = new
    uu = c2a * (a * a - b * b) / (b * b)
    big_a = 1.0 + uu / 16384.0 * (4096.0 + uu * (-768.0 + uu * (320.0 - 175.0 * uu)))
    big_b = uu / 1024.0 * (256.0 + uu * (-128.0 + uu * (74.0 - 47.0 * uu)))
    ds = big_b * ss * (c2sm + big_b / 4.0 * (cs * (-1.0 + 2.0 * c2sm * c2sm)
                                              - big_b / 6.0 * c2sm * (-3.0 + 4.0 * ss * ss)
                                              * (-3.0 + 4.0 * c2sm * c2sm)))
    sl, cl = math.sin(lam), math.cos(lam)
    y, x = cu2 * sl, cu1 * su2 - su1 * cu2 * cl
    h = math.hypot(x, y)
    return b * big_a * (sig - ds), x / h, y / h
