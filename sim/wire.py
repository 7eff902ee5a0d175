"""Moved to :mod:`src_common.wire` (shared with the flight software); kept for old imports."""

from src_common.wire import *  # noqa: F401,F403
