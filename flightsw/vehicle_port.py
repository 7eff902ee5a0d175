"""The vehicle's side of the ground link: requests in, state out.

The MAVLink link (:mod:`flightsw.link`) never reaches into the control chain:
it reads the per-tick record and asks the vehicle through this port
(:class:`flightsw.link.port.VehiclePort`). A request (arm, mode, a new
altitude, a mission, a parameter) becomes a :class:`Ticket` queued here from
the link's thread; the commander task drains the queue at the start of the
next control tick (:meth:`VehicleLinkPort.service`), so every change happens
between ticks, on the chain's thread, in the order asked, and a lockstep
flight with the same requests at the same ticks is the same flight. The
ticket then carries MAVLink's ``MAV_RESULT`` and, when refused, the reason.

What a request does (docs/link.md, "Commands"):

``arm`` / ``disarm``
    The commander's arm (after the pre-arm checks) and disarm (refused in the
    air unless ``force``).
``set_mode``
    The commander's :meth:`~flightsw.commander.Commander.set_mode`.
``change_altitude`` / ``change_speed``
    The hold's targets. In ``hold`` the hold is re-entered from the current
    reference with the new target (guidance blends onto it); in ``mission``
    the aircraft leaves the mission for a hold at the target (the legs set
    the mission's altitudes and speed; ``MISSION_START`` resumes). Refused
    outside the envelope (the vehicle's one ``envelope:``) or while not
    flying. The other target is kept: a speed change in a hold that climbs
    to 5100 m still climbs to 5100 m.
``mission_start`` / ``set_mission_current``
    Fly the loaded mission from a leg; ``set_mission_current`` outside
    ``mission`` only sets the leg the next start begins with.
``load_mission`` / ``clear_mission``
    Replace the loaded mission (validated whole again), or unload it; a
    mission that flies keeps flying until the next start (or a mode change).
``set_param``
    A vehicle parameter (:data:`PARAMS`); applied between ticks.
"""

from __future__ import annotations

import math
import threading
from collections import deque
from typing import Any

import numpy as np

from flightsw.commander import Mode, ResultCode, in_air_nav
from flightsw.link.port import Ticket
from src_common.config import ConfigError
from src_common.state import NAV_ALT, NAV_VT
from src_common.surfaces import SURFACES, surface_index, surface_limits

#: MAVLink MAV_SEVERITY values used for the vehicle's events
SEV_EMERGENCY, SEV_ALERT, SEV_CRITICAL, SEV_ERROR, SEV_WARNING, SEV_NOTICE, SEV_INFO = range(7)

_ACC = int(ResultCode.ACCEPTED)
_TMP = int(ResultCode.TEMPORARILY_REJECTED)
_DEN = int(ResultCode.DENIED)
_UNS = int(ResultCode.UNSUPPORTED)
_FAIL = int(ResultCode.FAILED)


class GroundCommandConfig:
    """``ground_commands:`` of ``config/vehicle.yaml``."""

    def __init__(self, sec) -> None:
        self.climb_rate_m_s = sec.float("climb_rate_m_s", positive=True)
        self.queue_length = sec.int("queue_length", min=1)
        self.max_per_tick = sec.int("max_per_tick", min=1)


def load_ground_command_config(path=None) -> GroundCommandConfig:
    from flightsw.commander import default_vehicle_config
    from src_common.config import Section, load_yaml

    p = path or default_vehicle_config()
    root = Section(load_yaml(p), p)
    return GroundCommandConfig(root.section("ground_commands"))


class HeartbeatAge:
    """Seconds since the ground link's last ground-station heartbeat (``inf`` before
    the first): the ``link_lost`` failsafe's input (``FlightApp.watch_ground_link``).

    On the vehicle's clock (HAL time) when that runs at the stations' pace
    (onboard, real-time SITL at speed 1). When it does not (lockstep, or
    ``--realtime --speed X``: simulated time runs faster than a station's
    1 Hz heartbeat, which would look silent for seconds of simulated time), on
    the stations' clock instead: the launcher's glue calls :meth:`observe`
    after every link poll, which reads its ``wall_clock``; the flight
    software's per-tick call only reads the stored age and never a clock. A
    lockstep flight with no station is unchanged (never heard, never lost).

    Parameters
    ----------
    link
        Anything with ``last_gcs_heartbeat_t`` (HAL time of the last heartbeat,
        ``-inf`` before the first): :class:`flightsw.link.service.LinkService`.
    hal
        The HAL (``lockstep`` and ``speed`` decide the clock, read at every
        call: a SITL HAL learns them at connect).
    wall_clock
        ``() -> s`` for :meth:`observe`; None: always the vehicle's clock.
    """

    def __init__(self, link: Any, hal: Any, wall_clock=None):
        self.link = link
        self.hal = hal
        self.wall_clock = wall_clock
        self._seen = -math.inf
        self._wall = 0.0
        self._age = math.inf  # the stations' clock: the age at the last observe()

    def _on_wall(self) -> bool:
        hal = self.hal
        return self.wall_clock is not None and (
            bool(hal.lockstep) or float(getattr(hal, "speed", 1.0)) != 1.0)

    def observe(self, t: float) -> None:
        """After a link poll (glue): the age on the stations' clock."""
        if not self._on_wall():
            return
        last = self.link.last_gcs_heartbeat_t
        if last == -math.inf:
            self._age = math.inf
            return
        now = self.wall_clock()
        if last != self._seen:  # a new heartbeat since the last poll
            self._seen = last
            self._wall = now
        self._age = now - self._wall

    def __call__(self, t: float) -> float:
        if self._on_wall():
            return self._age
        last = self.link.last_gcs_heartbeat_t
        if last == -math.inf:
            return math.inf
        return max(0.0, t - last)  # a reset may have moved HAL time back


class VehicleLinkPort:
    """:class:`flightsw.link.port.VehiclePort` of a :class:`flightsw.vehicle.FlightApp`.

    ``submit``, ``latest``, ``events_since``, ``mission``, ``validate_mission``,
    ``params`` and ``health_word`` may be called from any thread;
    :meth:`service` runs on the chain's thread (the commander task).
    """

    def __init__(self, app: Any, sysid: int = 1, cfg: GroundCommandConfig | None = None):
        from flightsw.mission_check import LiftTable
        from flightsw.navgate import load_envelope

        self.app = app
        self.sysid = int(sysid)
        self.cfg = cfg if cfg is not None else load_ground_command_config()
        self._queue: deque[tuple[Ticket, dict]] = deque()
        self._lock = threading.Lock()
        self.envelope = load_envelope()
        self._lift = LiftTable.for_airframe(app.af)
        # the event log the link reads (texts are formatted on the reader's
        # thread, from the commander's transitions and the health events)
        self._ev_lock = threading.Lock()
        self._events: list[tuple[int, str]] = []
        self._ev_base = 0  # sequence number of _events[0]
        self._cmd_seq = 0
        self._health_seen = 0
        self._failsafe_seen = 0
        self.requests = 0
        self.refused = 0
        self.failed = 0  # requests that raised (a bug): answered FAILED, the chain flies on

    # ------------------------------------------------------------ any thread
    def latest(self, out: np.ndarray) -> int:
        return self.app.ring.latest(out)

    def health_word(self) -> int:
        return int(self.app.health_word)

    def mission(self) -> dict:
        """The loaded mission's mapping ({} when cleared)."""
        app = self.app
        m = app.mission
        return dict(m.data) if app.mission_loaded and m.data is not None else {}

    def validate_mission(self, data: dict) -> str:
        """"" when the mission mapping is valid whole and inside the envelope, else why."""
        try:
            self._mission_from(data)
        except ValueError as e:
            return str(e)
        return ""

    def params(self) -> dict[str, float]:
        return self.app.params.values()

    def submit(self, kind: str, **args) -> Ticket:
        """Queue a request for the next tick (or refuse it at once: bad arguments)."""
        t = Ticket(kind)
        self.requests += 1
        why = _check_args(kind, args)
        if why:
            return self._done(t, _UNS if why == "unsupported" else _DEN,
                              f"{kind}: {why}" if why != "unsupported"
                              else f"unsupported request {kind!r}")
        with self._lock:
            if len(self._queue) >= self.cfg.queue_length:
                return self._done(t, _TMP, f"{kind}: vehicle busy ({len(self._queue)} requests "
                                            f"queued)")
            self._queue.append((t, args))
        return t

    def events_since(self, seq: int) -> tuple[int, list[tuple[int, str]]]:
        """Events after ``seq`` (``(new_seq, [(severity, text)])``; 0 = from the start)."""
        with self._ev_lock:
            self._collect()
            end = self._ev_base + len(self._events)
            start = max(seq, self._ev_base)
            return end, list(self._events[start - self._ev_base:])

    def _collect(self) -> None:
        from flightsw.commander import Cause

        app = self.app
        com = app.commander
        for tr in (com.events_since(self._cmd_seq) if com.last_seq != self._cmd_seq else ()):
            self._cmd_seq = tr.seq
            sev = SEV_INFO
            if tr.to_mode == Mode.TERMINATE:
                sev = SEV_EMERGENCY
            elif tr.kind == Cause.FAILSAFE:
                sev = SEV_CRITICAL
            elif tr.kind == Cause.FORCED_DISARM:
                sev = SEV_WARNING
            self._events.append((sev, str(tr)))
        mon = app.health
        new = mon.event_count - self._health_seen
        if new > 0:
            evs = tuple(mon.events)[-new:]
            self._health_seen = mon.event_count
            for e in evs:
                self._events.append((SEV_WARNING if e.set else SEV_NOTICE,
                                     f"{e.t:.2f} s: health {e.name} "
                                     f"{'set' if e.set else 'cleared'} ({e.detail})"))
        fs = app.failsafe
        for e in fs.events_since(self._failsafe_seen):
            self._failsafe_seen = e.seq
            sev = SEV_NOTICE  # a clear
            if e.set:
                sev = SEV_CRITICAL if e.level > e.level_before else SEV_WARNING
            self._events.append((sev, str(e)))
        extra = len(self._events) - 256
        if extra > 0:
            del self._events[:extra]
            self._ev_base += extra

    @staticmethod
    def _done(t: Ticket, code: int, reason: str = "") -> Ticket:
        t.result = code
        t.reason = reason
        t.done = True  # last: a reader that sees done sees the result
        return t

    # --------------------------------------------------------- chain thread
    def service(self, t: float) -> None:
        """Apply queued requests (at most ``max_per_tick``): between ticks, in order."""
        q = self._queue
        if not q:
            return
        for _ in range(self.cfg.max_per_tick):
            with self._lock:
                if not q:
                    return
                ticket, args = q.popleft()
            try:
                code, reason = self._apply(t, ticket.kind, args)
            except (ValueError, ConfigError) as e:
                code, reason = _DEN, f"{ticket.kind}: {e}"
            except Exception as e:  # noqa: BLE001  a request never takes the chain down
                self.failed += 1
                code, reason = _FAIL, f"{ticket.kind}: failed ({type(e).__name__}: {e})"
            if code != _ACC:
                self.refused += 1
            self._done(ticket, code, reason)

    def _apply(self, t: float, kind: str, a: dict) -> tuple[int, str]:
        app = self.app
        com = app.commander
        if kind == "arm":
            r = app.engage()
            return int(r.code), "" if r.accepted else f"arm: {r.reason}"
        if kind == "disarm":
            r = com.disarm(t, in_air=in_air_nav(app.nav, com.cfg.in_air),
                           force=bool(a.get("force", False)))
            return int(r.code), "" if r.accepted else f"disarm: {r.reason}"
        if kind == "set_mode":
            r = app.request_mode(t, int(a["mode"]), confirm=bool(a.get("confirm", False)))
            return int(r.code), "" if r.accepted else f"mode: {r.reason}"
        if kind in ("change_altitude", "change_speed"):
            return self._change_target(t, kind, a)
        if kind == "mission_start":
            return app.request_mission_start(t, int(a.get("first_leg", 0)))
        if kind == "set_mission_current":
            return app.request_mission_leg(t, int(a["leg"]))
        if kind == "load_mission":
            m = self._mission_from(a["data"])
            app.load_mission(m)
            return _ACC, ""
        if kind == "clear_mission":
            app.clear_mission()
            return _ACC, ""
        if kind == "set_param":
            return app.params.set(t, str(a["name"]), float(a["value"]))
        if kind == "declare_stuck":
            pos = a.get("position_rad")
            i = surface_index(a["surface"] if isinstance(a["surface"], str)
                              else int(a["surface"]))
            name = SURFACES[i]
            lows, highs = surface_limits(app.af.actuators)
            lo, hi = lows[i], highs[i]
            if pos is not None and not lo - 1e-9 <= float(pos) <= hi + 1e-9:
                return _DEN, (f"declare_stuck: {name} at {math.degrees(float(pos)):g} deg is "
                              f"outside its travel {math.degrees(lo):g}..{math.degrees(hi):g} deg")
            surf = a["surface"] if isinstance(a["surface"], str) else int(a["surface"])
            app.chain.declare_stuck(surf, None if pos is None else float(pos), t)
            return _ACC, ""
        if kind == "clear_stuck":
            surf = a["surface"] if isinstance(a["surface"], str) else int(a["surface"])
            app.chain.clear_stuck(surf, t)
            return _ACC, ""
        return _UNS, f"unsupported request {kind!r}"

    def _change_target(self, t: float, kind: str, a: dict) -> tuple[int, str]:
        app = self.app
        if not app.flying:
            return _TMP, f"{kind}: not flying (arm first)"
        alt, spd = app.hold_targets()
        if kind == "change_altitude":
            alt = float(a["altitude_m"])
        else:
            spd = float(a["airspeed_m_s"])
        h = alt if alt is not None else float(app.nav[NAV_ALT])
        v = spd if spd is not None else _airspeed(app.nav)
        why = self.check_hold(h, v)
        if why:
            return _DEN, f"{kind}: {why}"
        app.request_hold_targets(t, alt, spd, self.cfg.climb_rate_m_s)
        return _ACC, ""

    def check_hold(self, altitude_m: float, airspeed_m_s: float) -> str:
        """"" when level flight at that altitude and airspeed is inside the envelope."""
        from flightsw.guidance import Mission
        from flightsw.mission_check import check_mission

        if not (math.isfinite(altitude_m) and math.isfinite(airspeed_m_s)
                and airspeed_m_s > 0.0):
            return "altitude and airspeed must be finite, airspeed > 0"
        base = self.app.mission
        data = {"name": "hold-check", "start": {"altitude_m": altitude_m,
                                                "airspeed_m_s": airspeed_m_s},
                "smoothing": _smoothing_dict(base), "legs": [{"type": "hold",
                                                              "duration_s": 1.0}]}
        m = Mission.from_dict(data, "<hold target>")
        bad = check_mission(m, self.app.af, self.envelope, self._lift)
        return bad[0].problem if bad else ""

    def _mission_from(self, data: dict):
        """A validated, in-envelope :class:`~flightsw.guidance.Mission`; ValueError why not."""
        from flightsw.guidance import Mission
        from flightsw.mission_check import check_mission

        if not isinstance(data, dict):
            raise ValueError("a mission is a mapping")
        try:
            m = Mission.from_dict(data, "<uploaded mission>")
        except ConfigError as e:
            raise ValueError(_short(e)) from None
        bad = check_mission(m, self.app.af, self.envelope, self._lift)
        if bad:
            raise ValueError(f"{bad[0].key}: {bad[0].problem}")
        return m


def _short(e: ConfigError) -> str:
    s = str(e)
    return s.split(": ", 1)[1] if s.startswith("<uploaded mission>: ") else s


def _airspeed(nav: np.ndarray) -> float:
    v = float(nav[NAV_VT])
    return v if math.isfinite(v) and v > 0 else float("nan")


def _smoothing_dict(m) -> dict:
    sm = m.smoothing
    return {"vertical_accel_max_m_s2": sm.vertical_accel_max,
            "vertical_jerk_max_m_s3": sm.vertical_jerk_max,
            "turn_accel_max_deg_s2": math.degrees(sm.turn_accel_max),
            "turn_jerk_max_deg_s3": math.degrees(sm.turn_jerk_max)}


_KINDS = {"arm": (), "disarm": (), "set_mode": ("mode",), "change_altitude": ("altitude_m",),
          "change_speed": ("airspeed_m_s",), "mission_start": (),
          "set_mission_current": ("leg",), "load_mission": ("data",), "clear_mission": (),
          "set_param": ("name", "value"), "declare_stuck": ("surface",),
          "clear_stuck": ("surface",)}


def _check_args(kind: str, a: dict) -> str:
    """"" if the request's arguments are well formed, else why ("unsupported": no such kind)."""
    if kind not in _KINDS:
        return "unsupported"
    for k in _KINDS[kind]:
        if k not in a:
            return f"missing argument {k!r}"
    if "surface" in a and a["surface"] not in SURFACES and a["surface"] not in range(4):
        return f"surface must be one of {', '.join(SURFACES)} (or 0..3), got {a['surface']!r}"
    if a.get("position_rad") is not None:
        try:
            v = float(a["position_rad"])
        except (TypeError, ValueError):
            return f"position_rad must be a number, got {a['position_rad']!r}"
        if not math.isfinite(v):
            return f"position_rad must be finite, got {v}"
    for k in ("altitude_m", "airspeed_m_s", "value"):
        if k in a:
            try:
                v = float(a[k])
            except (TypeError, ValueError):
                return f"{k} must be a number, got {a[k]!r}"
            if not math.isfinite(v):
                return f"{k} must be finite, got {v}"
    for k in ("mode", "leg", "first_leg"):
        if k in a:
            v = a[k]
            if isinstance(v, float) and not (math.isfinite(v) and v == int(v)):
                return f"{k} must be an integer, got {v}"
            try:
                int(v)
            except (TypeError, ValueError):
                return f"{k} must be an integer, got {v!r}"
            if int(v) < 0:
                return f"{k} must be >= 0, got {int(v)}"
    return ""

