"""USSA-1976 against the standard's own printed numbers.

Table I of "U.S. Standard Atmosphere, 1976" (NOAA/NASA/USAF) prints, per
geometric altitude, temperature to 3 decimals and pressure, density and speed
of sound to 5 significant figures. A printed value only pins the model to half
a unit in its last digit, so that is the bar for these rows (<= 5.6e-5
relative). The layer-base pressures, sea-level density and speed of sound are
printed with 5-7 figures and are held to 1e-5 relative or better.
"""

from __future__ import annotations

import numpy as np
import pytest

from src_common.atmosphere import isa, isa_array

# Table I, geometric altitude z (m): T (K), p (Pa), rho (kg/m^3), a (m/s),
# transcribed as printed.
TABLE_I = [
    (0.0, "288.150", "1.01325E+05", "1.2250E+00", "340.29"),
    (1000.0, "281.651", "8.9876E+04", "1.1117E+00", "336.43"),
    (5000.0, "255.676", "5.4048E+04", "7.3643E-01", "320.55"),
    (11000.0, "216.774", "2.2700E+04", "3.6480E-01", "295.15"),
    (15000.0, "216.650", "1.2112E+04", "1.9476E-01", "295.07"),
    (20000.0, "216.650", "5.5293E+03", "8.8910E-02", "295.07"),
]


def _half_unit(printed: str) -> float:
    """Half a unit in the last printed digit of a table entry."""
    mant, _, exp = printed.upper().partition("E")
    decimals = len(mant.split(".")[1]) if "." in mant else 0
    return 0.5 * 10.0 ** (-decimals) * 10.0 ** (int(exp) if exp else 0)


@pytest.mark.parametrize("row", TABLE_I, ids=[f"z={r[0]:.0f}" for r in TABLE_I])
def test_table_i_rows(row: tuple) -> None:
    z, *printed = row
    got = isa(z)
    for name, g, p in zip(("T", "p", "rho", "a"), got, printed, strict=True):
        ref = float(p)
        tol = _half_unit(p) * (1 + 1e-9)
        assert abs(g - ref) <= tol, f"{name} at z={z}: {g} vs table {p} (+-{tol})"


def _geometric(H: float) -> float:
    """Geometric altitude of a geopotential altitude (inverse of USSA eq. 18)."""
    r0 = 6356766.0
    return r0 * H / (r0 - H)


def test_layer_bases_and_sea_level_to_1e_5() -> None:
    # Sea level: the standard's defining values and its printed 1.2250 / 340.294.
    T, p, rho, a = isa(0.0)
    assert T == pytest.approx(288.15, rel=1e-12)
    assert p == pytest.approx(101325.0, rel=1e-12)
    assert rho == pytest.approx(1.2250, rel=1e-5)
    assert a == pytest.approx(340.294, rel=1e-5)
    # Layer bases (Table 4 of the standard, 7 figures) at geopotential 11 and 20 km.
    T, p, rho, _ = isa(_geometric(11000.0))
    assert T == pytest.approx(216.65, rel=1e-9)
    assert p == pytest.approx(22632.06, rel=1e-6)
    T, p, _, _ = isa(_geometric(20000.0))
    assert T == pytest.approx(216.65, rel=1e-9)
    assert p == pytest.approx(5474.889, rel=1e-6)


def test_continuous_at_layer_boundaries() -> None:
    for H in (11000.0, 20000.0):
        z = _geometric(H)
        lo, hi = isa(z - 1e-6), isa(z + 1e-6)
        for a, b in zip(lo, hi, strict=True):
            assert a == pytest.approx(b, rel=1e-9)


def test_hydrostatic_and_gas_law() -> None:
    # dp/dz = -rho g(z) with g = g0 (r0/(r0+z))^2, which is what the geopotential
    # definition means; checked by central differences through all three layers.
    r0, g0 = 6356766.0, 9.80665
    # (points kept off the layer kinks, where the second derivative jumps)
    for z in (500.0, 8000.0, 11030.0, 15000.0, 19990.0, 25000.0):
        dz = 0.5
        dpdz = (isa(z + dz)[1] - isa(z - dz)[1]) / (2 * dz)
        T, p, rho, a = isa(z)
        g = g0 * (r0 / (r0 + z)) ** 2
        assert dpdz == pytest.approx(-rho * g, rel=1e-6)
        assert p == pytest.approx(rho * 8314.32 / 28.9644 * T, rel=1e-12)
        assert a == pytest.approx(np.sqrt(1.4 * 8314.32 / 28.9644 * T), rel=1e-12)


def test_vectorised_wrapper_matches_scalar_and_shape() -> None:
    h = np.array([[0.0, 1000.0, 5000.0], [11000.0, 15000.0, 20000.0]])
    T, p, rho, a = isa_array(h)
    assert T.shape == h.shape
    for idx in np.ndindex(h.shape):
        assert (T[idx], p[idx], rho[idx], a[idx]) == isa(float(h[idx]))


def test_out_of_range_is_finite() -> None:
    for z in (-1e5, 1e5, 1e7):
        assert np.all(np.isfinite(isa(z)))
