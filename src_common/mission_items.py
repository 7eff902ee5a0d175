"""Mission legs <-> MAVLink mission items (MISSION_ITEM_INT), shared by the vehicle and gcs_tools.

A mission dict (the ``config/missions/*.yaml`` format: ``start`` and ``legs``
of ``hold``, ``climb``, ``descent`` and ``turn``) maps to a plan of standard
MAV_CMDs that QGroundControl's plan view shows for a fixed wing
(docs/link.md "Mission items"):

======================  ======================================================
mission                 items
======================  ======================================================
start                   ``NAV_WAYPOINT`` at the start point, ``z`` the start
                        altitude, ``param4`` the start heading (deg); then
                        ``DO_CHANGE_SPEED`` (speed type airspeed, ``param2``
                        the mission airspeed)
hold                    ``NAV_WAYPOINT`` at the end of the straight leg:
                        ``duration_s = distance / airspeed``
climb / descent         ``DO_CHANGE_SPEED`` (speed type climb / descent speed,
                        ``param2`` the rate in m/s), then
                        ``NAV_CONTINUE_AND_CHANGE_ALT`` (``param1`` 1 climbing /
                        2 descending, ``z`` the altitude at the end)
turn                    ``NAV_LOITER_TURNS`` centred on the turn:
                        ``param1 = heading_change / 360``, ``param3`` the
                        radius ``R = V T / (2 pi)``, positive clockwise
                        (right turn), negative counter-clockwise
======================  ======================================================

Every leg is one NAV item (:func:`leg_item_seqs` gives their seqs); DO items
set what the next NAV items fly with. Positions: the link's projection
about :class:`Home` (:mod:`src_common.geo`: distance and azimuth from home on
WGS84, at the point's AMSL altitude), as the telemetry reports the aircraft; altitudes
in ``MAV_FRAME_GLOBAL_RELATIVE_ALT`` are the mission's altitudes (the NED
origin is at Home). Item positions follow the ideal path (no transition
blends); they place the legs on a map and are checked for consistency, the
vehicle flies guidance's smoothed path.

Round trip: ``items_to_mission(mission_to_items(m, h), h, base=m)`` returns
``m``'s ``start`` and ``legs`` exactly (also after the float32 of the wire)
for values given to the resolutions of :data:`RESOLUTION`.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass

import numpy as np

from src_common.geo import GeoOrigin

# MAVLink values (common.xml); plain ints so that this module needs no pymavlink.
MAV_CMD_NAV_WAYPOINT = 16
MAV_CMD_NAV_LOITER_TURNS = 18
MAV_CMD_NAV_CONTINUE_AND_CHANGE_ALT = 30
MAV_CMD_DO_CHANGE_SPEED = 178
MAV_FRAME_GLOBAL = 0
MAV_FRAME_MISSION = 2
MAV_FRAME_GLOBAL_RELATIVE_ALT = 3
MAV_FRAME_GLOBAL_INT = 5
MAV_FRAME_GLOBAL_RELATIVE_ALT_INT = 6
MAV_MISSION_TYPE_MISSION = 0
SPEED_TYPE_AIRSPEED = 0
SPEED_TYPE_GROUNDSPEED = 1
SPEED_TYPE_CLIMB_SPEED = 2
SPEED_TYPE_DESCENT_SPEED = 3

NAV_COMMANDS = (MAV_CMD_NAV_WAYPOINT, MAV_CMD_NAV_LOITER_TURNS, MAV_CMD_NAV_CONTINUE_AND_CHANGE_ALT)
KNOWN_COMMANDS = NAV_COMMANDS + (MAV_CMD_DO_CHANGE_SPEED,)
_AMSL_FRAMES = (MAV_FRAME_GLOBAL, MAV_FRAME_GLOBAL_INT)
_RELATIVE_FRAMES = (MAV_FRAME_GLOBAL_RELATIVE_ALT, MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
_NAV_FRAMES = _AMSL_FRAMES + _RELATIVE_FRAMES
_DO_FRAMES = (MAV_FRAME_MISSION,) + _NAV_FRAMES

#: Resolution to which values derived from item geometry are recovered (a
#: value given to this resolution round-trips exactly). Values carried in a
#: float32 field on their own (altitudes, airspeed, rates, heading) come back as
#: the shortest decimal of that float32: exact for up to 7 significant digits.
RESOLUTION = {
    "north_m": 0.1, "east_m": 0.1,   # degE7 is 1.1 cm
    "duration_s": 0.01,              # hold: distance / airspeed
    "period_s": 0.001,               # turn: 2 pi R / V (R a float32)
    "rate_deg_s": 1e-6,
    "heading_change_deg": 0.001,     # 360 * turns (a float32)
    "by_m": 0.001,
}

#: Largest offset (m) of an item's position from where the legs before it put
#: it (hold waypoint off the track, turn centre off the abeam point at the
#: radius): the mission is rejected beyond it. Positions are degE7 (1.1 cm).
GEOMETRY_TOLERANCE_M = 1.0

_DEG = math.pi / 180.0


@dataclass(frozen=True)
class MissionItem:
    """One MISSION_ITEM_INT; fields named as in the message."""

    seq: int
    frame: int
    command: int
    current: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: int  # latitude degE7 (0 for non-positional commands)
    y: int  # longitude degE7
    z: float  # altitude m
    mission_type: int = 0


@dataclass(frozen=True)
class Home:
    """WGS84 latitude, longitude (deg) and AMSL altitude (m) of the NED origin."""

    lat_deg: float
    lon_deg: float
    alt_m: float


class MissionItemError(ValueError):
    """A mission item (or the mission) cannot be mapped; names the seq and the field."""

    def __init__(self, seq: int | None, field: str, problem: str):
        self.seq = seq
        self.field = field
        self.problem = problem
        where = f"mission item {seq}" if seq is not None else "mission"
        super().__init__(f"{where}: {field}: {problem}")

    def __reduce__(self):  # picklable with its arguments (worker processes)
        return (type(self), (self.seq, self.field, self.problem))


# ---------------------------------------------------------------- geometry

def ned_to_latlon(home: Home, north_m: float, east_m: float,
                  alt_m: float = 0.0) -> tuple[int, int]:
    """NED offset about ``home`` to (lat, lon) in degE7 (rounded), ``alt_m`` above Home.

    The link's projection (:class:`src_common.geo.GeoOrigin`: a distance and an
    azimuth from home, on WGS84 at the point's altitude), so the items lie on
    the track the aircraft's telemetry reports.
    """
    lat, lon, _ = _origin(home).to_geodetic(north_m, east_m, alt_m)
    return int(round(lat * 1e7)), int(round(lon * 1e7))


def latlon_to_ned(home: Home, lat_e7: int, lon_e7: int,
                  alt_m: float = 0.0) -> tuple[float, float]:
    """Inverse of :func:`ned_to_latlon`: (north, east) in m about ``home``."""
    n, e, _ = _origin(home).from_geodetic(lat_e7 * 1e-7, lon_e7 * 1e-7, home.alt_m + alt_m)
    return n, e


def _origin(home: Home) -> GeoOrigin:
    return GeoOrigin(home.lat_deg, home.lon_deg, home.alt_m)


_F32_MAX = float(np.finfo(np.float32).max)


def _f32(v: float) -> float:
    """The shortest decimal that rounds to the same float32 as ``v``."""
    with np.errstate(over="ignore"):  # beyond float32's range: inf, checked by the callers
        return float(str(np.float32(v)))


def _f32_positive(seq: int | None, key: str, v: float) -> float:
    """:func:`_f32` of a value that must stay a finite number > 0 once rounded to
    float32 (a speed of 1e-50 is > 0 as a double and 0 on the wire)."""
    r = _f32(v)
    if not (math.isfinite(r) and r > 0.0):
        raise MissionItemError(seq, key, f"expected a finite number > 0 in float32, got {v!r}")
    return r


def _res(key: str, v: float) -> float:
    """``v`` rounded to the decimal resolution of ``key`` (:data:`RESOLUTION`)."""
    return round(v, int(round(-math.log10(RESOLUTION[key])))) + 0.0  # + 0.0: no -0.0


def _num(leg: dict, key: str, where: str, default: float | None = None) -> float:
    v = leg.get(key, default)
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise MissionItemError(None, f"{where}.{key}", f"expected a finite number, got {v!r}")
    return float(v)


# ---------------------------------------------------------------- mission -> items

def mission_to_items(mission: dict, home: Home) -> list[MissionItem]:
    """The mission items of a mission dict (see the module docstring for the mapping).

    Parameters
    ----------
    mission : dict
        A mission in the ``config/missions`` format (validate it with
        ``guidance.Mission.from_dict`` for the envelope; here only the shape).
    home : Home
        The NED origin.

    Returns
    -------
    list[MissionItem]
        ``seq`` 0.., frame ``GLOBAL_RELATIVE_ALT`` for positions, ``MISSION`` for DO items.

    Raises
    ------
    MissionItemError
        A key is missing or not a finite number (``seq`` None, ``field`` the key).
    """
    st = mission.get("start")
    if not isinstance(st, dict):
        raise MissionItemError(None, "start", "expected a mapping")
    n = _num(st, "north_m", "start", 0.0)
    e = _num(st, "east_m", "start", 0.0)
    h = _num(st, "altitude_m", "start")
    V = _num(st, "airspeed_m_s", "start")
    hdg = _num(st, "heading_deg", "start", 0.0)
    if V <= 0.0:
        raise MissionItemError(None, "start.airspeed_m_s", f"must be > 0, got {V}")
    legs = mission.get("legs")
    if not isinstance(legs, list) or not legs:
        raise MissionItemError(None, "legs", "expected a non-empty list")
    items: list[MissionItem] = []

    def add(frame: int, cmd: int, p1: float = 0.0, p2: float = 0.0, p3: float = 0.0,
            p4: float = 0.0, north: float | None = None, east: float | None = None,
            z: float = 0.0) -> None:
        x = y = 0
        if north is not None:
            x, y = ned_to_latlon(home, north, east, z)
        items.append(MissionItem(len(items), frame, cmd, int(not items), 1,
                                 float(p1), float(p2), float(p3), float(p4), x, y, float(z)))

    rel = MAV_FRAME_GLOBAL_RELATIVE_ALT
    add(rel, MAV_CMD_NAV_WAYPOINT, p4=hdg, north=n, east=e, z=h)
    add(MAV_FRAME_MISSION, MAV_CMD_DO_CHANGE_SPEED, SPEED_TYPE_AIRSPEED, V, -1.0)
    psi = hdg * _DEG
    for k, leg in enumerate(legs):
        where = f"legs[{k}]"
        if not isinstance(leg, dict):
            raise MissionItemError(None, where, f"expected a mapping, got {leg!r}")
        kind = leg.get("type")
        if kind == "hold":
            d = V * _num(leg, "duration_s", where)
            n, e = n + d * math.cos(psi), e + d * math.sin(psi)
            add(rel, MAV_CMD_NAV_WAYPOINT, north=n, east=e, z=h)
        elif kind in ("climb", "descent"):
            rate = _num(leg, "rate_m_s", where)
            if not 0.0 < rate < V:
                raise MissionItemError(None, f"{where}.rate_m_s",
                                       f"must be in (0, {V}), got {rate}")
            up = kind == "climb"
            if "by_m" in leg:
                change = _num(leg, "by_m", where)
                h_end = h + change if up else h - change
            else:
                h_end = _num(leg, "to_altitude_m", where)
                change = abs(h_end - h)
            if change <= 0.0 or (h_end > h) != up:
                raise MissionItemError(None, where, f"a {kind} from {h} m cannot end at {h_end} m")
            d = math.sqrt(V * V - rate * rate) * change / rate
            n, e, h = n + d * math.cos(psi), e + d * math.sin(psi), h_end
            add(MAV_FRAME_MISSION, MAV_CMD_DO_CHANGE_SPEED,
                SPEED_TYPE_CLIMB_SPEED if up else SPEED_TYPE_DESCENT_SPEED, rate, -1.0)
            add(rel, MAV_CMD_NAV_CONTINUE_AND_CHANGE_ALT, 1.0 if up else 2.0, z=h)
        elif kind == "turn":
            if "period_s" in leg:
                omega = 2.0 * math.pi / _num(leg, "period_s", where)
            else:
                omega = _num(leg, "rate_deg_s", where) * _DEG
            dpsi = _num(leg, "heading_change_deg", where, 360.0)
            direction = leg.get("direction", "right")
            if direction not in ("right", "left") or omega <= 0.0 or dpsi <= 0.0:
                raise MissionItemError(None, where, "needs a positive period or rate, a positive "
                                       "heading_change_deg and direction right or left")
            s = 1.0 if direction == "right" else -1.0
            R = V / omega
            cn, ce = n - s * R * math.sin(psi), e + s * R * math.cos(psi)
            add(rel, MAV_CMD_NAV_LOITER_TURNS, dpsi / 360.0, 0.0, s * R, 0.0,
                north=cn, east=ce, z=h)
            psi += s * dpsi * _DEG
            n, e = cn + s * R * math.sin(psi), ce - s * R * math.cos(psi)
        else:
            raise MissionItemError(None, f"{where}.type", f"unknown leg type {kind!r}")
    return items


def leg_item_seqs(items: list[MissionItem]) -> list[int]:
    """The seq of each leg's NAV item (leg ``k`` is ``leg_item_seqs(items)[k]``).

    Item 0 is the start; every NAV command after it is one leg. The record's
    ``leg`` index maps to ``MISSION_CURRENT.seq`` through this list.
    """
    return [it.seq for it in items[1:] if it.command in NAV_COMMANDS]


# ---------------------------------------------------------------- items -> mission

def _need(it: MissionItem, name: str) -> float:
    v = float(getattr(it, name))
    # the params and z are float32 on the wire: beyond float32's range is no number
    if not math.isfinite(v) or (name != "x" and name != "y" and abs(v) > _F32_MAX):
        raise MissionItemError(it.seq, name, f"must be a finite number, got {v}")
    return v


def _altitude(it: MissionItem, home: Home) -> float:
    z = _need(it, "z")
    if it.frame in _RELATIVE_FRAMES:
        return _f32(z)
    return round(_f32(z) - home.alt_m, 3)


def _position(it: MissionItem, home: Home) -> tuple[float, float]:
    """North, east (m) of a positional item (at its own altitude's radius)."""
    if not (-900_000_000 <= it.x <= 900_000_000):
        raise MissionItemError(it.seq, "x", f"latitude {it.x} degE7 outside +-90 deg")
    if not (-1_800_000_000 <= it.y <= 1_800_000_000):
        raise MissionItemError(it.seq, "y", f"longitude {it.y} degE7 outside +-180 deg")
    return latlon_to_ned(home, it.x, it.y, _altitude(it, home))


def items_to_mission(items: list[MissionItem], home: Home, base: dict | None = None,
                     tolerance_m: float = GEOMETRY_TOLERANCE_M) -> dict:
    """The mission dict of a list of mission items, every item validated.

    Parameters
    ----------
    items : list[MissionItem]
        A whole mission (``seq`` 0..n-1, ``mission_type`` MISSION).
    home : Home
        The NED origin the positions are about.
    base : dict, optional
        A mission dict whose other sections (name, trim, limits, smoothing,
        capture) the result keeps, and whose legs of the same type give the
        form of each leg (``by_m`` or ``to_altitude_m``, ``period_s`` or
        ``rate_deg_s``, optional keys, ``notes``). Without it the result has
        only ``start`` and ``legs`` (``by_m``, ``period_s``, every key).
    tolerance_m : float
        Largest position inconsistency accepted (:data:`GEOMETRY_TOLERANCE_M`).

    Returns
    -------
    dict
        The mission (validate it whole with ``Mission.from_dict`` for the
        envelope and the aircraft's limits).

    Raises
    ------
    MissionItemError
        The first item that is unknown, malformed or inconsistent, by seq and field.
    """
    if not items:
        raise MissionItemError(None, "count", "a mission needs at least a start and one leg")
    for i, it in enumerate(items):
        if it.seq != i:
            raise MissionItemError(i, "seq", f"got {it.seq}, expected {i} (items are 0..n-1 in "
                                   "order)")
        if it.mission_type != MAV_MISSION_TYPE_MISSION:
            raise MissionItemError(it.seq, "mission_type",
                                   f"{it.mission_type} is not a mission item")
        if it.command not in KNOWN_COMMANDS:
            raise MissionItemError(it.seq, "command", f"MAV_CMD {it.command} is not supported "
                                   "(NAV_WAYPOINT 16, NAV_LOITER_TURNS 18, "
                                   "NAV_CONTINUE_AND_CHANGE_ALT 30, DO_CHANGE_SPEED 178)")
        frames = _DO_FRAMES if it.command == MAV_CMD_DO_CHANGE_SPEED else _NAV_FRAMES
        if it.frame not in frames:
            raise MissionItemError(it.seq, "frame", f"MAV_FRAME {it.frame} not supported for "
                                   f"MAV_CMD {it.command} (expected one of {frames})")
        if it.autocontinue != 1:
            raise MissionItemError(it.seq, "autocontinue", "must be 1 (legs always continue)")
    first = items[0]
    if first.command != MAV_CMD_NAV_WAYPOINT:
        raise MissionItemError(0, "command", "item 0 must be the start NAV_WAYPOINT (16)")
    base = base or {}
    base_start = base.get("start") if isinstance(base.get("start"), dict) else {}
    base_legs = base.get("legs") if isinstance(base.get("legs"), list) else []
    n0, e0 = _position(first, home)
    n, e = _res("north_m", n0), _res("east_m", e0)
    n_start, e_start = n, e
    h = _altitude(first, home)
    hdg_raw = float(first.param4)
    V: float | None = None
    rates: dict[int, float] = {}
    legs: list[dict] = []
    psi: float | None = None  # track (rad); NaN heading: from the first straight leg
    hdg_deg: float | None = None
    if not math.isnan(hdg_raw):
        hdg_deg = _f32(hdg_raw)  # beyond float32's range: infinite on the wire
        if not math.isfinite(hdg_deg):
            raise MissionItemError(0, "param4", f"start heading must be finite or NaN in "
                                   f"float32, got {hdg_raw}")
        psi = hdg_deg * _DEG
    for it in items[1:]:
        k = len(legs)
        bl = base_legs[k] if k < len(base_legs) and isinstance(base_legs[k], dict) else {}
        if it.command == MAV_CMD_DO_CHANGE_SPEED:
            stype = _need(it, "param1")
            speed = _need(it, "param2")
            if speed == -1.0:
                continue  # "no change"
            if speed <= 0.0:
                raise MissionItemError(it.seq, "param2", f"speed must be > 0, got {speed}")
            if stype == SPEED_TYPE_AIRSPEED:
                if legs:
                    raise MissionItemError(it.seq, "param2", "an airspeed change after the first "
                                           "leg is not supported (the mission flies one airspeed)")
                V = _f32_positive(it.seq, "param2", speed)
            elif stype in (SPEED_TYPE_CLIMB_SPEED, SPEED_TYPE_DESCENT_SPEED):
                rates[int(stype)] = _f32_positive(it.seq, "param2", speed)
            else:
                raise MissionItemError(it.seq, "param1", f"speed type {stype} not supported "
                                       "(0 airspeed, 2 climb, 3 descent)")
            continue
        if V is None:
            bv = base_start.get("airspeed_m_s")
            if not isinstance(bv, (int, float)) or not bv > 0:
                raise MissionItemError(it.seq, "command", "no airspeed: put a DO_CHANGE_SPEED "
                                       "(airspeed) before the first leg")
            V = float(bv)
        if it.command == MAV_CMD_NAV_WAYPOINT:
            if _altitude(it, home) != h:
                raise MissionItemError(it.seq, "z", f"a hold waypoint is level: altitude "
                                       f"{_altitude(it, home)} m, the leg is at {h} m "
                                       "(use NAV_CONTINUE_AND_CHANGE_ALT to change altitude)")
            wn, we = _position(it, home)
            dn, de = wn - n, we - e
            if psi is None:  # start heading from the first straight leg
                psi = math.atan2(de, dn)
                hdg_deg = round(psi / _DEG, 3)
                psi = hdg_deg * _DEG
            along = dn * math.cos(psi) + de * math.sin(psi)
            cross = -dn * math.sin(psi) + de * math.cos(psi)
            if abs(cross) > tolerance_m:
                raise MissionItemError(it.seq, "x/y", f"{cross:+.1f} m off the track (a hold flies "
                                       f"straight on; at most {tolerance_m} m)")
            if along <= 0.0:
                raise MissionItemError(it.seq, "x/y", "the hold waypoint is behind the aircraft")
            dur = _res("duration_s", along / V)
            d = V * dur
            n, e = n + d * math.cos(psi), e + d * math.sin(psi)
            leg = {"type": "hold", "duration_s": dur}
        elif it.command == MAV_CMD_NAV_CONTINUE_AND_CHANGE_ALT:
            if psi is None:
                raise MissionItemError(0, "param4", "give the start heading (the first leg is "
                                       "not a straight one)")
            action = _need(it, "param1")
            h_end = _altitude(it, home)
            if h_end == h:
                raise MissionItemError(it.seq, "z", f"no altitude change (the leg is at {h} m)")
            up = h_end > h
            if action not in (0.0, 1.0, 2.0) or (action == 1.0 and not up) or \
                    (action == 2.0 and up):
                raise MissionItemError(it.seq, "param1", f"{action} contradicts the altitude "
                                       f"change {h} -> {h_end} m (0 neutral, 1 climb, 2 descend)")
            kind = "climb" if up else "descent"
            stype = SPEED_TYPE_CLIMB_SPEED if up else SPEED_TYPE_DESCENT_SPEED
            if stype not in rates:
                raise MissionItemError(it.seq, "command", f"no {kind} rate: put a DO_CHANGE_SPEED "
                                       f"(speed type {stype}, m/s) before it")
            rate = rates[stype]
            if not rate < V:
                raise MissionItemError(it.seq, "rate", f"{kind} rate {rate} m/s not below the "
                                       f"airspeed {V} m/s")
            leg = {"type": kind, "rate_m_s": rate}
            if "to_altitude_m" in bl and bl.get("type") == kind:
                leg["to_altitude_m"] = h_end
            else:
                leg["by_m"] = _res("by_m", abs(h_end - h))
            d = math.sqrt(V * V - rate * rate) * abs(h_end - h) / rate
            n, e, h = n + d * math.cos(psi), e + d * math.sin(psi), h_end
        else:  # NAV_LOITER_TURNS
            if psi is None:
                raise MissionItemError(0, "param4", "give the start heading (the first leg is "
                                       "not a straight one)")
            if _altitude(it, home) != h:
                raise MissionItemError(it.seq, "z", f"a turn is level: altitude "
                                       f"{_altitude(it, home)} m, the leg is at {h} m")
            turns = _need(it, "param1")
            radius = _need(it, "param3")
            if turns <= 0.0:
                raise MissionItemError(it.seq, "param1", f"turns must be > 0, got {turns}")
            if radius == 0.0:
                raise MissionItemError(it.seq, "param3", "radius 0: the turn radius gives its "
                                       "period (R = V T / 2 pi), sign the direction")
            s = 1.0 if radius > 0 else -1.0
            R = _f32_positive(it.seq, "param3", abs(radius))
            dpsi = _res("heading_change_deg", 360.0 * _f32_positive(it.seq, "param1", turns))
            cn, ce = n - s * R * math.sin(psi), e + s * R * math.cos(psi)
            pn, pe = _position(it, home)
            off = math.hypot(pn - cn, pe - ce)
            if off > tolerance_m:
                raise MissionItemError(it.seq, "x/y", f"the turn centre is {off:.1f} m from the "
                                       f"point {R:.1f} m abeam the track (at most {tolerance_m} m)")
            leg = {"type": "turn"}
            if "rate_deg_s" in bl and bl.get("type") == "turn":
                leg["rate_deg_s"] = _res("rate_deg_s", V / R / _DEG)
                omega = leg["rate_deg_s"] * _DEG
            else:
                leg["period_s"] = _res("period_s", 2.0 * math.pi * R / V)
                period = leg["period_s"]
                omega = 2.0 * math.pi / period if period > 0.0 else 0.0
            if not (math.isfinite(omega) and omega > 0.0):
                raise MissionItemError(it.seq, "param3", f"a turn of radius {R} m at {V} m/s "
                                       "has no rate at the mission's resolution")
            direction = "right" if s > 0 else "left"
            if bl.get("type") != "turn" or "direction" in bl or direction != "right":
                leg["direction"] = direction
            if bl.get("type") != "turn" or "heading_change_deg" in bl or dpsi != 360.0:
                leg["heading_change_deg"] = dpsi
            Rm = V / omega  # the radius the recovered leg flies (the mapping's geometry)
            cn, ce = n - s * Rm * math.sin(psi), e + s * Rm * math.cos(psi)
            psi += s * dpsi * _DEG
            n, e = cn + s * Rm * math.sin(psi), ce - s * Rm * math.cos(psi)
        if bl.get("type") == leg["type"] and "notes" in bl:
            leg["notes"] = bl["notes"]
        legs.append(leg)
    if not legs:
        raise MissionItemError(None, "count", "no leg: a mission needs a NAV item after the start")
    if V is None:  # pragma: no cover - a leg without V raised above
        raise MissionItemError(0, "command", "no airspeed")
    start = {"north_m": n_start, "east_m": e_start,
             "altitude_m": _altitude(first, home), "airspeed_m_s": V, "heading_deg": hdg_deg}
    for key in ("north_m", "east_m", "heading_deg"):
        if key not in base_start and start[key] == 0.0 and base:
            del start[key]
    out = copy.deepcopy({k: v for k, v in base.items() if k not in ("start", "legs")})
    out["start"] = start
    out["legs"] = legs
    return out
