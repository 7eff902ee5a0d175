"""Flight mode names <-> PX4-layout custom modes, on the vehicle's own table.

The vehicle identifies as ``MAV_AUTOPILOT_PX4`` and puts the commander's mode
in HEARTBEAT.custom_mode in PX4's layout (main mode bits 16-23, sub mode bits
24-31); ``DO_SET_MODE`` carries ``MAV_MODE_FLAG_CUSTOM_MODE_ENABLED`` in
param1, the main mode in param2, the sub mode in param3. The table is the
vehicle's (``flightsw.link.identity``): standby AUTO.READY, mission
AUTO.MISSION, hold AUTO.LOITER, terminate TERMINATION. PX4's other names
(``loiter``, ``rtl``, ``AUTO.LAND``, ``posctl``, ...) are accepted too, for
other PX4-layout vehicles; ours refuses them with a reason.
"""

from __future__ import annotations

from pymavlink.dialects.v20 import common as mavlink2

from flightsw.commander import MODE_NAMES, Mode
from flightsw.link import identity

#: commander mode name -> PX4 (main, sub)
COMMANDER_MODES: dict[str, tuple[int, int]] = {
    name: identity.PX4_MODE[Mode[name.upper()]] for name in MODE_NAMES}
_BY_CODE = {code: name for name, code in COMMANDER_MODES.items()}


def _px4_names() -> dict[str, tuple[int, int]]:
    out: dict[str, tuple[int, int]] = {}
    for sub, name in identity.AUTO_SUB_NAMES.items():
        out[f"auto.{name.lower()}"] = (identity.MAIN_AUTO, sub)
        out[name.lower()] = (identity.MAIN_AUTO, sub)
    for main, name in identity.MAIN_NAMES.items():
        if main != identity.MAIN_AUTO:
            out[name.lower()] = (main, 0)
    return out


PX4_NAMES = _px4_names()

split_custom_mode = identity.split_custom_mode
join_custom_mode = identity.join_custom_mode


def decode(base_mode: int, custom_mode: int, autopilot: int) -> str:
    """Name of a HEARTBEAT's mode: ``mission (AUTO.MISSION)``, ``AUTO.RTL``, or the raw
    numbers when the autopilot does not use PX4's layout."""
    if not base_mode & mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        return f"base_mode {base_mode} (no custom mode)"
    if autopilot != mavlink2.MAV_AUTOPILOT_PX4:
        return f"custom_mode {custom_mode}"
    main, sub = split_custom_mode(custom_mode)
    px4 = identity.mode_name(custom_mode)
    ours = _BY_CODE.get((main, sub if main == identity.MAIN_AUTO else 0))
    return f"{ours} ({px4})" if ours else px4


def names() -> list[str]:
    """Mode names :func:`encode` accepts: the commander's, then PX4's."""
    return list(COMMANDER_MODES) + [n for n in PX4_NAMES if n not in COMMANDER_MODES]


def encode(name: str) -> tuple[int, int, int]:
    """DO_SET_MODE params (base_mode, main, sub) for a mode name (case-insensitive).

    Raises
    ------
    KeyError
        for an unknown name.
    """
    key = name.strip().lower()
    main, sub = COMMANDER_MODES[key] if key in COMMANDER_MODES else PX4_NAMES[key]
    return mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub
