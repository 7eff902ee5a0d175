"""Moved to :mod:`src_common.state` (shared with the flight software); kept for old imports."""

from src_common.state import *  # noqa: F401,F403
