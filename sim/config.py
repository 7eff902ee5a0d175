"""Moved to :mod:`src_common.config` (shared with the flight software); kept for old imports."""

from src_common.config import *  # noqa: F401,F403
