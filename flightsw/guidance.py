"""Guidance: smooth references for the thesis' mission legs (6.1.2, 6.2.2, 6.2.3).

A :class:`Mission` is a start condition and a list of legs:

``hold``
    Straight and level at the current altitude, airspeed and heading.
``climb`` / ``descent``
    At ``rate_m_s`` to ``to_altitude_m`` (or by ``by_m``); the thesis flies
    10 m/s (5000 to 1000 m) and 2.7 m/s (300 m).
``turn``
    Constant-rate coordinated level turn given by ``period_s`` (300 s in the
    thesis) or ``rate_deg_s``, through ``heading_change_deg`` (default 360).

Smoothness. The thesis' step references left a 40 m altitude error (6.2.2)
and it proposed a filtered reference. Here every leg starts and ends with zero
altitude rate and zero turn rate, and changes them along a quintic blend
``S(x) = 10x^3 - 15x^4 + 6x^5``: rate, acceleration and jerk are continuous at
every segment joint, and the blend time is the shortest that respects the
acceleration and jerk limits (``max S' = 15/8``, ``max |S''| = 10/sqrt(3)``).
The altitude is the closed-form integral of the rate, so a climb or descent
ends exactly on its target altitude.

Per tick, :meth:`Guidance.reference` writes the reference state (thesis order
``Xn Ye Ze U V W phi theta psi P Q R``) and the feed-forward vector into
arrays it owns and returns them (the same arrays every call): no allocation,
no logging. Positions on blend segments are integrated by 16-point
Gauss-Legendre quadrature from the segment start (exact to rounding for these
smooth integrands); on constant segments in closed form.

Trim-dependent quantities come from a callable ``trim(airspeed, altitude,
gamma, bank) -> alpha`` the controller side provides (default: the mission's
constant ``trim.alpha_deg``); guidance never imports the simulator. The trim
callable must be a pure function of its arguments (one that does not tell
-0.0 from 0.0): its last result is reused
while they repeat exactly (level legs and the steady part of a turn), which
saves a schedule lookup per tick without changing a bit of the reference.

Modes and engagement (the commander's ``mission`` and ``hold``). Guidance flies
a *base* path, the loaded mission or a hold, from a time origin of its own:

- :meth:`Guidance.start_mission` flies the loaded mission from time ``t``, its
  path anchored where the aircraft is (start position and track; the
  mission's altitudes stay as loaded);
- :meth:`Guidance.enter_hold` flies straight and level from ``t``: the
  altitude, airspeed and track captured at entry, reached by levelling off
  the climb or descent and rolling out of the turn of the moment within the
  mission's ``smoothing`` limits (from level, wings-level flight the hold is
  exactly at the entry altitude and heading);
- :meth:`Guidance.mission_done` says when the mission's last leg is over;
- :meth:`Guidance.engage` is the first engagement onto the path as it is.

Every switch is bumpless through a *capture*: the reference starts where the
aircraft (or, for a mode change while the controller flies, the previous
reference) is and how it moves, and blends onto the base path. The offsets
from the base, in the base's path frame (along, cross, up), decay as
``d0 (1 - S(x)) + v0 T R(x)``, ``R(x) = x (1 - x)^3 (1 + 3x)`` (``R(0) = 0``,
``R'(0) = 1``; ``R``, ``R'``, ``R''`` zero at ``x = 1``): position and velocity
are continuous at the switch and the offset, its rate and acceleration are
zero at the end, ``T`` the shortest within the capture's limits. The
velocity offset has two parts. The *air-mass* part is the motion of the air
the aircraft is carried with (at an engagement inside a gust the aircraft
moves with the gust); it does not tilt the reference's attitude, and the
reference carries it as :attr:`Guidance.gust_ref`, the air-mass velocity the
controller takes out of its gust measurement while the reference moves with
it. The *own* part is the aircraft's flight path through the air; the
reference's pitch and heading follow it (flight-path angle and track). The
attitude left over beyond that (an incidence or sideslip other than the
reference's trim) blends out as ``1 - S``. Body rates are not captured: the
reference's rates are the base's plus the rates of its attitude offsets.
Limits (the mission's ``capture:`` section, docs/turbulence.md): the
air-mass motion's vertical part within ``air_vertical_*``, all horizontal
offsets within ``horizontal_*``, the own vertical part and the position
within the ``smoothing`` vertical limits, pitch and bank offsets within the
``smoothing`` vertical and turn limits.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from src_common.config import ConfigError, Section, load_yaml, resolve_config
from src_common.state import NAV_ALPHA, NAV_BETA, NAV_VT, NAV_X

DEG = math.pi / 180.0

# feed-forward vector layout
(FF_GAMMA, FF_GAMMA_RATE, FF_TURN_RATE, FF_TURN_ACCEL, FF_ALT, FF_ALT_RATE, FF_ALT_ACCEL,
 FF_ALT_JERK, FF_AIRSPEED, FF_BANK, FF_BANK_RATE, FF_ALPHA, FF_TRACK, FF_LEG) = range(14)
N_FF = 14
FF_NAMES = ("gamma", "gamma_rate", "turn_rate", "turn_accel", "alt", "alt_rate", "alt_accel",
            "alt_jerk", "airspeed", "bank", "bank_rate", "alpha", "track", "leg")

LEG_TYPES = ("hold", "climb", "descent", "turn")

#: trim(airspeed m/s, altitude m, flight-path angle rad, bank rad) -> angle of attack rad
TrimFunction = Callable[[float, float, float, float], float]

# quintic blend: peak slope and peak curvature, for the blend-time limits
_S1_MAX = 15.0 / 8.0
_S2_MAX = 10.0 / math.sqrt(3.0)
_S3_MAX = 60.0  # |S'''|, at x = 0 and 1
# the capture's return profile R(x) = x (1-x)^3 (1+3x): peak |R''| (where
# R''' = -36 + 192 x - 180 x^2 = 0) and peak |R'''| (at x = 0)
_RX = (192.0 - math.sqrt(192.0**2 - 4.0 * 180.0 * 36.0)) / 360.0
_R2_MAX = abs(-36.0 * _RX + 96.0 * _RX**2 - 60.0 * _RX**3)  # 3.940
_R3_MAX = 36.0

_GL_X, _GL_W = np.polynomial.legendre.leggauss(16)
_GL_X = tuple(float(v) for v in _GL_X)
_GL_W = tuple(float(v) for v in _GL_W)
# (1 + x_k, w_k) per node: what the per-tick quadrature loop reads
_GL_NODES = tuple((1.0 + x, w) for x, w in zip(_GL_X, _GL_W, strict=True))

# segment table columns
_T0, _DUR, _H0, _R0, _R1, _PSI0, _W0, _W1, _X0, _Y0, _LEG = range(11)


def blend_time(peak: float, accel_max: float, jerk_max: float) -> float:
    """Shortest quintic blend from 0 to ``peak`` within the acceleration and jerk limits."""
    p = abs(peak)
    return max(_S1_MAX * p / accel_max, math.sqrt(_S2_MAX * p / jerk_max))


def capture_time(offset: float, rate: float, accel_max: float, jerk_max: float) -> float:
    """Shortest ``T`` for the capture ``offset (1 - S(x)) + rate T R(x)``, ``x = tau / T``.

    Within ``accel_max`` and ``jerk_max``, bounding each by the sum of the two
    terms' peaks (``|S''| <= 10/sqrt(3)``, ``|S'''| <= 60``, ``|R''| <= 3.94``,
    ``|R'''| <= 36``). 0 when both are zero.
    """
    d, v = abs(offset), abs(rate)
    if d == 0.0 and v == 0.0:
        return 0.0
    # acceleration: a T^2 - R2 v T - S2 d >= 0
    b = _R2_MAX * v
    ta = (b + math.sqrt(b * b + 4.0 * accel_max * _S2_MAX * d)) / (2.0 * accel_max)
    # jerk: j T^3 - R3 v T - S3 d >= 0, true beyond its one positive root; hi
    # satisfies it (each half of j T^3 covers one term)
    lo, hi = 0.0, max(math.sqrt(2.0 * _R3_MAX * v / jerk_max),
                      (2.0 * _S3_MAX * d / jerk_max) ** (1.0 / 3.0))
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if jerk_max * mid**3 - _R3_MAX * v * mid - _S3_MAX * d >= 0.0:
            hi = mid
        else:
            lo = mid
    return max(ta, hi)


def _capture_profile(d0: float, v0: float, T: float, tau: float
                     ) -> tuple[float, float, float, float]:
    """``d0 (1 - S(x)) + v0 T R(x)``, ``x = tau / T``, and its first three time derivatives."""
    if not tau < T:
        return 0.0, 0.0, 0.0, 0.0
    x = tau / T
    x2 = x * x
    x3 = x2 * x
    u = 1.0 - x
    s = x3 * (10.0 - 15.0 * x + 6.0 * x2)
    s1 = 30.0 * x2 * u * u
    s2 = 60.0 * x * u * (1.0 - 2.0 * x)
    s3 = 60.0 * (1.0 - 6.0 * x + 6.0 * x2)
    r = x * u * u * u * (1.0 + 3.0 * x)
    r1 = 1.0 - 18.0 * x2 + 32.0 * x3 - 15.0 * x2 * x2
    r2 = -36.0 * x + 96.0 * x2 - 60.0 * x3
    r3 = -36.0 + 192.0 * x - 180.0 * x2
    iT = 1.0 / T
    return (d0 * (1.0 - s) + v0 * T * r,
            -d0 * s1 * iT + v0 * r1,
            (-d0 * s2 * iT + v0 * r2) * iT,
            (-d0 * s3 * iT * iT + v0 * r3 * iT) * iT)


# --------------------------------------------------------------------------- mission


@dataclass(frozen=True)
class Leg:
    """One validated leg (SI units, signed rates: altitude rate up, turn rate right)."""

    kind: str
    duration_s: float
    alt_rate_m_s: float = 0.0
    alt_change_m: float = 0.0
    turn_rate_rad_s: float = 0.0
    heading_change_rad: float = 0.0
    blend_s: float = 0.0


@dataclass(frozen=True)
class Smoothing:
    vertical_accel_max: float  # m/s^2
    vertical_jerk_max: float  # m/s^3
    turn_accel_max: float  # rad/s^2
    turn_jerk_max: float  # rad/s^3


@dataclass(frozen=True)
class Capture:
    """Limits of the engagement capture (the mission's ``capture:`` section)."""

    air_vertical_accel_max: float  # m/s^2: the air-mass motion's vertical part
    air_vertical_jerk_max: float  # m/s^3
    horizontal_accel_max: float  # m/s^2: every horizontal offset
    horizontal_jerk_max: float  # m/s^3


@dataclass(frozen=True)
class Limits:
    """The mission's ``limits:`` (a hold entered near them stays inside)."""

    min_altitude_m: float
    max_altitude_m: float
    max_bank_rad: float


class Mission:
    """A validated mission: start condition, legs and the segment table guidance evaluates.

    Build with :func:`load_mission` (YAML) or :meth:`from_dict`; either validates
    the whole mission before anything is returned.
    """

    def __init__(self, name: str, source: str, start: dict[str, float], legs: tuple[Leg, ...],
                 smoothing: Smoothing, alpha_rad: float, gravity: float,
                 segments: np.ndarray, capture: Capture | None = None,
                 limits: Limits | None = None, data: dict | None = None):
        self.name = name
        #: the validated mission mapping it was built from (config/missions
        #: format; None for guidance's own holds): what a ground station downloads
        self.data = data
        self.source = source
        self.start = start
        self.legs = legs
        self.smoothing = smoothing
        sm = smoothing
        # without a capture section: the smoothing's vertical limits throughout
        self.capture = capture or Capture(sm.vertical_accel_max, sm.vertical_jerk_max,
                                          sm.vertical_accel_max, sm.vertical_jerk_max)
        self.limits = limits or Limits(0.0, 20000.0, 60.0 * DEG)
        self.alpha_rad = alpha_rad
        self.gravity = gravity
        self.airspeed = start["airspeed_m_s"]
        self.segments = segments  # (n_seg, 11); last row is an open-ended hold
        self.leg_start_s = tuple(float(t) for t in self._leg_starts())
        self.duration_s = float(segments[-1, _T0])

    def _leg_starts(self) -> list[float]:
        starts, seen = [], set()
        for row in self.segments[:-1]:
            k = int(row[_LEG])
            if k not in seen:
                seen.add(k)
                starts.append(row[_T0])
        return starts

    def anchored(self, north_m: float, east_m: float, track_rad: float) -> Mission:
        """This mission with its path starting at ``north_m, east_m`` on ``track_rad``.

        The legs are relative (altitude changes, heading changes), so the path
        is the same shape, moved and turned; altitudes stay as validated.
        """
        start = dict(self.start, north_m=float(north_m), east_m=float(east_m),
                     heading_deg=float(track_rad) / DEG)
        segments = _build_segments(start, self.legs, self.airspeed, psi0=float(track_rad))
        return Mission(self.name, self.source, start, self.legs, self.smoothing,
                       self.alpha_rad, self.gravity, segments, self.capture, self.limits,
                       self.data)

    def from_leg(self, k: int) -> Mission:
        """This mission flown from its leg ``k`` (0-based): the legs before it dropped.

        The start altitude is the altitude the mission has when leg ``k``
        begins; position and track are anchored where the aircraft is when it
        starts (:meth:`Guidance.start_mission`). Raises IndexError for a leg
        that does not exist. Leg ``k`` of this mission is leg 0 of the result.
        """
        if not 0 <= k < len(self.legs):
            raise IndexError(f"leg {k} of a mission with {len(self.legs)} legs")
        if k == 0:
            return self
        h = float(self.start["altitude_m"]) + sum(leg.alt_change_m for leg in self.legs[:k])
        start = dict(self.start, altitude_m=h)
        legs = self.legs[k:]
        segments = _build_segments(start, legs, self.airspeed)
        return Mission(self.name, self.source, start, legs, self.smoothing, self.alpha_rad,
                       self.gravity, segments, self.capture, self.limits, self.data)

    @classmethod
    def from_dict(cls, data: dict, path: str | Path = "<memory>") -> Mission:
        """Validate a mission mapping; raises :class:`ConfigError` naming the key."""
        root = Section(data, path)
        _no_unknown(root, ("name", "start", "trim", "smoothing", "capture", "legs", "limits",
                           "gravity_m_s2", "notes"))
        st = root.section("start")
        _no_unknown(st, ("north_m", "east_m", "altitude_m", "airspeed_m_s", "heading_deg"))
        lim = root.section("limits", required=False)
        _no_unknown(lim, ("min_altitude_m", "max_altitude_m", "max_bank_deg"))
        h_min = lim.float("min_altitude_m", 0.0)
        h_max = lim.float("max_altitude_m", 20000.0)
        bank_max = lim.float("max_bank_deg", 60.0, positive=True, max=89.0) * DEG
        start = {
            "north_m": st.float("north_m", 0.0),
            "east_m": st.float("east_m", 0.0),
            "altitude_m": st.float("altitude_m", min=h_min, max=h_max),
            "airspeed_m_s": st.float("airspeed_m_s", positive=True),
            "heading_deg": st.float("heading_deg", 0.0),
        }
        V = start["airspeed_m_s"]
        tr = root.section("trim", required=False)
        _no_unknown(tr, ("alpha_deg",))
        alpha = tr.float("alpha_deg", 0.0, min=-20.0, max=20.0) * DEG
        g = root.float("gravity_m_s2", 9.80665, positive=True)
        sm = root.section("smoothing")
        _no_unknown(sm, ("vertical_accel_max_m_s2", "vertical_jerk_max_m_s3",
                         "turn_accel_max_deg_s2", "turn_jerk_max_deg_s3"))
        smoothing = Smoothing(
            vertical_accel_max=sm.float("vertical_accel_max_m_s2", positive=True),
            vertical_jerk_max=sm.float("vertical_jerk_max_m_s3", positive=True),
            turn_accel_max=sm.float("turn_accel_max_deg_s2", positive=True) * DEG,
            turn_jerk_max=sm.float("turn_jerk_max_deg_s3", positive=True) * DEG,
        )
        cap = root.section("capture", required=False)
        _no_unknown(cap, ("air_vertical_accel_max_m_s2", "air_vertical_jerk_max_m_s3",
                          "horizontal_accel_max_m_s2", "horizontal_jerk_max_m_s3"))
        a_v, j_v = smoothing.vertical_accel_max, smoothing.vertical_jerk_max
        capture = Capture(
            air_vertical_accel_max=cap.float("air_vertical_accel_max_m_s2", a_v, positive=True),
            air_vertical_jerk_max=cap.float("air_vertical_jerk_max_m_s3", j_v, positive=True),
            horizontal_accel_max=cap.float("horizontal_accel_max_m_s2", a_v, positive=True),
            horizontal_jerk_max=cap.float("horizontal_jerk_max_m_s3", j_v, positive=True),
        )
        raw = root.data.get("legs")
        if not isinstance(raw, list) or not raw:
            raise ConfigError(path, "legs", "expected a non-empty list of legs")
        legs: list[Leg] = []
        h = start["altitude_m"]
        for i, item in enumerate(raw):
            key = f"legs[{i}]"
            if not isinstance(item, dict):
                raise ConfigError(path, key, f"expected a mapping, got {item!r}")
            leg = _parse_leg(Section(item, path, key), h, V, g, smoothing, h_min, h_max, bank_max)
            h += leg.alt_change_m
            legs.append(leg)
        segments = _build_segments(start, tuple(legs), V)
        return cls(name=root.str("name", Path(str(path)).stem), source=str(path), start=start,
                   legs=tuple(legs), smoothing=smoothing, alpha_rad=alpha, gravity=g,
                   segments=segments, capture=capture,
                   limits=Limits(h_min, h_max, bank_max), data=copy.deepcopy(dict(data)))


def load_mission(name_or_path: str | Path = "default") -> Mission:
    """Load and validate ``config/missions/<name>.yaml`` (or a path)."""
    path = resolve_config(name_or_path, "missions")
    return Mission.from_dict(load_yaml(path), path)


def _no_unknown(sec: Section, allowed: tuple[str, ...]) -> None:
    for k in sec.data:
        if k not in allowed:
            raise ConfigError(sec.path, sec._key(str(k)), f"unknown key; expected one of {allowed}")


def _parse_leg(s: Section, h: float, V: float, g: float, sm: Smoothing,
               h_min: float, h_max: float, bank_max: float) -> Leg:
    kind = s.str("type", choices=LEG_TYPES)
    if kind == "hold":
        _no_unknown(s, ("type", "duration_s", "notes"))
        return Leg("hold", s.float("duration_s", positive=True))
    if kind in ("climb", "descent"):
        _no_unknown(s, ("type", "rate_m_s", "to_altitude_m", "by_m", "notes"))
        rate = s.float("rate_m_s", positive=True, max=0.5 * V)  # |gamma| <= 30 deg
        if s.has("to_altitude_m") == s.has("by_m"):
            raise ConfigError(s.path, s._key("to_altitude_m"),
                              "give exactly one of 'to_altitude_m' and 'by_m'")
        if s.has("by_m"):
            change = s.float("by_m", positive=True)
            change_key = "by_m"
        else:
            target = s.float("to_altitude_m")
            change = abs(target - h)
            change_key = "to_altitude_m"
            if (target <= h) if kind == "climb" else (target >= h):
                raise ConfigError(s.path, s._key(change_key),
                                  f"a {kind} from {h:.1f} m cannot end at {target:.1f} m")
        sign = 1.0 if kind == "climb" else -1.0
        h_end = h + sign * change
        if not h_min <= h_end <= h_max:
            raise ConfigError(s.path, s._key(change_key),
                              f"ends at {h_end:.1f} m, outside {h_min:.0f}..{h_max:.0f} m")
        tb = blend_time(rate, sm.vertical_accel_max, sm.vertical_jerk_max)
        if change < rate * tb:
            raise ConfigError(s.path, s._key(change_key),
                              f"{change:.1f} m is too short to reach {rate} m/s and stop within "
                              f"the smoothing limits (needs >= {rate * tb:.1f} m)")
        return Leg(kind, change / rate + tb, alt_rate_m_s=sign * rate,
                   alt_change_m=sign * change, blend_s=tb)
    # turn
    _no_unknown(s, ("type", "period_s", "rate_deg_s", "direction", "heading_change_deg", "notes"))
    if s.has("period_s") == s.has("rate_deg_s"):
        raise ConfigError(s.path, s._key("period_s"), "give exactly one of 'period_s' and "
                          "'rate_deg_s'")
    if s.has("period_s"):
        omega = 2.0 * math.pi / s.float("period_s", positive=True)
    else:
        omega = s.float("rate_deg_s", positive=True) * DEG
    direction = s.str("direction", "right", choices=("right", "left"))
    dpsi = s.float("heading_change_deg", 360.0, positive=True) * DEG
    bank = math.atan(V * omega / g)
    if bank > bank_max:
        key = "period_s" if s.has("period_s") else "rate_deg_s"
        raise ConfigError(s.path, s._key(key), f"needs {bank / DEG:.1f} deg of bank, above the "
                          f"mission's max_bank_deg {bank_max / DEG:.1f}")
    tb = blend_time(omega, sm.turn_accel_max, sm.turn_jerk_max)
    if dpsi < omega * tb:
        raise ConfigError(s.path, s._key("heading_change_deg"),
                          f"too small to reach the turn rate and stop within the smoothing "
                          f"limits (needs >= {omega * tb / DEG:.1f} deg)")
    sign = 1.0 if direction == "right" else -1.0
    return Leg("turn", dpsi / omega + tb, turn_rate_rad_s=sign * omega,
               heading_change_rad=sign * dpsi, blend_s=tb)


def _build_segments(start: dict[str, float], legs: tuple[Leg, ...], V: float,
                    psi0: float | None = None) -> np.ndarray:
    """Segment table: ramps and constant parts of every leg, then an open-ended hold.

    ``psi0``: the start track in rad (default: the start's ``heading_deg``).
    """
    rows: list[list[float]] = []
    t, h = 0.0, start["altitude_m"]
    psi = start["heading_deg"] * DEG if psi0 is None else psi0
    x, y = start["north_m"], start["east_m"]

    def add(k: int, dur: float, r0: float, r1: float, w0: float, w1: float) -> None:
        nonlocal t, h, psi, x, y
        row = [t, dur, h, r0, r1, psi, w0, w1, x, y, float(k)]
        rows.append(row)
        end = np.zeros(4)
        _eval_segment(np.array(row), dur, V, end)
        t += dur
        h, psi, x, y = end[0], end[1], end[2], end[3]

    for k, leg in enumerate(legs):
        if leg.kind == "hold":
            add(k, leg.duration_s, 0.0, 0.0, 0.0, 0.0)
        elif leg.kind in ("climb", "descent"):
            r, tb = leg.alt_rate_m_s, leg.blend_s
            add(k, tb, 0.0, r, 0.0, 0.0)
            if leg.duration_s - 2 * tb > 0.0:
                add(k, leg.duration_s - 2 * tb, r, r, 0.0, 0.0)
            add(k, tb, r, 0.0, 0.0, 0.0)
        else:
            w, tb = leg.turn_rate_rad_s, leg.blend_s
            add(k, tb, 0.0, 0.0, 0.0, w)
            if leg.duration_s - 2 * tb > 0.0:
                add(k, leg.duration_s - 2 * tb, 0.0, 0.0, w, w)
            add(k, tb, 0.0, 0.0, w, 0.0)
    rows.append([t, math.inf, h, 0.0, 0.0, psi, 0.0, 0.0, x, y, float(len(legs) - 1)])
    return np.array(rows)


def _blend(x: float) -> tuple[float, float, float, float]:
    """Quintic blend ``S``, ``S'``, ``S''`` and ``int_0^x S`` at ``x`` in [0, 1]."""
    x2 = x * x
    x3 = x2 * x
    s = x3 * (10.0 - 15.0 * x + 6.0 * x2)
    s1 = 30.0 * x2 * (1.0 - x) * (1.0 - x)
    s2 = 60.0 * x * (1.0 - x) * (1.0 - 2.0 * x)
    si = x3 * x * (2.5 - 3.0 * x + x2)
    return s, s1, s2, si


def _eval_segment(seg: np.ndarray, tau: float, V: float, out: np.ndarray) -> None:
    """Altitude, track angle and horizontal position at ``tau`` into a segment.

    ``out[:4] = h, psi, north, east``. Blend segments integrate the horizontal
    velocity by Gauss-Legendre quadrature over [0, tau].
    """
    out[0], out[1], out[2], out[3] = _segment_at(seg, tau, V)


def _segment_at(seg, tau: float, V: float) -> tuple[float, float, float, float]:
    """:func:`_eval_segment`'s ``(h, psi, north, east)`` as numbers (no array per tick)."""
    dur, h0, r0, r1 = seg[_DUR], seg[_H0], seg[_R0], seg[_R1]
    psi0, w0, w1 = seg[_PSI0], seg[_W0], seg[_W1]
    if r0 == r1 and w0 == w1:  # constant rates: closed form
        h = h0 + r0 * tau
        psi = psi0 + w0 * tau
        vh = math.sqrt(V * V - r0 * r0)
        if w0 != 0.0:
            dx = vh / w0 * (math.sin(psi) - math.sin(psi0))
            dy = -vh / w0 * (math.cos(psi) - math.cos(psi0))
        else:
            dx = vh * tau * math.cos(psi0)
            dy = vh * tau * math.sin(psi0)
    else:
        # _blend inlined (S and its integral only), same operations in the
        # same order: bit-identical to calling it, without 17 calls per tick
        x = tau / dur
        x2 = x * x
        x3 = x2 * x
        si = x3 * x * (2.5 - 3.0 * x + x2)
        h = h0 + r0 * tau + (r1 - r0) * dur * si
        psi = psi0 + w0 * tau + (w1 - w0) * dur * si
        dx = dy = 0.0
        half = 0.5 * tau
        dr = r1 - r0
        cw = (w1 - w0) * dur
        vv = V * V
        cos, sin, sqrt = math.cos, math.sin, math.sqrt
        for xp1, wk in _GL_NODES:
            tk = half * xp1
            x = tk / dur
            x2 = x * x
            x3 = x2 * x
            rk = r0 + dr * (x3 * (10.0 - 15.0 * x + 6.0 * x2))
            pk = psi0 + w0 * tk + cw * (x3 * x * (2.5 - 3.0 * x + x2))
            vh = sqrt(vv - rk * rk)
            dx += wk * vh * cos(pk)
            dy += wk * vh * sin(pk)
        dx *= half
        dy *= half
    return h, psi, seg[_X0] + dx, seg[_Y0] + dy


# --------------------------------------------------------------------------- guidance


class Guidance:
    """Reference generator over a :class:`Mission`, with a hold mode and bumpless switches.

    Parameters
    ----------
    mission : Mission or str or Path
        A mission, or a name/path for :func:`load_mission`.
    trim : callable, optional
        ``trim(airspeed, altitude, gamma, bank) -> alpha`` (SI, rad). Default:
        the mission's constant ``trim.alpha_deg``.

    Time is the caller's guidance clock throughout (:meth:`reference`,
    :meth:`start_mission`, :meth:`enter_hold`, :meth:`mission_done`); the
    mission flies from the time origin :meth:`start_mission` sets (0 until
    then, as the first tick of a flight).
    """

    def __init__(self, mission: Mission | str | Path = "default",
                 trim: TrimFunction | None = None):
        self.mission = mission if isinstance(mission, Mission) else load_mission(mission)
        self.trim = trim
        self.x_ref = np.zeros(12)
        self.ff = np.zeros(N_FF)
        #: air-mass velocity (body axes of the reference attitude, m/s) the
        #: reference moves with during a capture; zero otherwise
        self.gust_ref = np.zeros(3)
        self.mode = "mission"  # or "hold"
        self.active = self.mission  # the path flown: the (anchored) mission or a hold
        self._t0 = 0.0
        self._k = 0
        self._pos = np.zeros(4)
        self._rows: tuple = ()
        self._rows_of: Mission | None = None
        self._trim_key: tuple | None = None  # (trim, V, h, gamma, bank) of the last call
        self._trim_alpha = 0.0
        self._cap_on = False
        self._cap: tuple = ()
        self._xs = np.zeros(12)  # the state a switch captures
        self._gs = np.zeros(3)  # ... and its air-mass velocity, body axes
        self._vt = 0.0  # ... and its true airspeed
        self.reference(0.0)

    def load(self, name_or_path: str | Path) -> Mission:
        """Replace the mission by a validated one; on error the current one stays.

        Raises
        ------
        ConfigError
            From :func:`load_mission`, naming file and key.
        """
        new = load_mission(name_or_path)  # raises before anything changes
        self.set_mission(new)
        return new

    def set_mission(self, mission: Mission) -> None:
        """Switch to an already validated mission (time restarts at its t = 0, no capture)."""
        self.mission = mission
        self._fly(mission, 0.0, "mission")

    def _fly(self, base: Mission, t0: float, mode: str) -> None:
        self.active = base
        self._t0 = t0
        self.mode = mode
        self._k = 0
        self._cap_on = False
        self.gust_ref[:] = 0.0

    # ------------------------------------------------------------------ modes
    def start_mission(self, t: float, nav: np.ndarray | None = None) -> None:
        """Fly the loaded mission from time ``t``, anchored where the aircraft is.

        With ``nav`` (the nav vector, ``src_common.state`` layout: an engagement
        from standby) the path starts at the aircraft's position on its
        air-relative track and the reference is captured from the aircraft's
        state; without it (a mode change while the controller flies) at the
        current reference's position and track, captured from the current
        reference, so the controller's error carries on unchanged. The
        mission's altitudes stay as loaded: an aircraft off the start altitude
        is brought onto it by the capture.
        """
        gust = self._switch_state(t, nav)
        xs = self._xs
        if gust:
            track = self._air_track(xs, self._gs)
        else:
            track = float(self.ff[FF_TRACK])
        m, st = self.mission, self.mission.start
        if not (abs(xs[0] - st["north_m"]) < 1e-9 and abs(xs[1] - st["east_m"]) < 1e-9
                and abs(_wrap(track - st["heading_deg"] * DEG)) < 1e-12):
            m = m.anchored(xs[0], xs[1], track)
        # (at its start already, to rounding: the mission as loaded, bit for bit)
        self._fly(m, float(t), "mission")
        self._capture(float(t), xs, self._gs)

    def enter_hold(self, t: float, nav: np.ndarray | None = None, *,
                   altitude_m: float | None = None, airspeed_m_s: float | None = None,
                   climb_rate_m_s: float | None = None) -> None:
        """Straight and level from time ``t`` at the altitude, airspeed and track of entry.

        The entry's climb or descent is levelled off and its turn rolled out
        within the mission's ``smoothing`` limits (one quintic blend; the hold
        is then ``rate * T / 2`` above the entry altitude and ``turn rate * T /
        2`` round from the entry track), so from level, wings-level flight it
        is exactly the entry's altitude and heading. ``nav`` as in
        :meth:`start_mission`: with it (engagement from standby) the entry
        state is the aircraft's (position, altitude, true airspeed, flight path
        through the air, coordinated turn rate of its bank), captured with the
        air-mass motion it has; without it, the current reference's.

        A ground station's targets (``DO_CHANGE_ALTITUDE``, ``DO_CHANGE_SPEED``):
        with ``altitude_m`` the hold, once levelled off, climbs or descends to
        that altitude at ``climb_rate_m_s`` (slower for a change too short to
        reach that rate within the smoothing limits) and holds it; with
        ``airspeed_m_s`` it flies that airspeed, reached through the capture:
        the reference starts at the entry's velocity and blends onto the new
        airspeed within the capture's horizontal limits. The caller validates
        the targets against the envelope.
        """
        t = float(t)
        gust = self._switch_state(t, nav)
        xs, m = self._xs, self.active
        g = m.gravity
        if gust:
            cphi, sphi, cth, sth, cpsi, spsi = _trig(xs)
            an, ae, ad = _body_to_ned(cphi, sphi, cth, sth, cpsi, spsi, xs[3] - self._gs[0],
                                      xs[4] - self._gs[1], xs[5] - self._gs[2])
            V = self._vt
            rate = -ad
            track = math.atan2(ae, an)
            cg = math.sqrt(max(0.0, 1.0 - (rate / V) ** 2))
            turn = g * math.tan(xs[6]) / (V * cg)
            h0 = -xs[2]
        else:
            f = self.ff
            V = float(f[FF_AIRSPEED])
            rate = V * math.sin(f[FF_GAMMA])
            track = float(f[FF_TRACK])
            turn = float(f[FF_TURN_RATE])
            h0 = float(f[FF_ALT])
        north, east = float(xs[0]), float(xs[1])
        if airspeed_m_s is not None and float(airspeed_m_s) != V:
            # the hold's path starts behind the entry point by the distance the
            # reference loses (or gains) while its speed blends over, so the
            # capture does not catch up that distance (overshooting the speed)
            dv = float(airspeed_m_s) - V
            cp = m.capture
            T = capture_time(0.0, dv, cp.horizontal_accel_max, cp.horizontal_jerk_max)
            for _ in range(20):
                T = capture_time(0.5 * dv * T, dv, cp.horizontal_accel_max,
                                 cp.horizontal_jerk_max)
            north -= 0.5 * dv * T * math.cos(track)
            east -= 0.5 * dv * T * math.sin(track)
            V = float(airspeed_m_s)
        climb = None
        if altitude_m is not None:
            if climb_rate_m_s is None or not climb_rate_m_s > 0.0:
                raise ValueError("an altitude target needs a positive climb_rate_m_s")
            climb = (float(altitude_m), float(climb_rate_m_s))
        self._fly(_hold_mission(m, north, east, h0, V, track, rate, turn, climb), t, "hold")
        self._capture(t, xs, self._gs)

    def engage(self, t: float, nav: np.ndarray) -> bool:
        """First engagement: capture the aircraft's state onto the path as it is.

        The path and its time origin are not changed (the flight's start on
        the mission); only the capture applies. False (nothing changed) if
        ``nav`` is not a usable state.
        """
        if not self._state_from_nav(nav):
            return False
        self._capture(float(t), self._xs, self._gs)
        return True

    def mission_done(self, t: float) -> bool:
        """True when flying the mission and its last leg is over at time ``t``."""
        return self.mode == "mission" and t - self._t0 >= self.active.duration_s

    def _switch_state(self, t: float, nav: np.ndarray | None) -> bool:
        """Fill the state a switch captures: the aircraft's (True) or the reference's at t."""
        if nav is not None and self._state_from_nav(nav):
            return True
        x, _ = self.reference(t)  # the current reference, capture included
        self._xs[:] = x
        self._gs[:] = self.gust_ref
        return False

    def _state_from_nav(self, nav: np.ndarray) -> bool:
        x = nav[NAV_X]
        a, b, vt = float(nav[NAV_ALPHA]), float(nav[NAV_BETA]), float(nav[NAV_VT])
        if not (np.all(np.isfinite(x)) and math.isfinite(a) and math.isfinite(b)
                and math.isfinite(vt) and vt > 0.0):
            return False
        self._xs[:] = x
        self._vt = vt
        # air-mass velocity in body axes: inertial minus air-relative (the
        # controller measures the gust the same way)
        cb = math.cos(b)
        self._gs[0] = x[3] - vt * cb * math.cos(a)
        self._gs[1] = x[4] - vt * math.sin(b)
        self._gs[2] = x[5] - vt * cb * math.sin(a)
        return True

    @staticmethod
    def _air_track(xs: np.ndarray, gs: np.ndarray) -> float:
        cphi, sphi, cth, sth, cpsi, spsi = _trig(xs)
        an, ae, _ = _body_to_ned(cphi, sphi, cth, sth, cpsi, spsi, xs[3] - gs[0],
                                 xs[4] - gs[1], xs[5] - gs[2])
        return math.atan2(ae, an)

    # ------------------------------------------------------------------ capture
    def _capture(self, t: float, xs: np.ndarray, gs: np.ndarray) -> None:
        """Offsets of the state ``xs`` (air-mass velocity ``gs``) from the base at ``t``."""
        self._cap_on = False
        self.gust_ref[:] = 0.0
        x_b, f_b = self.reference(t)  # the base alone
        m = self.active
        sm, cp = m.smoothing, m.capture
        V = m.airspeed
        chi, gam, w = f_b[FF_TRACK], f_b[FF_GAMMA], f_b[FF_TURN_RATE]
        cc, sc = math.cos(chi), math.sin(chi)
        cg, sg = math.cos(gam), math.sin(gam)
        # position offset, path frame
        dn, de = xs[0] - x_b[0], xs[1] - x_b[1]
        pa, pc, pu = cc * dn + sc * de, -sc * dn + cc * de, -(xs[2] - x_b[2])
        # velocity: inertial = base + own (flight path through the air) + air mass
        cphi, sphi, cth, sth, cpsi, spsi = _trig(xs)
        vn, ve, vd = _body_to_ned(cphi, sphi, cth, sth, cpsi, spsi, xs[3], xs[4], xs[5])
        gn, ge, gd = _body_to_ned(cphi, sphi, cth, sth, cpsi, spsi, gs[0], gs[1], gs[2])
        on, oe, od = vn - gn - V * cg * cc, ve - ge - V * cg * sc, vd - gd + V * sg
        # in the path frame that turns with the base at w: d/dt (R d) = R (d' + w J d)
        oa, oc, ou = cc * on + sc * oe + w * pc, -sc * on + cc * oe - w * pa, -od
        ga, gc, gu = cc * gn + sc * ge, -sc * gn + cc * ge, -gd
        # attitude beyond the own flight path's
        Vh = V * cg
        dphi = xs[6] - x_b[6]
        dth = xs[7] - x_b[7] - ou / V
        dpsi = _wrap(xs[8] - x_b[8]) - oc / Vh
        ha, hj = cp.horizontal_accel_max, cp.horizontal_jerk_max
        va, vj = sm.vertical_accel_max, sm.vertical_jerk_max
        Ta_o = capture_time(pa, oa, ha, hj)
        Ta_g = capture_time(0.0, ga, ha, hj)
        Tc_o = capture_time(pc, oc, ha, hj)
        Tc_g = capture_time(0.0, gc, ha, hj)
        Tu_o = capture_time(pu, ou, va, vj)
        Tu_g = capture_time(0.0, gu, cp.air_vertical_accel_max, cp.air_vertical_jerk_max)
        # pitch and heading offsets as flight-path and track changes, bank as
        # the turn rate it would make
        T_th = blend_time(V * dth, va, vj)
        T_psi = blend_time(Vh * dpsi, ha, hj)
        T_phi = blend_time(m.gravity * (math.tan(xs[6]) - math.tan(x_b[6])) / Vh,
                           sm.turn_accel_max, sm.turn_jerk_max)
        end = max(Ta_o, Ta_g, Tc_o, Tc_g, Tu_o, Tu_g, T_th, T_psi, T_phi)
        if not end > 0.0:  # the state is the base's: nothing to capture
            return
        self._cap = (t, end, pa, oa, Ta_o, ga, Ta_g, pc, oc, Tc_o, gc, Tc_g, pu, ou, Tu_o,
                     gu, Tu_g, dphi, T_phi, dth, T_th, dpsi, T_psi)
        self._cap_on = True
        self.reference(t)

    def _apply_capture(self, t: float, x: np.ndarray, f: np.ndarray) -> None:
        """Add the capture's offsets at ``t`` to the base reference in ``x``, ``f``.

        Parts that have ended are skipped, and the arrays are read as Python
        floats (numpy scalars are several times slower to compute with).
        """
        (t0, end, pa, oa, Ta_o, ga, Ta_g, pc, oc, Tc_o, gc, Tc_g, pu, ou, Tu_o, gu, Tu_g,
         dphi, T_phi, dth, T_th, dpsi, T_psi) = self._cap
        tau = t - t0
        if tau < 0.0:
            tau = 0.0
        if tau >= end:
            self._cap_on = False
            self.gust_ref[:] = 0.0
            return
        prof = _capture_profile
        a = a1 = ag = ag1 = c = c1 = c2 = cg_ = cg1 = 0.0
        u = u1 = u2 = u3 = ug = ug1 = ug2 = ug3 = 0.0
        ph = ph1 = th = th1 = ps = ps1 = 0.0
        if tau < Ta_o:
            a, a1, _, _ = prof(pa, oa, Ta_o, tau)
        if tau < Ta_g:
            ag, ag1, _, _ = prof(0.0, ga, Ta_g, tau)
        if tau < Tc_o:
            c, c1, c2, _ = prof(pc, oc, Tc_o, tau)
        if tau < Tc_g:
            cg_, cg1, _, _ = prof(0.0, gc, Tc_g, tau)
        if tau < Tu_o:
            u, u1, u2, u3 = prof(pu, ou, Tu_o, tau)
        if tau < Tu_g:
            ug, ug1, ug2, ug3 = prof(0.0, gu, Tu_g, tau)
        if tau < T_phi:
            ph, ph1, _, _ = prof(dphi, 0.0, T_phi, tau)
        if tau < T_th:
            th, th1, _, _ = prof(dth, 0.0, T_th, tau)
        if tau < T_psi:
            ps, ps1, _, _ = prof(dpsi, 0.0, T_psi, tau)
        V = self.active.airspeed
        item = f.item
        chi, gam, w = item(FF_TRACK), item(FF_GAMMA), item(FF_TURN_RATE)
        cc, sc = math.cos(chi), math.sin(chi)
        cgam, sgam = math.cos(gam), math.sin(gam)
        Vh = V * cgam
        A, C = a + ag, c + cg_
        xi = x.item
        x[0] = xi(0) + cc * A - sc * C
        x[1] = xi(1) + sc * A + cc * C
        x[2] = xi(2) - (u + ug)
        # the own flight path tilts and turns the reference; the air mass does not
        G, G1 = u1 / V, u2 / V
        X, X1 = c1 / Vh, c2 / Vh
        phi = xi(6) + ph
        theta = xi(7) + th + G
        psi = xi(8) + ps + X
        x[6] = phi
        x[7] = theta
        x[8] = psi
        # body velocity of the reference: base plus offsets, in its attitude
        A1, C1 = a1 + ag1, c1 + cg1
        vn = Vh * cc + cc * A1 - sc * C1 - w * (sc * A + cc * C)
        ve = Vh * sc + sc * A1 + cc * C1 + w * (cc * A - sc * C)
        vd = -V * sgam - u1 - ug1
        cphi, sphi, cth, sth = math.cos(phi), math.sin(phi), math.cos(theta), math.sin(theta)
        cpsi, spsi = math.cos(psi), math.sin(psi)
        x[3], x[4], x[5] = _ned_to_body(cphi, sphi, cth, sth, cpsi, spsi, vn, ve, vd)
        g = self.gust_ref
        if tau < Ta_g or tau < Tc_g or tau < Tu_g:
            gn = cc * ag1 - sc * cg1 - w * (sc * ag + cc * cg_)
            ge = sc * ag1 + cc * cg1 + w * (cc * ag - sc * cg_)
            g[0], g[1], g[2] = _ned_to_body(cphi, sphi, cth, sth, cpsi, spsi, gn, ge, -ug1)
        else:
            g[0] = g[1] = g[2] = 0.0
        # body rates of the attitude offsets (Euler-rate kinematics)
        thd, psd = th1 + G1, ps1 + X1
        x[9] = xi(9) + ph1 - psd * sth
        x[10] = xi(10) + thd * cphi + psd * cth * sphi
        x[11] = xi(11) - thd * sphi + psd * cth * cphi
        f[FF_ALT] = item(FF_ALT) + u + ug
        f[FF_ALT_RATE] = item(FF_ALT_RATE) + u1 + ug1
        f[FF_ALT_ACCEL] = item(FF_ALT_ACCEL) + u2 + ug2
        f[FF_ALT_JERK] = item(FF_ALT_JERK) + u3 + ug3
        f[FF_GAMMA] = gam + G
        f[FF_GAMMA_RATE] = item(FF_GAMMA_RATE) + G1
        f[FF_TRACK] = chi + X
        f[FF_TURN_RATE] = w + X1
        f[FF_BANK] = phi
        f[FF_BANK_RATE] = item(FF_BANK_RATE) + ph1

    # ------------------------------------------------------------------ reference
    def reference(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Reference state (12, thesis order) and feed-forward (``N_FF``) at time ``t``.

        Returns the guidance's own arrays, overwritten on the next call. A
        non-finite ``t`` leaves them unchanged; a time before the path's origin
        gives its start.
        """
        if not math.isfinite(t):
            return self.x_ref, self.ff
        tm = t - self._t0
        if tm < 0.0:
            tm = 0.0
        m = self.active
        if self._rows_of is not m:
            # the segment table as rows of Python floats (cheaper to index
            # and compute with than numpy scalars; the same values)
            self._rows = tuple(tuple(float(v) for v in row) for row in m.segments)
            self._rows_of = m
        segs = self._rows
        k = self._k
        while k > 0 and tm < segs[k][_T0]:
            k -= 1
        last = len(segs) - 1
        while k < last and tm >= segs[k + 1][_T0]:
            k += 1
        self._k = k
        seg = segs[k]
        tau = tm - seg[_T0]
        V = m.airspeed
        g = m.gravity
        dur, r0, r1, w0, w1 = seg[_DUR], seg[_R0], seg[_R1], seg[_W0], seg[_W1]
        if r0 == r1 and w0 == w1:
            hdot, hdd, hddd, w, wdot = r0, 0.0, 0.0, w0, 0.0
        else:
            s, s1, s2, _ = _blend(tau / dur)
            dr, dw = r1 - r0, w1 - w0
            hdot = r0 + dr * s
            hdd = dr * s1 / dur
            hddd = dr * s2 / (dur * dur)
            w = w0 + dw * s
            wdot = dw * s1 / dur
        h, chi, pos_n, pos_e = _segment_at(seg, tau, V)

        gamma = math.asin(hdot / V)
        cg = math.cos(gamma)
        gamma_dot = hdd / (V * cg)
        kb = V * cg / g
        bank = math.atan(kb * w)  # coordinated turn: tan(phi) = V omega cos(gamma) / g
        bank_dot = kb * wdot / (1.0 + (kb * w) ** 2)
        trim = self.trim
        if trim is None:
            alpha = m.alpha_rad
        else:
            key = (trim, V, h, gamma, bank)
            if key == self._trim_key:
                alpha = self._trim_alpha
            else:
                alpha = float(trim(V, h, gamma, bank))
                self._trim_key = key
                self._trim_alpha = alpha

        # attitude from the flight path with zero sideslip (exact kinematics):
        # sin(gamma) = cos(a) sin(theta) - sin(a) cos(phi) cos(theta)
        ca, sa = math.cos(alpha), math.sin(alpha)
        cphi, sphi = math.cos(bank), math.sin(bank)
        bc = sa * cphi
        theta = math.asin(math.sin(gamma) / math.hypot(ca, bc)) + math.atan2(bc, ca)
        cth, sth = math.cos(theta), math.sin(theta)
        # the velocity's azimuth relative to the nose (psi = 0): track = psi + delta
        delta = math.atan2(-sphi * sa, cth * ca + cphi * sth * sa)
        psi = chi - delta

        # body rates from the Euler-rate kinematics; theta_dot ~ gamma_dot and
        # psi_dot ~ track rate (alpha and delta change slowly)
        p = bank_dot - w * sth
        q = gamma_dot * cphi + w * cth * sphi
        r = -gamma_dot * sphi + w * cth * cphi

        x = self.x_ref
        x[0] = pos_n
        x[1] = pos_e
        x[2] = -h
        x[3] = V * ca
        x[4] = 0.0
        x[5] = V * sa
        x[6] = bank
        x[7] = theta
        x[8] = psi
        x[9] = p
        x[10] = q
        x[11] = r

        f = self.ff
        f[FF_GAMMA] = gamma
        f[FF_GAMMA_RATE] = gamma_dot
        f[FF_TURN_RATE] = w
        f[FF_TURN_ACCEL] = wdot
        f[FF_ALT] = h
        f[FF_ALT_RATE] = hdot
        f[FF_ALT_ACCEL] = hdd
        f[FF_ALT_JERK] = hddd
        f[FF_AIRSPEED] = V
        f[FF_BANK] = bank
        f[FF_BANK_RATE] = bank_dot
        f[FF_ALPHA] = alpha
        f[FF_TRACK] = chi
        f[FF_LEG] = seg[_LEG]
        if self._cap_on:
            self._apply_capture(t, x, f)
        return x, f


def _hold_mission(m: Mission, north: float, east: float, h0: float, V: float, track: float,
                  rate: float, turn: float,
                  climb: tuple[float, float] | None = None) -> Mission:
    """Straight and level after levelling off ``rate`` and rolling out ``turn`` (one blend).

    Rates beyond the mission's own bounds (climb rate 0.5 V, bank
    ``limits.max_bank_deg``) are taken at those bounds. ``climb``: (target
    altitude, climb rate): once level, climb or descend to the target as a
    mission's climb or descent leg does (blend up, constant rate, blend down),
    at a lower rate when the change is too short for ``rate * blend_time``.
    """
    lim = m.limits
    rate = max(-0.5 * V, min(0.5 * V, rate))
    cg = math.sqrt(1.0 - (rate / V) ** 2)
    w_max = m.gravity * math.tan(lim.max_bank_rad) / (V * cg)
    turn = max(-w_max, min(w_max, turn))
    sm = m.smoothing
    dur = max(blend_time(rate, sm.vertical_accel_max, sm.vertical_jerk_max),
              blend_time(turn, sm.turn_accel_max, sm.turn_jerk_max))
    rows = []
    t = 0.0
    if dur > 0.0:
        row = [0.0, dur, h0, rate, 0.0, track, turn, 0.0, north, east, 0.0]
        rows.append(row)
        end = np.zeros(4)
        _eval_segment(np.array(row), dur, V, end)
        h0, track, north, east = end
        t = dur
    if climb is not None:
        dh = climb[0] - h0
        if dh != 0.0:
            r = _climb_rate_for(abs(dh), min(climb[1], 0.5 * V), sm)
            r = math.copysign(r, dh)
            tb = blend_time(r, sm.vertical_accel_max, sm.vertical_jerk_max)
            # the two blends change the altitude by r tb; the constant part the rest
            parts = [(tb, 0.0, r), (abs(dh) / abs(r) - tb, r, r), (tb, r, 0.0)]
            for dur, r0, r1 in parts:
                if not dur > 1e-9:
                    continue
                row = [t, dur, h0, r0, r1, track, 0.0, 0.0, north, east, 0.0]
                rows.append(row)
                end = np.zeros(4)
                _eval_segment(np.array(row), dur, V, end)
                h0, track, north, east = end
                t += dur
            h0 = climb[0]  # exactly the target (the blends' sum carries rounding)
    rows.append([t, math.inf, h0, 0.0, 0.0, track, 0.0, 0.0, north, east, 0.0])
    start = {"north_m": float(north), "east_m": float(east), "altitude_m": float(h0),
             "airspeed_m_s": float(V), "heading_deg": float(track) / DEG}
    return Mission("hold", m.source, start, (Leg("hold", math.inf),), sm, m.alpha_rad,
                   m.gravity, np.array(rows), m.capture, lim)


def _climb_rate_for(change: float, rate: float, sm: Smoothing) -> float:
    """The climb rate for an altitude ``change`` (> 0): ``rate``, or less when the change
    is shorter than ``rate * blend_time(rate)`` (the two blends alone); then the rate
    whose blends make exactly the change (``r * blend_time(r)`` grows with ``r``)."""
    def span(r: float) -> float:
        return r * blend_time(r, sm.vertical_accel_max, sm.vertical_jerk_max)

    if span(rate) <= change:
        return rate
    lo, hi = 0.0, rate
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if span(mid) > change:
            hi = mid
        else:
            lo = mid
    return lo if lo > 0.0 else hi


def _trig(x: np.ndarray) -> tuple[float, float, float, float, float, float]:
    phi, th, psi = x[6], x[7], x[8]
    return (math.cos(phi), math.sin(phi), math.cos(th), math.sin(th), math.cos(psi),
            math.sin(psi))


def _body_to_ned(cf: float, sf: float, ct: float, st: float, cp: float, sp: float,
                 u: float, v: float, w: float) -> tuple[float, float, float]:
    """``R(phi, theta, psi) [u v w]`` (body to NED, 3-2-1 Euler angles)."""
    return (ct * cp * u + (sf * st * cp - cf * sp) * v + (cf * st * cp + sf * sp) * w,
            ct * sp * u + (sf * st * sp + cf * cp) * v + (cf * st * sp - sf * cp) * w,
            -st * u + sf * ct * v + cf * ct * w)


def _ned_to_body(cf: float, sf: float, ct: float, st: float, cp: float, sp: float,
                 n: float, e: float, d: float) -> tuple[float, float, float]:
    """``R(phi, theta, psi)^T [n e d]``."""
    return (ct * cp * n + ct * sp * e - st * d,
            (sf * st * cp - cf * sp) * n + (sf * st * sp + cf * cp) * e + sf * ct * d,
            (cf * st * cp + sf * sp) * n + (cf * st * sp - sf * cp) * e + cf * ct * d)


def _wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi
