"""Flight log records -> the arrays the SITL summary and plots use."""

from __future__ import annotations

import numpy as np

from src_common.state import NAV_ACT, NAV_THRUST, NAV_X


def flight_arrays(records: np.ndarray) -> dict[str, np.ndarray]:
    """The telemetry arrays of ``flightsw.sitl.FlightApp.log`` from log records.

    Returns
    -------
    dict
        ``t`` mission time (s), ``x`` (n, 12) state from nav, ``ref`` (n, 12)
        guidance reference, ``surfaces`` (n, 4) measured rudder, elevons and
        flap (rad), ``thrust`` (n,) N, ``u`` (n, 5) the chain's command. Each
        a contiguous copy (the records can be dropped afterwards).
    """
    nav = records["nav"]
    return {
        "t": np.array(records["t_mission"], dtype=float),
        "x": np.array(nav[:, NAV_X], dtype=float),
        "ref": np.array(records["x_ref"], dtype=float),
        "surfaces": np.array(nav[:, NAV_ACT][:, :4], dtype=float),
        "thrust": np.array(nav[:, NAV_THRUST], dtype=float),
        "u": np.array(records["u_cmd"], dtype=float),
    }
