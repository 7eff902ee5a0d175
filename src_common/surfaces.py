"""The control surfaces by name, for both sides: which can stick, and the ``--stuck`` argument.

The simulator (``sim serve --stuck``, :meth:`sim.model.Simulator.stick_surface`)
and the flight software (``flightsw scenario|sitl --stuck``, the chain's
``declare_stuck``, the vehicle config) name surfaces the same way: the first
four entries of the actuator order (:data:`src_common.state.ACT_NAMES`), the
throttle not being a surface.
"""

from __future__ import annotations

import math

import numpy as np

#: the surfaces, in actuator order (indices 0..3 of ``ACT_NAMES``)
SURFACES = ("rudder", "elevon_left", "elevon_right", "flap")
N_SURF = 4


def surface_limits(actuators) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper position limits (rad) of the surfaces, in :data:`SURFACES`
    order, from an airframe's actuator config (``Airframe.actuators``)."""
    a = actuators
    lo = np.array([-a.rudder_limit_rad, -a.elevon_limit_rad, -a.elevon_limit_rad,
                   a.flap_min_rad])
    hi = np.array([a.rudder_limit_rad, a.elevon_limit_rad, a.elevon_limit_rad, a.flap_max_rad])
    return lo, hi


def surface_index(surface: int | str) -> int:
    """Actuator index (0..3) of a surface given by index or name (:data:`SURFACES`).

    Raises
    ------
    ValueError
        For anything else (the throttle included), naming the choices.
    """
    if isinstance(surface, str):
        if surface in SURFACES:
            return SURFACES.index(surface)
    elif isinstance(surface, (int, np.integer)) and not isinstance(surface, bool):
        if 0 <= int(surface) < N_SURF:
            return int(surface)
    raise ValueError(f"unknown surface {surface!r}; expected one of {', '.join(SURFACES)} "
                     f"(or their indices 0..{N_SURF - 1})")


def parse_stuck_arg(text: str) -> tuple[str, float | None]:
    """``SURFACE[@T]`` -> ``(surface, T in s or None)``, the ``--stuck`` argument.

    Raises
    ------
    ValueError
        One line naming what is wrong (unknown surface, bad time).
    """
    name, sep, when = str(text).partition("@")
    name = name.strip()
    if name not in SURFACES:
        raise ValueError(f"--stuck {text}: unknown surface {name!r}; expected SURFACE[@T] "
                         f"with SURFACE one of {', '.join(SURFACES)}")
    if not sep:
        return name, None
    try:
        t = float(when)
    except ValueError:
        t = math.nan
    if not (math.isfinite(t) and t >= 0.0):
        raise ValueError(f"--stuck {text}: bad time {when!r}; expected SURFACE@T with T in "
                         f"seconds >= 0")
    return name, t
