"""Independent WGS84 geodesy for the tests (not the product's code): the meridian
arc by numerical integration and Vincenty's inverse formula, written from the
textbook (Vincenty 1975) separately from src_common/geo.py."""

import math

import numpy as np

WGS84_A = 6378137.0
WGS84_E2 = 6.69437999014e-3


def meridian_arc(lat0, lat1, h=0.0, n=2000):
    """Meridian arc length at height h between two latitudes (integral of M(phi) + h)."""
    phis = np.linspace(math.radians(lat0), math.radians(lat1), n + 1)
    m = WGS84_A * (1 - WGS84_E2) / (1 - WGS84_E2 * np.sin(phis) ** 2) ** 1.5 + h
    return float(np.sum((m[1:] + m[:-1]) * np.diff(phis)) / 2.0)  # trapezoid rule


def vincenty_inverse(lat1, lon1, lat2, lon2):
    """Geodesic distance (m) and initial azimuth (rad) on WGS84 (Vincenty inverse)."""
    a, f = 6378137.0, 1 / 298.257223563
    b = a * (1 - f)
    L = math.radians(lon2 - lon1)
    U1, U2 = math.atan((1 - f) * math.tan(math.radians(lat1))), math.atan(
        (1 - f) * math.tan(math.radians(lat2)))
    sU1, cU1, sU2, cU2 = math.sin(U1), math.cos(U1), math.sin(U2), math.cos(U2)
    lam = L
    for _ in range(200):
        sl, cl = math.sin(lam), math.cos(lam)
        ss = math.hypot(cU2 * sl, cU1 * sU2 - sU1 * cU2 * cl)
        cs = sU1 * sU2 + cU1 * cU2 * cl
        sig = math.atan2(ss, cs)
        sa = cU1 * cU2 * sl / ss
        c2a = 1 - sa * sa
        c2sm = cs - 2 * sU1 * sU2 / c2a if c2a > 1e-15 else 0.0
        C = f / 16 * c2a * (4 + f * (4 - 3 * c2a))
        lam_new = L + (1 - C) * f * sa * (sig + C * ss * (c2sm + C * cs * (-1 + 2 * c2sm ** 2)))
        if abs(lam_new - lam) < 1e-13:
            lam = lam_new
            break
        lam = lam_new
    u2 = c2a * (a * a - b * b) / (b * b)
    A = 1 + u2 / 16384 * (4096 + u2 * (-768 + u2 * (320 - 175 * u2)))
    B = u2 / 1024 * (256 + u2 * (-128 + u2 * (74 - 47 * u2)))
    ds = B * ss * (c2sm + B / 4 * (cs * (-1 + 2 * c2sm ** 2)
                                   - B / 6 * c2sm * (-3 + 4 * ss ** 2) * (-3 + 4 * c2sm ** 2)))
    az = math.atan2(cU2 * math.sin(lam), cU1 * sU2 - sU1 * cU2 * math.cos(lam))
    return b * A * (sig - ds), az
