"""The compiled helpers against numpy, whose semantics they reproduce."""

from __future__ import annotations

import numpy as np
import pytest

from src_common.jit import clip_into


def test_clip_into_is_numpys_clip_bit_for_bit():
    rng = np.random.default_rng(3)
    specials = np.array([np.nan, 0.0, -0.0, np.inf, -np.inf, 1.0, -1.0])
    for _ in range(2000):
        n = 5
        x = np.where(rng.random(n) < 0.3, rng.choice(specials, n), rng.normal(0, 2, n))
        lo = np.where(rng.random(n) < 0.2, rng.choice(specials, n), rng.normal(-1, 1, n))
        hi = np.where(rng.random(n) < 0.2, rng.choice(specials, n), rng.normal(1, 1, n))
        want = np.clip(x, lo, hi)
        got = np.empty(n)
        clip_into(x, lo, hi, got)
        # the same values, NaN where numpy has NaN, and the same sign of every zero
        assert np.array_equal(want, got, equal_nan=True), (x, lo, hi)
        assert np.array_equal(np.signbit(want), np.signbit(got)), (x, lo, hi)


def test_flap_curve_refuses_a_non_finite_deflection():
    from flightsw.control.flap_curve import curve_at

    grid = np.linspace(0.0, 0.3, 4)
    curve = np.arange(24.0).reshape(4, 6)
    v, s = np.empty(6), np.empty(6)
    curve_at(curve, grid, 0.15, v, s)  # halfway between points 1 and 2
    assert np.allclose(v, curve[1] + 0.5 * (curve[2] - curve[1]))
    assert np.allclose(s, (curve[2] - curve[1]) / 0.1)
    curve_at(curve, grid, 9.0, v, None)  # clamped to the last point
    assert np.allclose(v, curve[3])
    for f in (np.nan, np.inf):
        with pytest.raises(ValueError, match="flap deflection must be finite"):
            curve_at(curve, grid, f, v, None)
