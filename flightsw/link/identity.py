"""The vehicle's MAVLink identity: HEARTBEAT fields and the flight-mode encoding.

The vehicle says it is ``MAV_AUTOPILOT_PX4`` / ``MAV_TYPE_FIXED_WING`` and
puts the commander's mode in ``custom_mode`` in PX4's layout
(``px4_custom_mode.h``: main mode in bits 16-23, sub mode in bits 24-31),
because both ground stations key their mode handling on the autopilot field:
QGroundControl's PX4 firmware plugin can set modes and start missions,
MAVSDK decodes ``custom_mode`` in PX4's layout for every autopilot but
ArduPilot and sets modes with ``MAV_CMD_DO_SET_MODE`` (param1
``MAV_MODE_FLAG_CUSTOM_MODE_ENABLED``, param2 main mode, param3 sub mode).
docs/link.md, "Identity and modes", gives the sources and the limits.

Commander mode -> PX4 mode::

    standby    AUTO.READY     (disarmed, nothing engaged)
    mission    AUTO.MISSION
    hold       AUTO.LOITER    (QGroundControl and MAVSDK call it "Hold")
    terminate  TERMINATION    (main mode 10, PX4 v1.13+; system_status FLIGHT_TERMINATION)
"""

from __future__ import annotations

from pymavlink.dialects.v20 import common as mavlink2

from flightsw.commander import Mode

# px4_custom_mode.h (PX4-Autopilot src/modules/commander/px4_custom_mode.h)
MAIN_MANUAL, MAIN_ALTCTL, MAIN_POSCTL, MAIN_AUTO, MAIN_ACRO, MAIN_OFFBOARD = 1, 2, 3, 4, 5, 6
MAIN_STABILIZED, MAIN_RATTITUDE, MAIN_SIMPLE, MAIN_TERMINATION = 7, 8, 9, 10
SUB_AUTO_READY, SUB_AUTO_TAKEOFF, SUB_AUTO_LOITER, SUB_AUTO_MISSION = 1, 2, 3, 4
SUB_AUTO_RTL, SUB_AUTO_LAND = 5, 6

MAIN_NAMES = {MAIN_MANUAL: "MANUAL", MAIN_ALTCTL: "ALTCTL", MAIN_POSCTL: "POSCTL",
              MAIN_AUTO: "AUTO", MAIN_ACRO: "ACRO", MAIN_OFFBOARD: "OFFBOARD",
              MAIN_STABILIZED: "STABILIZED", MAIN_RATTITUDE: "RATTITUDE",
              MAIN_SIMPLE: "SIMPLE", MAIN_TERMINATION: "TERMINATION"}
AUTO_SUB_NAMES = {SUB_AUTO_READY: "READY", SUB_AUTO_TAKEOFF: "TAKEOFF",
                  SUB_AUTO_LOITER: "LOITER", SUB_AUTO_MISSION: "MISSION",
                  SUB_AUTO_RTL: "RTL", SUB_AUTO_LAND: "LAND", 7: "RTGS", 8: "FOLLOW_TARGET",
                  9: "PRECLAND"}

AUTOPILOT = mavlink2.MAV_AUTOPILOT_PX4
VEHICLE_TYPE = mavlink2.MAV_TYPE_FIXED_WING

#: commander mode -> (PX4 main mode, sub mode)
PX4_MODE: dict[Mode, tuple[int, int]] = {
    Mode.STANDBY: (MAIN_AUTO, SUB_AUTO_READY),
    Mode.MISSION: (MAIN_AUTO, SUB_AUTO_MISSION),
    Mode.HOLD: (MAIN_AUTO, SUB_AUTO_LOITER),
    Mode.TERMINATE: (MAIN_TERMINATION, 0),
}
_FROM_PX4 = {v: k for k, v in PX4_MODE.items()}

_F = mavlink2
_AUTO_FLAGS = (_F.MAV_MODE_FLAG_AUTO_ENABLED | _F.MAV_MODE_FLAG_GUIDED_ENABLED
               | _F.MAV_MODE_FLAG_STABILIZE_ENABLED)


def join_custom_mode(main: int, sub: int) -> int:
    """PX4-layout ``custom_mode`` of ``(main, sub)``."""
    return ((int(sub) & 0xFF) << 24) | ((int(main) & 0xFF) << 16)


def split_custom_mode(custom_mode: int) -> tuple[int, int]:
    """``(main, sub)`` of a PX4-layout ``custom_mode``."""
    return (int(custom_mode) >> 16) & 0xFF, (int(custom_mode) >> 24) & 0xFF


# precomputed: the heartbeat path allocates nothing
_CUSTOM = {m: join_custom_mode(*PX4_MODE[m]) for m in Mode}


def custom_mode(mode: int) -> int:
    """HEARTBEAT ``custom_mode`` of a commander mode code (unknown codes: 0)."""
    try:
        return _CUSTOM[Mode(mode)]
    except ValueError:
        return 0


def base_mode(mode: int, armed: bool) -> int:
    """HEARTBEAT ``base_mode``: CUSTOM_MODE_ENABLED, SAFETY_ARMED when armed,
    AUTO|GUIDED|STABILIZE in mission and hold (the autopilot flies)."""
    b = _F.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    if armed:
        b |= _F.MAV_MODE_FLAG_SAFETY_ARMED
    if mode in (Mode.MISSION, Mode.HOLD):
        b |= _AUTO_FLAGS
    return b


def system_status(mode: int, armed: bool, health: int) -> int:
    """HEARTBEAT ``system_status``.

    terminate: FLIGHT_TERMINATION; disarmed: STANDBY; armed with any health
    flag set: CRITICAL; armed and healthy: ACTIVE.
    """
    if mode == Mode.TERMINATE:
        return _F.MAV_STATE_FLIGHT_TERMINATION
    if not armed:
        return _F.MAV_STATE_STANDBY
    return _F.MAV_STATE_CRITICAL if health else _F.MAV_STATE_ACTIVE


def mode_name(custom_mode_value: int) -> str:
    """PX4 name of a ``custom_mode`` (``AUTO.MISSION``, ``TERMINATION``, ...)."""
    main, sub = split_custom_mode(custom_mode_value)
    name = MAIN_NAMES.get(main, f"MAIN{main}")
    if main == MAIN_AUTO:
        return f"{name}.{AUTO_SUB_NAMES.get(sub, f'SUB{sub}')}"
    return name


class ModeRequestError(ValueError):
    """A mode request that names no commander mode; the message says why."""


def decode_mode_request(base: float, main: float, sub: float) -> Mode:
    """The commander mode a DO_SET_MODE (param1..3) or SET_MODE asks for.

    Parameters
    ----------
    base : float
        ``base_mode``; must carry ``MAV_MODE_FLAG_CUSTOM_MODE_ENABLED``
        (other flags, e.g. SAFETY_ARMED from MAVSDK, are ignored: arming is
        its own command).
    main, sub : float
        PX4 main and sub mode.

    Raises
    ------
    ModeRequestError
        Not finite or not integers, no custom-mode flag, or a PX4 mode this
        vehicle does not have.
    """
    vals = (base, main, sub)
    if not all(v == v and abs(v) < 1e9 and float(v) == int(v) for v in vals):
        raise ModeRequestError(f"mode parameters must be integers, got {base}, {main}, {sub}")
    b, m, s = (int(v) for v in vals)
    if not b & _F.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        raise ModeRequestError("mode: base mode without MAV_MODE_FLAG_CUSTOM_MODE_ENABLED "
                               "(use PX4 custom modes)")
    if m != MAIN_AUTO:
        s = 0
    mode = _FROM_PX4.get((m, s))
    if mode is None:
        raise ModeRequestError(f"mode {mode_name(join_custom_mode(m, s))} not available "
                               "(AUTO.MISSION, AUTO.LOITER, TERMINATION)")
    return mode
