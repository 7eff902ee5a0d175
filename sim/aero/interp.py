"""Fused, clamped, C1 table interpolation for the aerodynamic database.

Each axis is interpolated with a cubic Hermite polynomial whose node slopes are
the three-point (quadratic-exact) finite differences of a non-uniform grid,
one-sided at the ends. The result is continuous with a continuous first
derivative across grid points, reproduces linear data exactly, and is local
(four nodes per axis), so a lookup costs a fixed ``4**d`` multiply-adds per
stored value. Multi-dimensional tables are tensor products.

A table may carry several coefficients in its last dimension ("fused"
tables): the weights are computed once per lookup and applied to all of them,
which is what makes a whole-airframe evaluation cheap enough for 100 Hz RK4.
A caller with several tables on a common axis computes that axis' stencil once
(:func:`axis_weights`) and contracts each table with it (``contract*``): the
same products in the same order as ``interp*``, so the same bits.

Inputs outside an axis are clamped to its edge; every function returns a bit
mask with bit ``k`` set when axis ``k`` was clamped, so that the caller can
report that the aircraft has left the envelope the data covers.
"""

from __future__ import annotations

import numpy as np

from src_common.jit import njit


@njit
def axis_weights(grid, x, idx, w, off):
    """Stencil of one axis: node indices and weights for ``x`` on ``grid``.

    Fills ``idx[off:off+4]`` and ``w[off:off+4]`` (nodes i-1, i, i+1, i+2 of
    the interval ``[grid[i], grid[i+1]]`` holding x; nodes outside the grid get
    weight 0 and a valid index). Returns 1 if x was clamped, else 0.
    """
    n = grid.shape[0]
    clamped = 0
    if n == 1:
        for k in range(4):
            idx[off + k] = 0
            w[off + k] = 0.0
        w[off + 1] = 1.0
        return 1 if x != grid[0] else 0
    if x < grid[0]:
        x = grid[0]
        clamped = 1
    elif x > grid[n - 1]:
        x = grid[n - 1]
        clamped = 1
    # interval search: bisection (grids are short, but bisection keeps it O(log n))
    lo = 0
    hi = n - 1
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if grid[mid] <= x:
            lo = mid
        else:
            hi = mid
    i = lo
    h = grid[i + 1] - grid[i]
    t = (x - grid[i]) / h
    t2 = t * t
    t3 = t2 * t
    h00 = 2.0 * t3 - 3.0 * t2 + 1.0
    h10 = (t3 - 2.0 * t2 + t) * h
    h01 = -2.0 * t3 + 3.0 * t2
    h11 = (t3 - t2) * h
    cm1 = 0.0
    c0 = h00
    c1 = h01
    c2 = 0.0
    # slope at node i
    if i == 0:
        c0 -= h10 / h
        c1 += h10 / h
    else:
        a = grid[i] - grid[i - 1]
        b = h
        cm1 -= h10 * b / (a * (a + b))
        c0 += h10 * (b / (a * (a + b)) - a / (b * (a + b)))
        c1 += h10 * a / (b * (a + b))
    # slope at node i+1
    if i + 1 == n - 1:
        c0 -= h11 / h
        c1 += h11 / h
    else:
        a = h
        b = grid[i + 2] - grid[i + 1]
        c0 -= h11 * b / (a * (a + b))
        c1 += h11 * (b / (a * (a + b)) - a / (b * (a + b)))
        c2 += h11 * a / (b * (a + b))
    idx[off + 0] = i - 1 if i >= 1 else 0
    idx[off + 1] = i
    idx[off + 2] = i + 1
    idx[off + 3] = i + 2 if i + 2 <= n - 1 else n - 1
    w[off + 0] = cm1
    w[off + 1] = c0
    w[off + 2] = c1
    w[off + 3] = c2
    return clamped


@njit
def contract2(table, idx, w, oa, ob, out):
    """``out[k]`` = the 2-D tensor-product sum of ``table[n0, n1, k]`` over the
    stencils in ``idx``/``w`` at offsets ``oa`` and ``ob`` (from :func:`axis_weights`)."""
    nk = table.shape[2]
    for k in range(nk):
        out[k] = 0.0
    for a in range(4):
        wa = w[oa + a]
        if wa == 0.0:
            continue
        ia = idx[oa + a]
        for b in range(4):
            wb = wa * w[ob + b]
            if wb == 0.0:
                continue
            ib = idx[ob + b]
            for k in range(nk):
                out[k] += wb * table[ia, ib, k]


@njit
def contract3(table, idx, w, oa, ob, oc, out):
    """:func:`contract2` for a fused table ``table[n0, n1, n2, k]``."""
    nk = table.shape[3]
    for k in range(nk):
        out[k] = 0.0
    for a in range(4):
        wa = w[oa + a]
        if wa == 0.0:
            continue
        ia = idx[oa + a]
        for b in range(4):
            wb = wa * w[ob + b]
            if wb == 0.0:
                continue
            ib = idx[ob + b]
            for c in range(4):
                wc = wb * w[oc + c]
                if wc == 0.0:
                    continue
                ic = idx[oc + c]
                for k in range(nk):
                    out[k] += wc * table[ia, ib, ic, k]


@njit
def contract4s(table, idx, w, oa, ob, oc, od):
    """:func:`contract2` for a scalar table ``table[n0, n1, n2, n3]``; returns the value."""
    s = 0.0
    for a in range(4):
        wa = w[oa + a]
        if wa == 0.0:
            continue
        ia = idx[oa + a]
        for b in range(4):
            wb = wa * w[ob + b]
            if wb == 0.0:
                continue
            ib = idx[ob + b]
            for c in range(4):
                wc = wb * w[oc + c]
                if wc == 0.0:
                    continue
                ic = idx[oc + c]
                for d in range(4):
                    wd = wc * w[od + d]
                    if wd == 0.0:
                        continue
                    s += wd * table[ia, ib, ic, idx[od + d]]
    return s


@njit
def interp2v(g0, g1, table, x0, x1, out, idx, w):
    """2-D lookup of a fused table ``table[n0, n1, k]`` into ``out[k]``."""
    m = axis_weights(g0, x0, idx, w, 0)
    m |= axis_weights(g1, x1, idx, w, 4) << 1
    contract2(table, idx, w, 0, 4, out)
    return m


@njit
def interp3v(g0, g1, g2, table, x0, x1, x2, out, idx, w):
    """3-D lookup of a fused table ``table[n0, n1, n2, k]`` into ``out[k]``."""
    m = axis_weights(g0, x0, idx, w, 0)
    m |= axis_weights(g1, x1, idx, w, 4) << 1
    m |= axis_weights(g2, x2, idx, w, 8) << 2
    contract3(table, idx, w, 0, 4, 8, out)
    return m


@njit
def interp4s(g0, g1, g2, g3, table, x0, x1, x2, x3, idx, w):
    """4-D lookup of a scalar table ``table[n0, n1, n2, n3]``; returns (value, mask)."""
    m = axis_weights(g0, x0, idx, w, 0)
    m |= axis_weights(g1, x1, idx, w, 4) << 1
    m |= axis_weights(g2, x2, idx, w, 8) << 2
    m |= axis_weights(g3, x3, idx, w, 12) << 3
    return contract4s(table, idx, w, 0, 4, 8, 12), m


def interp_nd(grids: tuple[np.ndarray, ...], table: np.ndarray, x: tuple[float, ...]):
    """Convenience (not per-tick): look up any fused table of 2 or 3 axes.

    Returns ``(values, clamp_mask)``; ``table`` has the axes of ``grids``
    followed by one coefficient axis.
    """
    idx = np.zeros(16, dtype=np.int64)
    w = np.zeros(16)
    out = np.zeros(table.shape[-1])
    if len(grids) == 2:
        m = interp2v(grids[0], grids[1], table, x[0], x[1], out, idx, w)
    elif len(grids) == 3:
        m = interp3v(grids[0], grids[1], grids[2], table, x[0], x[1], x[2], out, idx, w)
    else:
        raise ValueError("interp_nd handles 2 or 3 grid axes")
    return out, int(m)
