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
