"""Moved to :mod:`src_common.atmosphere` (shared with the flight software); kept for old imports."""

from src_common.atmosphere import *  # noqa: F401,F403
