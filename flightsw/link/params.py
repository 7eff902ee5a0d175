"""The vehicle's side of the MAVLink parameter protocol, over the table config/params.yaml.

``PARAM_REQUEST_LIST`` sends every parameter (``param_count``, ``param_index``
0..n-1 in table order); ``PARAM_REQUEST_READ`` by name (``param_index`` -1)
or by index; ``PARAM_SET`` applies the value and answers ``PARAM_VALUE`` with
the value in force, to every ground station:

- ``apply: link`` rows (stream rates) are applied at once through the
  ``on_link_param(name, value) -> str`` callback ("" or why it refused);
- ``apply: vehicle`` rows go to the vehicle (``port.submit("set_param")``),
  applied between control ticks; the ``PARAM_VALUE`` is sent when the ticket
  is done, with the value read back from ``port.params()``.

Out of range, not finite or refused: the ``PARAM_VALUE`` carries the value in
force and a STATUSTEXT says why. Unknown names and indices get no
``PARAM_VALUE`` (the protocol's rule) but a STATUSTEXT to the sender.

Encoding: ``MAV_PARAM_TYPE_INT32`` values travel bytewise (the int32's bytes
in the float field: PX4's convention, which MAVSDK and QGroundControl use for
a PX4 autopilot); AUTOPILOT_VERSION advertises
``MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE`` (:data:`ENCODING`).
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import common as M

from flightsw.link.mission import statustexts
from src_common.config import ConfigError, Section, config_dir, load_yaml

#: how INT32 values travel in PARAM_VALUE.param_value (see the module docstring)
ENCODING = "bytewise"
TYPES = {"REAL32": M.MAV_PARAM_TYPE_REAL32, "INT32": M.MAV_PARAM_TYPE_INT32}
MESSAGES = ("PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET")
_SEV_WARNING = 4
_NAME_MAX = 16


def encode(value: float, ptype: int) -> float:
    """The float carried on the wire for ``value`` of MAV_PARAM_TYPE ``ptype``."""
    if ptype == M.MAV_PARAM_TYPE_INT32:
        return struct.unpack("<f", struct.pack("<i", int(value)))[0]
    return float(value)


def decode(wire: float, ptype: int) -> float:
    """Inverse of :func:`encode`."""
    if ptype == M.MAV_PARAM_TYPE_INT32:
        return float(struct.unpack("<i", struct.pack("<f", wire))[0])
    return float(wire)


def _config_value(ref: str, path: str, key: str) -> float:
    """The value at ``file:section.key`` under config/ (the parameter's default)."""
    fname, _, dotted = ref.partition(":")
    if not fname or not dotted:
        raise ConfigError(path, key, f"expected file.yaml:section.key, got {ref!r}")
    data: Any = load_yaml(config_dir() / fname)
    for part in dotted.split("."):
        name, br, idx = part.partition("[")  # a list element: key[i]
        if not isinstance(data, dict) or name not in data:
            raise ConfigError(path, key, f"{ref}: no key {name!r} in config/{fname}")
        data = data[name]
        if br:
            i = idx.rstrip("]")
            if not (i.isdigit() and isinstance(data, list) and int(i) < len(data)):
                raise ConfigError(path, key, f"{ref}: no element [{i}] of {name!r}")
            data = data[int(i)]
    if isinstance(data, bool) or not isinstance(data, (int, float)):
        raise ConfigError(path, key, f"{ref} is {data!r}, not a number")
    return float(data)


def load_param_table(path: str | Path | None = None) -> list[dict]:
    """The rows of config/params.yaml, validated, each with its ``default`` from ``key``.

    Returns
    -------
    list[dict]
        ``{name, type, ptype, min, max, units, description, key, apply, default}``
        in table order (the ``param_index``).

    Raises
    ------
    ConfigError
        Naming the file and the row's key.
    """
    path = Path(path) if path is not None else config_dir() / "params.yaml"
    root = Section(load_yaml(path), path)
    root.only(("params",))
    raw = root.data.get("params")
    if not isinstance(raw, list) or not raw:
        raise ConfigError(path, "params", "expected a non-empty list of parameters")
    rows, seen = [], set()
    for i, r in enumerate(raw):
        k = f"params[{i}]"
        if not isinstance(r, dict):
            raise ConfigError(path, k, f"expected a mapping, got {r!r}")
        s = Section(r, path, k)
        s.only(("name", "type", "min", "max", "units", "description", "key", "apply"))
        name = s.str("name")
        if not (0 < len(name) <= _NAME_MAX and name == name.upper() and name.isascii()):
            raise ConfigError(path, f"{k}.name", f"{name!r}: 1..16 upper-case ASCII characters")
        if name in seen:
            raise ConfigError(path, f"{k}.name", f"{name} appears twice")
        seen.add(name)
        lo, hi = s.ordered("min", "max")
        row = {"name": name, "type": s.str("type", choices=tuple(TYPES)), "min": lo, "max": hi,
               "units": s.str("units"), "description": s.str("description"),
               "key": s.str("key"), "apply": s.str("apply", choices=("link", "vehicle"))}
        row["ptype"] = TYPES[row["type"]]
        row["default"] = _config_value(row["key"], str(path), f"{k}.key")
        if not lo <= row["default"] <= hi:
            raise ConfigError(path, f"{k}.min", f"{row['key']} = {row['default']:g} is outside "
                              f"{lo:g}..{hi:g}")
        rows.append(row)
    return rows


class ParamService:
    """The parameter microservice of one vehicle.

    Parameters
    ----------
    port : VehiclePort
        ``params()`` and ``submit("set_param", name=, value=)``.
    send : callable
        ``send(msg, to=None)`` (None: every ground station).
    table : list[dict], optional
        :func:`load_param_table` rows (default: config/params.yaml).
    on_link_param : callable, optional
        ``(name, value) -> str`` for ``apply: link`` rows; "" when applied.
    timeout_s : float
        A vehicle set not done within this is answered with the value in force.
    """

    def __init__(self, port: Any, send: Callable[..., None], table: list[dict] | None = None,
                 on_link_param: Callable[[str, float], str] | None = None,
                 timeout_s: float = math.inf):
        self.port = port
        self._send = send
        self.rows = table if table is not None else load_param_table()
        self._index = {r["name"]: i for i, r in enumerate(self.rows)}
        self._link = {r["name"]: r["default"] for r in self.rows if r["apply"] == "link"}
        self.on_link_param = on_link_param
        self.timeout_s = timeout_s
        self._pending: list[tuple[Any, str, float, Any]] = []  # ticket, name, t0, sender
        self.counters = {"unknown": 0, "refused": 0, "set": 0}

    def value(self, name: str) -> float:
        """The value in force (the vehicle's read-back for ``apply: vehicle``)."""
        row = self.rows[self._index[name]]
        if row["apply"] == "link":
            return self._link[name]
        return float(self.port.params().get(name, row["default"]))

    def message(self, i: int, vehicle_values: dict[str, float] | None = None) -> Any:
        """PARAM_VALUE of row ``i``."""
        row = self.rows[i]
        name = row["name"]
        if row["apply"] == "vehicle" and vehicle_values is not None:
            v = float(vehicle_values.get(name, row["default"]))
        else:
            v = self.value(name)
        return M.MAVLink_param_value_message(name.encode(), encode(v, row["ptype"]),
                                             row["ptype"], len(self.rows), i)

    def handle(self, msg: Any, t: float, sender: Any) -> bool:
        """Consume a parameter message; False if ``msg`` is not one."""
        kind = msg.get_type()
        if kind not in MESSAGES:
            return False
        if msg.target_system not in (0, self.port.sysid) or msg.target_component not in (0, 1):
            return True
        if kind == "PARAM_REQUEST_LIST":
            vals = self.port.params()
            for i in range(len(self.rows)):
                self._send(self.message(i, vals), to=sender)
            return True
        name = _name(msg.param_id)
        if kind == "PARAM_REQUEST_READ" and msg.param_index >= 0:
            if msg.param_index >= len(self.rows):
                return self._unknown(sender, f"param index {msg.param_index}: no such "
                                     f"parameter (0..{len(self.rows) - 1})")
            self._send(self.message(int(msg.param_index)), to=sender)
            return True
        i = self._index.get(name)
        if i is None:
            return self._unknown(sender, f"param {name}: no such parameter")
        if kind == "PARAM_REQUEST_READ":
            self._send(self.message(i), to=sender)
            return True
        self._set(i, msg, t, sender)
        return True

    def _unknown(self, sender: Any, why: str) -> bool:
        self.counters["unknown"] += 1
        for m in statustexts(_SEV_WARNING, why):
            self._send(m, to=sender)
        return True

    def _refuse(self, i: int, sender: Any, why: str) -> None:
        self.counters["refused"] += 1
        self._send(self.message(i), to=sender)
        for m in statustexts(_SEV_WARNING, why):
            self._send(m, to=sender)

    def _set(self, i: int, msg: Any, t: float, sender: Any) -> None:
        row = self.rows[i]
        name = row["name"]
        if msg.param_type not in (0, row["ptype"]):
            self._refuse(i, sender, f"param {name}: type {msg.param_type}, expected "
                         f"{row['ptype']} ({row['type']})")
            return
        v = decode(float(msg.param_value), row["ptype"])
        if row["ptype"] == M.MAV_PARAM_TYPE_REAL32:
            v = float(str(_f32(v)))  # the float32 the station meant: 2.7, not 2.7000000477
        if not (math.isfinite(v) and row["min"] <= v <= row["max"]):
            self._refuse(i, sender, f"param {name}: {v:g} outside {row['min']:g}.."
                         f"{row['max']:g} {row['units']}")
            return
        if row["apply"] == "link":
            why = self.on_link_param(name, v) if self.on_link_param is not None else \
                "not applied: no link handler"
            if why:
                self._refuse(i, sender, f"param {name}: {why}")
                return
            self._link[name] = v
            self.counters["set"] += 1
            self._send(self.message(i), to=None)
            return
        self._pending.append((self.port.submit("set_param", name=name, value=v), name, t, sender))
        self.poll(t)

    def poll(self, t: float) -> None:
        """Answer vehicle sets whose ticket is done (or timed out)."""
        keep = []
        for ticket, name, t0, sender in self._pending:
            i = self._index[name]
            if ticket.done:
                if ticket.result == 0:
                    self.counters["set"] += 1
                    self._send(self.message(i), to=None)
                else:
                    self._refuse(i, sender, ticket.reason or f"param {name}: refused")
            elif t - t0 > self.timeout_s:
                self._refuse(i, sender, f"param {name}: the vehicle did not answer in time")
            else:
                keep.append((ticket, name, t0, sender))
        self._pending = keep


def _f32(v: float) -> Any:
    import numpy as np

    return np.float32(v)


def _name(raw: Any) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return str(raw).split("\x00", 1)[0]


def doc_table(rows: list[dict]) -> str:
    """The docs/link.md "Parameters" table (Markdown) of the table's rows."""
    out = ["| index | name | type | min | max | units | apply | mirrors | description |",
           "|---|---|---|---|---|---|---|---|---|"]
    for i, r in enumerate(rows):
        out.append(f"| {i} | `{r['name']}` | {r['type']} | {r['min']:g} | {r['max']:g} | "
                   f"{r['units']} | {r['apply']} | `{r['key']}` | {r['description']} |")
    return "\n".join(out) + "\n"
