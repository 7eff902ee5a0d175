"""The flap's scheduled load curve, evaluated per tick without allocation.

``D_flap`` of the gain schedule (:class:`flightsw.control.schedule.GainSchedule`)
holds the loads (X Y Z L M N) the split flap adds at each deflection of a
uniform ``flap_grid`` over flap zero, at the trim state: the flap's real,
nonlinear effect (its moment slope at 30 deg is about 60 % of that at a 5 deg
trim), for the allocation that uses it as a secondary pitch effector
(:mod:`flightsw.control.lq_alloc`).
"""

from __future__ import annotations

import math

import numpy as np

from src_common.jit import njit


def curve_at(curve: np.ndarray, grid: np.ndarray, f: float, value: np.ndarray,
             slope: np.ndarray | None) -> None:
    """Linear interpolation of a (nf, 6) curve on a uniform ``grid`` at ``f`` (clamped).

    Parameters
    ----------
    curve
        The loads at each grid point, (nf, 6).
    grid
        Uniform flap deflections, rad (nf,).
    f
        Flap deflection, rad; outside the grid the end segments' ends are taken.
    value
        Out: the loads at ``f`` (6,).
    slope
        Out, if given: the derivative of the segment ``f`` lies on (6,).

    Raises
    ------
    ValueError
        ``f`` is not finite.
    """
    if not math.isfinite(f):
        raise ValueError(f"flap deflection must be finite, got {f!r}")
    if slope is None:
        _curve_at(curve, grid, float(f), value, value, False)
    else:
        _curve_at(curve, grid, float(f), value, slope, True)


@njit
def _curve_at(curve, grid, f, value, slope, want_slope):
    """:func:`curve_at`'s loop, compiled (plain Python without numba)."""
    g0 = grid[0]
    dg = grid[1] - grid[0]
    n = grid.shape[0]
    k = int((f - g0) / dg)
    k = 0 if k < 0 else (n - 2 if k > n - 2 else k)
    t = f - (g0 + k * dg)
    if f < g0:
        t = 0.0
    elif f > grid[n - 1]:
        t = dg
    for r in range(6):
        s = (curve[k + 1, r] - curve[k, r]) / dg
        value[r] = curve[k, r] + s * t
        if want_slope:
            slope[r] = s
