"""NED position about a home point to WGS84 latitude, longitude and altitude.

Flat earth on the WGS84 ellipsoid: the north and east offsets are divided by
the meridian and prime-vertical radii of curvature at the home latitude (plus
the altitude). The error grows with the square of the distance: along a
meridian it is below 1e-4 of the offset within 100 km (the radius changes by
about 1e-5 per km of latitude); east offsets follow the home parallel, not
the great circle, so a 10 km east offset is placed within about 1 cm of the
parallel, and the parallel lies about 10 km^2 * tan(lat) / (2 R) north of the
great circle (8 m at 45 deg). docs/link.md, "Telemetry streams".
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
        object.__setattr__(self, "_cos", math.cos(math.radians(self.lat_deg)))

    def to_geodetic(self, north_m: float, east_m: float, up_m: float) -> tuple[float, float, float]:
        """``(lat_deg, lon_deg, alt_m)`` of an NED offset (``up_m`` = -down)."""
        lat = self.lat_deg + math.degrees(north_m / (self._rm + self.alt_m + up_m))
        c = self._cos
        lon = self.lon_deg
        if c > 1e-9:
            lon += math.degrees(east_m / ((self._rn + self.alt_m + up_m) * c))
        lon = (lon + 180.0) % 360.0 - 180.0
        return lat, lon, self.alt_m + up_m

    def to_ned(self, lat_deg: float, lon_deg: float, alt_m: float) -> tuple[float, float, float]:
        """Inverse of :meth:`to_geodetic`: ``(north_m, east_m, down_m)``."""
        up = alt_m - self.alt_m
        north = math.radians(lat_deg - self.lat_deg) * (self._rm + alt_m)
        dlon = (lon_deg - self.lon_deg + 180.0) % 360.0 - 180.0
        east = math.radians(dlon) * (self._rn + alt_m) * self._cos
        return north, east, -up
