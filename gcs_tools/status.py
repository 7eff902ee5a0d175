"""Telemetry: the newest of each message, a JSON snapshot and a terminal view.

Snapshot keys (``status --once``, docs/gcs_tools.md): ``system``, ``mode``,
``armed``, ``in_air``, ``attitude_deg``, ``position``, ``airspeed_m_s``,
``groundspeed_m_s``, ``climb_m_s``, ``heading_deg``, ``errors``,
``actuators``, ``health``, ``mission``, ``texts``, ``age_s``. A value the
vehicle has not sent is ``null``.
"""

from __future__ import annotations

import math
import time
from collections import deque
from typing import Any

from pymavlink.dialects.v20 import common as mavlink2

from gcs_tools import modes
from gcs_tools.link import enum_name

#: the project's actuator order (rudder, elevon_left, elevon_right, flap,
#: throttle) on SERVO_OUTPUT_RAW servo1..servo5
ACTUATORS = ("rudder", "elevon_left", "elevon_right", "flap", "throttle")
#: messages a snapshot wants; asked for with REQUEST_MESSAGE when not streamed
WANTED = ("HEARTBEAT", "SYS_STATUS", "ATTITUDE", "GLOBAL_POSITION_INT", "VFR_HUD",
          "SERVO_OUTPUT_RAW", "EXTENDED_SYS_STATE")
KEPT_TEXTS = 5
#: NAMED_VALUE_INT carrying the vehicle's health word (config/link.yaml streams)
HEALTH_NAME = "HEALTH"

_LANDED = {
    mavlink2.MAV_LANDED_STATE_UNDEFINED: None,
    mavlink2.MAV_LANDED_STATE_ON_GROUND: False,
    mavlink2.MAV_LANDED_STATE_IN_AIR: True,
    mavlink2.MAV_LANDED_STATE_TAKEOFF: True,
    mavlink2.MAV_LANDED_STATE_LANDING: True,
}


def sensor_names(mask: int) -> list[str]:
    """MAV_SYS_STATUS_SENSOR bit names in ``mask`` (``3D_GYRO``, ``GPS``, ...)."""
    out = []
    for value, entry in mavlink2.enums["MAV_SYS_STATUS_SENSOR"].items():
        if value and value & (value - 1) == 0 and mask & value:
            out.append(entry.name.replace("MAV_SYS_STATUS_SENSOR_", ""))
    return out


class Telemetry:
    """The newest message of each type from one system, fed by :meth:`update`."""

    def __init__(self, sysid: int | None = None):
        self.sysid = sysid
        self.latest: dict[str, mavlink2.MAVLink_message] = {}
        self.when: dict[str, float] = {}
        self.texts: deque[tuple[int, str]] = deque(maxlen=KEPT_TEXTS)
        self.named: dict[str, float] = {}

    def __call__(self, m: mavlink2.MAVLink_message) -> None:
        self.update(m)

    def update(self, m: mavlink2.MAVLink_message, now: float | None = None) -> None:
        if self.sysid is not None and m.get_srcSystem() != self.sysid:
            return
        kind = m.get_type()
        if kind == "HEARTBEAT" and m.type == mavlink2.MAV_TYPE_GCS:
            return
        self.latest[kind] = m
        self.when[kind] = time.monotonic() if now is None else now
        if kind == "STATUSTEXT":
            self.texts.append((int(m.severity), str(m.text).rstrip("\x00")))
        elif kind in ("NAMED_VALUE_FLOAT", "NAMED_VALUE_INT"):
            self.named[str(m.name).rstrip("\x00")] = m.value

    def missing(self) -> list[str]:
        return [k for k in WANTED if k not in self.latest]

    def snapshot(self, now: float | None = None) -> dict[str, Any]:
        """A JSON-ready dict of the newest telemetry (None where nothing came)."""
        now = time.monotonic() if now is None else now
        g = self.latest.get
        hb, att, pos, hud = g("HEARTBEAT"), g("ATTITUDE"), g("GLOBAL_POSITION_INT"), g("VFR_HUD")
        sys_, servo, ext = g("SYS_STATUS"), g("SERVO_OUTPUT_RAW"), g("EXTENDED_SYS_STATE")
        nav, cur = g("NAV_CONTROLLER_OUTPUT"), g("MISSION_CURRENT")
        out: dict[str, Any] = {
            "system": None, "mode": None, "armed": None, "in_air": None,
            "attitude_deg": None, "position": None, "airspeed_m_s": None,
            "groundspeed_m_s": None, "climb_m_s": None, "heading_deg": None,
            "errors": None, "actuators": None, "health": None, "mission": None,
            "texts": [{"severity": enum_name("MAV_SEVERITY", s), "text": t}
                      for s, t in self.texts],
            "named_values": dict(self.named) or None,
            "age_s": {k: round(now - t, 3) for k, t in sorted(self.when.items())},
        }
        if hb is not None:
            main, sub = modes.split_custom_mode(hb.custom_mode)
            out["system"] = {
                "sysid": hb.get_srcSystem(), "compid": hb.get_srcComponent(),
                "type": enum_name("MAV_TYPE", hb.type),
                "autopilot": enum_name("MAV_AUTOPILOT", hb.autopilot),
                "state": enum_name("MAV_STATE", hb.system_status),
            }
            out["mode"] = {"name": modes.decode(hb.base_mode, hb.custom_mode, hb.autopilot),
                           "base_mode": int(hb.base_mode), "custom_mode": int(hb.custom_mode),
                           "main": main, "sub": sub}
            out["armed"] = bool(hb.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED)
        if ext is not None:
            out["in_air"] = _LANDED.get(int(ext.landed_state))
        if att is not None:
            out["attitude_deg"] = {"roll": math.degrees(att.roll),
                                   "pitch": math.degrees(att.pitch),
                                   "yaw": math.degrees(att.yaw)}
        if pos is not None:
            out["position"] = {"lat_deg": pos.lat * 1e-7, "lon_deg": pos.lon * 1e-7,
                               "alt_m": pos.alt * 1e-3, "relative_alt_m": pos.relative_alt * 1e-3}
        if hud is not None:
            out["airspeed_m_s"] = float(hud.airspeed)
            out["groundspeed_m_s"] = float(hud.groundspeed)
            out["climb_m_s"] = float(hud.climb)
            out["heading_deg"] = float(hud.heading)
        if nav is not None:
            out["errors"] = {"altitude_m": float(nav.alt_error),
                             "airspeed_m_s": float(nav.aspd_error),
                             "cross_track_m": float(nav.xtrack_error)}
        if servo is not None:
            us = [int(getattr(servo, f"servo{i}_raw")) for i in range(1, 9)]
            out["actuators"] = {"servo_us": us, **dict(zip(ACTUATORS, us, strict=False))}
        word = self.named.get(HEALTH_NAME)
        if sys_ is not None or word is not None:
            out["health"] = {"word": None if word is None else int(word), "present": None,
                             "enabled": None, "healthy": None, "unhealthy": None,
                             "load_percent": None, "battery_percent": None}
        if sys_ is not None:
            present = int(sys_.onboard_control_sensors_present)
            enabled = int(sys_.onboard_control_sensors_enabled)
            healthy = int(sys_.onboard_control_sensors_health)
            out["health"].update({
                "present": present, "enabled": enabled, "healthy": healthy,
                "unhealthy": sensor_names(enabled & ~healthy),
                "load_percent": sys_.load / 10.0,
                "battery_percent": None if sys_.battery_remaining < 0
                else int(sys_.battery_remaining),
            })
        if cur is not None:
            out["mission"] = {"current": int(cur.seq),
                              "total": int(getattr(cur, "total", 0) or 0) or None}
        return out


def _f(v: float | None, fmt: str) -> str:
    return "-" if v is None else format(v, fmt)


def render(s: dict[str, Any]) -> str:
    """The terminal view of a snapshot (a few lines)."""
    lines = []
    sysd = s["system"] or {}
    lines.append(f"vehicle {sysd.get('sysid', '?')}  {sysd.get('type', '')}  "
                 f"{sysd.get('state', '')}")
    mode = (s["mode"] or {}).get("name", "-")
    armed = {True: "ARMED", False: "disarmed", None: "-"}[s["armed"]]
    air = {True: "in air", False: "on ground", None: ""}[s["in_air"]]
    lines.append(f"mode {mode}   {armed}   {air}")
    a = s["attitude_deg"] or {}
    lines.append(f"attitude  roll {_f(a.get('roll'), '7.2f')}  pitch {_f(a.get('pitch'), '7.2f')}"
                 f"  yaw {_f(a.get('yaw'), '7.2f')} deg")
    p = s["position"] or {}
    lines.append(f"position  lat {_f(p.get('lat_deg'), '.7f')}  lon {_f(p.get('lon_deg'), '.7f')}"
                 f"  alt {_f(p.get('alt_m'), '.1f')} m")
    lines.append(f"airspeed {_f(s['airspeed_m_s'], '.1f')} m/s  ground "
                 f"{_f(s['groundspeed_m_s'], '.1f')} m/s  climb {_f(s['climb_m_s'], '.2f')} m/s")
    e = s["errors"]
    if e is not None:
        lines.append(f"errors    altitude {e['altitude_m']:.2f} m  airspeed "
                     f"{e['airspeed_m_s']:.2f} m/s  cross-track {e['cross_track_m']:.2f} m")
    act = s["actuators"]
    if act is not None:
        lines.append("actuators " + "  ".join(f"{n} {act[n]}" for n in ACTUATORS) + " us")
    h = s["health"]
    if h is not None:
        parts = []
        if h["word"] is not None:
            parts.append(f"word 0x{h['word']:x}")
        if h["unhealthy"] is not None:
            parts.append(", ".join(h["unhealthy"]) or "sensors healthy")
            parts.append(f"load {h['load_percent']:.1f} %")
        lines.append("health    " + "  ".join(parts))
    m = s["mission"]
    if m is not None:
        total = f"/{m['total']}" if m["total"] else ""
        lines.append(f"mission   item {m['current']}{total}")
    for t in s["texts"][-3:]:
        lines.append(f"  [{t['severity'].replace('MAV_SEVERITY_', '')}] {t['text']}")
    return "\n".join(lines)
