"""Optional numba JIT.

The per-step physics is written in the subset of Python that numba compiles.
With numba installed (the ``fast`` extra) it is compiled once and cached;
without it the very same functions run as plain Python, slower but identical
in result up to floating-point reassociation.
"""

from __future__ import annotations

import os

try:  # pragma: no cover - exercised by which extras are installed
    if os.environ.get("SRC_NO_JIT"):
        raise ImportError
    import numba as _numba

    HAVE_NUMBA = True
except ImportError:  # pragma: no cover
    _numba = None
    HAVE_NUMBA = False


def njit(*args, **kwargs):
    """``numba.njit(cache=True)`` when numba is available, identity otherwise."""
    if HAVE_NUMBA:
        kwargs.setdefault("cache", True)
        return _numba.njit(*args, **kwargs)
    if len(args) == 1 and callable(args[0]) and not kwargs:
        return args[0]
    return lambda f: f


@njit
def clip_into(x, lo, hi, out):
    """``np.clip(x, lo, hi, out=out)`` elementwise as numpy computes it (NaN passes;
    ``max`` then ``min``, taking the bound unless ``x`` is strictly inside), without
    numpy's Python-level wrapper (about 5 us a call): for 1-D arrays on a tick path."""
    for i in range(x.shape[0]):
        v = x[i]
        if not (v != v or v > lo[i]):
            v = lo[i]
        if not (v != v or v < hi[i]):
            v = hi[i]
        out[i] = v
