"""The vehicle's tunable parameters, as the ground link's parameter protocol sees them.

The table is ``config/params.yaml`` (:mod:`flightsw.link.params` reads it:
name, type, range, units, and the config key each parameter mirrors). The
parameters applied by the vehicle (``apply: vehicle``) are served here: their
current values, and a change applied between ticks (the port's
:meth:`~flightsw.vehicle_port.VehicleLinkPort.service`, in the commander
task). Each is known by the config key it mirrors (``file:section.key``), so
the table's names are the table's business; a parameter whose key has no
handler here is refused with a reason rather than silently ignored.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

from flightsw.commander import ResultCode

_ACC = int(ResultCode.ACCEPTED)
_DEN = int(ResultCode.DENIED)
_UNS = int(ResultCode.UNSUPPORTED)


def _gate_get(attr: str) -> Callable[[Any], float]:
    return lambda app: float(getattr(app.gate.cfg, attr))


def _set_gate(attr: str) -> Callable[[Any, float], str]:
    def set_(app, v: float) -> str:
        from dataclasses import replace

        g = app.gate
        cfg = replace(g.cfg, **{attr: v})
        if not cfg.stale_s < cfg.timeout_s:
            return (f"needs stale_s < timeout_s (stale {cfg.stale_s:g} s, "
                    f"timeout {cfg.timeout_s:g} s)")
        g.reconfigure(cfg)
        return ""
    return set_


def _port_get(app) -> float:
    return float(app.port.cfg.climb_rate_m_s)


def _port_set(app, v: float) -> str:
    app.port.cfg.climb_rate_m_s = float(v)
    return ""


def _lq_get(key: str, scale: float = 1.0) -> Callable[[Any], float]:
    return lambda app: float(app.lq_maximum(key)) / scale


def _lq_set(key: str, scale: float = 1.0) -> Callable[[Any, float], str]:
    def set_(app, v: float) -> str:
        return app.set_lq_maximum(key, float(v) * scale)
    return set_


_DEG = 3.141592653589793 / 180.0
_LQ = "control/lq.yaml:sets.ours-gust."  # the SITL default; the flown set is served

#: config key -> (read, apply). apply returns "" or why it refused.
HANDLERS: dict[str, tuple[Callable[[Any], float], Callable[[Any, float], str]]] = {
    "vehicle.yaml:navgate.stale_s": (_gate_get("stale_s"), _set_gate("stale_s")),
    "vehicle.yaml:navgate.coast_s": (_gate_get("coast_s"), _set_gate("coast_s")),
    "vehicle.yaml:navgate.timeout_s": (_gate_get("timeout_s"), _set_gate("timeout_s")),
    "vehicle.yaml:ground_commands.climb_rate_m_s": (_port_get, _port_set),
    # the LQ's Bryson maxima, of the weight set the vehicle flies
    _LQ + "max_position_m[2]": (_lq_get("alt_m"), _lq_set("alt_m")),
    _LQ + "max_position_m[1]": (_lq_get("xtrack_m"), _lq_set("xtrack_m")),
    _LQ + "integrators.alt": (_lq_get("alt_integral"), _lq_set("alt_integral")),
    _LQ + "max_inputs.elevon_deg": (_lq_get("elevon_rad", _DEG), _lq_set("elevon_rad", _DEG)),
}


class VehicleParams:
    """The ``apply: vehicle`` rows of the parameter table, bound to one vehicle."""

    def __init__(self, app: Any, table_path: str | Path | None = None):
        self.app = app
        self._rows: dict[str, tuple[str, float, float]] = {}  # name -> (key, min, max)
        for row in _vehicle_rows(table_path):
            self._rows[row["name"]] = (row["key"], row["min"], row["max"])

    def names(self) -> list[str]:
        return list(self._rows)

    def values(self) -> dict[str, float]:
        out = {}
        for name, (key, _, _) in self._rows.items():
            h = HANDLERS.get(key)
            if h is None:
                continue
            try:
                out[name] = h[0](self.app)
            except ValueError:
                continue  # not a quantity of this vehicle (a thesis weight set's LQ)
        return out

    def set(self, t: float, name: str, value: float) -> tuple[int, str]:
        """Apply ``name = value`` (between ticks); (MAV_RESULT, reason)."""
        row = self._rows.get(name)
        if row is None:
            return _UNS, f"param {name}: not a vehicle parameter"
        key, lo, hi = row
        if not (math.isfinite(value) and lo <= value <= hi):
            return _DEN, f"param {name}: {value:g} outside {lo:g}..{hi:g}"
        h = HANDLERS.get(key)
        if h is None:
            return _UNS, f"param {name}: {key} cannot be changed in flight"
        why = h[1](self.app, float(value))
        return (_DEN, f"param {name}: {why}") if why else (_ACC, "")


def _vehicle_rows(path: str | Path | None) -> list[dict]:
    """The table's ``apply: vehicle`` rows as ``{name, key, min, max}``."""
    from flightsw.link.params import load_param_table

    return [r for r in load_param_table(path) if r["apply"] == "vehicle"]
