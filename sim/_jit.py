"""Moved to :mod:`src_common.jit`; kept for old imports."""

from src_common.jit import *  # noqa: F401,F403
