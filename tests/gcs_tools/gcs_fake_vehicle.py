"""A small MAVLink 2 vehicle for the gcs_tools tests: a UDP responder in a thread.

It follows the MAVLink microservice specs (mavlink.io/en/services: heartbeat,
command, parameter, mission), not gcs_tools' client: it answers where it is
heard from, streams telemetry, acks commands, serves parameters and runs the
mission protocol as the server (it requests the items, re-requests on its own
timeout, acks with the mission type). PX4 mode numbers are written out here
from PX4's public px4_custom_mode.h, not taken from the code under test.
"""

from __future__ import annotations

import math
import select
import socket
import struct
import threading
import time
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import common as mavlink2

# px4_custom_mode.h: main AUTO = 4, sub LOITER = 3, MISSION = 4, READY = 1; TERMINATION = 10
PX4_MODES = {(4, 1): "standby", (4, 4): "mission", (4, 3): "hold", (10, 0): "terminate"}
HOME = (45.0, 0.0, 0.0)  # lat, lon deg, alt m AMSL (config/link.yaml's home)
REQUEST_RESEND_S = 0.25  # the server's own re-request of a mission item


@dataclass
class FakeParam:
    value: float
    type: int
    lo: float = -math.inf
    hi: float = math.inf


def default_params() -> dict[str, FakeParam]:
    return {
        "LQ_Q_ALT": FakeParam(1.5, mavlink2.MAV_PARAM_TYPE_REAL32, 0.0, 100.0),
        "LQ_R_ELEV": FakeParam(0.25, mavlink2.MAV_PARAM_TYPE_REAL32, 0.0, 10.0),
        "NAV_TIMEOUT_MS": FakeParam(500, mavlink2.MAV_PARAM_TYPE_INT32, 10, 10000),
        "SR_ATTITUDE_HZ": FakeParam(10.0, mavlink2.MAV_PARAM_TYPE_REAL32, 0.0, 50.0),
        "TRIM_RUDDER_DEG": FakeParam(-0.5, mavlink2.MAV_PARAM_TYPE_REAL32, -5.0, 5.0),
        "FS_ACTION": FakeParam(2, mavlink2.MAV_PARAM_TYPE_UINT8, 0, 3),
    }


@dataclass
class FakeVehicle:
    """The fake; start() binds 127.0.0.1:0 (see :attr:`port`) and runs a thread."""

    sysid: int = 1
    compid: int = 1
    rate_hz: float = 10.0
    bytewise: bool = True
    in_air: bool = True
    streams: bool = True
    endpoints: list[tuple[str, int]] = field(default_factory=list)
    signing_key: bytes | None = None
    # fault injection
    drop_commands: int = 0  # ignore this many COMMAND_LONGs first
    drop_param_indices: set[int] = field(default_factory=set)  # left out of the first list
    drop_mission_counts: int = 0  # ignore this many MISSION_COUNTs first
    drop_mission_items: int = 0  # ignore this many MISSION_ITEM_INTs first
    reject_mission: str = ""  # non-empty: the upload is refused with this reason
    ack_in_progress: bool = False  # answer a command IN_PROGRESS first, then ACCEPTED

    def __post_init__(self) -> None:
        self.params = default_params()
        self.armed = False
        self.mode = (4, 1)
        self.mission: list[mavlink2.MAVLink_mission_item_int_message] = []
        self.received: list[mavlink2.MAVLink_message] = []
        self._up: dict | None = None
        self._peers: set[tuple[str, int]] = set(self.endpoints)
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.port = self.sock.getsockname()[1]
        self.mav = mavlink2.MAVLink(self, srcSystem=self.sysid, srcComponent=self.compid)
        if self.signing_key is not None:
            self.mav.signing.secret_key = self.signing_key
            self.mav.signing.sign_outgoing = True
            self.mav.signing.timestamp = int((time.time() - 1420070400) * 1e5)
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._t0 = time.monotonic()

    # ---------------------------------------------------------------- plumbing
    def write(self, buf: bytes) -> None:  # pymavlink's file: send to every peer
        for p in list(self._peers):
            self.sock.sendto(buf, p)

    def start(self) -> FakeVehicle:
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self.sock.close()

    def __enter__(self) -> FakeVehicle:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def of_type(self, kind: str) -> list[mavlink2.MAVLink_message]:
        with self._lock:
            return [m for m in self.received if m.get_type() == kind]

    def _parse(self, data: bytes) -> list[mavlink2.MAVLink_message]:
        p = mavlink2.MAVLink(None)
        p.robust_parsing = True
        if self.signing_key is not None:
            p.signing = self.mav.signing  # verify: unsigned and badly signed are rejected
        try:
            msgs = p.parse_buffer(data) or []
        except mavlink2.MAVError:
            return []
        return [m for m in msgs if not isinstance(m, mavlink2.MAVLink_bad_data)]

    def _run(self) -> None:
        next_stream = 0.0
        while not self._stop.is_set():
            now = time.monotonic()
            if now >= next_stream:
                self._telemetry()
                next_stream = now + 1.0 / self.rate_hz
            if self._up is not None and now >= self._up["resend"]:
                self._request_item()
            r, _, _ = select.select([self.sock], [], [], 0.005)
            if not r:
                continue
            try:
                data, addr = self.sock.recvfrom(65535)
            except OSError:
                continue
            msgs = self._parse(data)
            if msgs:
                self._peers.add(addr)
            for m in msgs:
                with self._lock:
                    self.received.append(m)
                self._handle(m)

    # --------------------------------------------------------------- telemetry
    def _telemetry(self) -> None:
        base = mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (
            mavlink2.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0)
        custom = (self.mode[1] << 24) | (self.mode[0] << 16)
        self.mav.heartbeat_send(mavlink2.MAV_TYPE_FIXED_WING, mavlink2.MAV_AUTOPILOT_PX4, base,
                                custom, mavlink2.MAV_STATE_ACTIVE)
        if not self.streams:
            return
        t = time.monotonic() - self._t0
        ms = int(t * 1000)
        self.mav.attitude_send(ms, math.radians(5.0), math.radians(3.0), math.radians(90.0),
                               0.0, 0.0, 0.0)
        self.mav.global_position_int_send(ms, 450000000, 10000000, 5000000, 5000000, 0, 0, 0,
                                          9000)
        self.mav.vfr_hud_send(140.0, 141.0, 90, 60, 5000.0, -0.5)
        self.mav.servo_output_raw_send(ms * 1000, 0, 1500, 1450, 1550, 1600, 1700, 0, 0, 0)
        sensors = (mavlink2.MAV_SYS_STATUS_SENSOR_3D_GYRO | mavlink2.MAV_SYS_STATUS_SENSOR_GPS)
        self.mav.sys_status_send(sensors, sensors, mavlink2.MAV_SYS_STATUS_SENSOR_3D_GYRO, 250,
                                 0, -1, -1, 0, 0, 0, 0, 0, 0)
        self.mav.extended_sys_state_send(0, mavlink2.MAV_LANDED_STATE_IN_AIR if self.in_air
                                         else mavlink2.MAV_LANDED_STATE_ON_GROUND)
        self.mav.nav_controller_output_send(3.0, 2.0, 90, 90, 0, 1.25, -0.5, 0.75)
        self.mav.local_position_ned_send(ms, 100.0 * t, 10.0 * t, -5000.0, 0, 0, 0)
        self.mav.named_value_int_send(ms, b"HEALTH", 4)

    def _text(self, text: str, severity: int = mavlink2.MAV_SEVERITY_WARNING) -> None:
        self.mav.statustext_send(severity, text.encode("ascii"))

    def _send_requested(self, msg_id: int) -> bool:
        if msg_id == mavlink2.MAVLINK_MSG_ID_HOME_POSITION:
            lat, lon, alt = HOME
            self.mav.home_position_send(int(lat * 1e7), int(lon * 1e7), int(alt * 1000),
                                        0, 0, 0, [1, 0, 0, 0], 0, 0, 0)
        elif msg_id == mavlink2.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            caps = (mavlink2.MAV_PROTOCOL_CAPABILITY_MISSION_INT
                    | mavlink2.MAV_PROTOCOL_CAPABILITY_MAVLINK2
                    | (mavlink2.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE if self.bytewise
                       else mavlink2.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST))
            self.mav.autopilot_version_send(caps, 0, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, 0)
        elif msg_id == mavlink2.MAVLINK_MSG_ID_HEARTBEAT:
            self._telemetry()
        else:
            return False
        return True

    # ---------------------------------------------------------------- handling
    def _for_me(self, m: mavlink2.MAVLink_message) -> bool:
        return getattr(m, "target_system", self.sysid) in (0, self.sysid)

    def _handle(self, m: mavlink2.MAVLink_message) -> None:
        kind = m.get_type()
        if kind == "HEARTBEAT" or not self._for_me(m):
            return
        if kind == "COMMAND_LONG":
            self._command(m)
        elif kind.startswith("PARAM_"):
            self._param(m)
        elif kind.startswith("MISSION_"):
            self._mission(m)

    def _ack(self, m: mavlink2.MAVLink_message, result: int) -> None:
        self.mav.command_ack_send(m.command, result, 0, 0, m.get_srcSystem(),
                                  m.get_srcComponent())

    def _command(self, m: mavlink2.MAVLink_message) -> None:
        if self.drop_commands > 0:
            self.drop_commands -= 1
            return
        if self.ack_in_progress:
            self.ack_in_progress = False
            self._ack(m, mavlink2.MAV_RESULT_IN_PROGRESS)
            time.sleep(0.3)
        c = m.command
        if c == mavlink2.MAV_CMD_COMPONENT_ARM_DISARM:
            force = int(m.param2) == 21196
            if m.param1 == 1.0:
                self.armed = True
                if self.mode == (4, 1):
                    self.mode = (4, 3)
                self._ack(m, mavlink2.MAV_RESULT_ACCEPTED)
            elif self.in_air and self.armed and not force:
                self._text("disarm refused: in air (force to disarm)")
                self._ack(m, mavlink2.MAV_RESULT_DENIED)
            else:
                self.armed = False
                self.mode = (4, 1)
                self._ack(m, mavlink2.MAV_RESULT_ACCEPTED)
        elif c == mavlink2.MAV_CMD_DO_SET_MODE:
            key = (int(m.param2), int(m.param3) if int(m.param2) == 4 else 0)
            if not int(m.param1) & mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED or \
                    key not in PX4_MODES:
                self._text(f"mode {key} not available")
                self._ack(m, mavlink2.MAV_RESULT_DENIED)
            elif PX4_MODES[key] == "standby":
                self._text("standby: disarm instead")
                self._ack(m, mavlink2.MAV_RESULT_DENIED)
            elif not self.armed:
                self._text("arm first")
                self._ack(m, mavlink2.MAV_RESULT_TEMPORARILY_REJECTED)
            else:
                self.mode = key
                self._ack(m, mavlink2.MAV_RESULT_ACCEPTED)
        elif c == mavlink2.MAV_CMD_REQUEST_MESSAGE:
            ok = self._send_requested(int(m.param1))
            self._ack(m, mavlink2.MAV_RESULT_ACCEPTED if ok else mavlink2.MAV_RESULT_DENIED)
        else:
            self._ack(m, mavlink2.MAV_RESULT_UNSUPPORTED)

    # -------------------------------------------------------------- parameters
    def _wire(self, p: FakeParam) -> float:
        if p.type == mavlink2.MAV_PARAM_TYPE_REAL32 or not self.bytewise:
            return float(p.value)
        fmt = {mavlink2.MAV_PARAM_TYPE_INT32: "<i", mavlink2.MAV_PARAM_TYPE_UINT8: "<B"}[p.type]
        return struct.unpack("<f", struct.pack(fmt, int(p.value)).ljust(4, b"\0"))[0]

    def _unwire(self, v: float, ptype: int) -> float:
        if ptype == mavlink2.MAV_PARAM_TYPE_REAL32 or not self.bytewise:
            return float(v)
        fmt = {mavlink2.MAV_PARAM_TYPE_INT32: "<i", mavlink2.MAV_PARAM_TYPE_UINT8: "<B"}[ptype]
        raw = struct.pack("<f", v)[: struct.calcsize(fmt)]
        return struct.unpack(fmt, raw)[0]

    def _param_value(self, name: str, index: int) -> None:
        p = self.params[name]
        self.mav.param_value_send(name.encode("ascii"), self._wire(p), p.type, len(self.params),
                                  index)

    def _param(self, m: mavlink2.MAVLink_message) -> None:
        names = list(self.params)
        kind = m.get_type()
        if kind == "PARAM_REQUEST_LIST":
            for i, name in enumerate(names):
                if i in self.drop_param_indices:
                    continue
                self._param_value(name, i)
            self.drop_param_indices = set()
        elif kind == "PARAM_REQUEST_READ":
            if m.param_index >= 0:
                if m.param_index < len(names):
                    self._param_value(names[m.param_index], m.param_index)
            elif m.param_id in self.params:
                self._param_value(m.param_id, names.index(m.param_id))
        elif kind == "PARAM_SET" and m.param_id in self.params:
            p = self.params[m.param_id]
            v = self._unwire(m.param_value, m.param_type)
            if m.param_type != p.type:
                self._text(f"{m.param_id}: wrong type {m.param_type}")
            elif p.lo <= v <= p.hi:
                p.value = v
            else:
                self._text(f"{m.param_id}: {v} out of range [{p.lo}, {p.hi}]")
            self._param_value(m.param_id, names.index(m.param_id))

    # ----------------------------------------------------------------- mission
    def _mack(self, m: mavlink2.MAVLink_message, result: int) -> None:
        self.mav.mission_ack_send(m.get_srcSystem(), m.get_srcComponent(), result,
                                  getattr(m, "mission_type", 0))

    def _request_item(self) -> None:
        up = self._up
        self.mav.mission_request_int_send(up["sys"], up["comp"], up["next"], 0)
        up["resend"] = time.monotonic() + REQUEST_RESEND_S

    def _mission(self, m: mavlink2.MAVLink_message) -> None:
        kind = m.get_type()
        if kind == "MISSION_ACK":
            return  # the end of a download
        if int(getattr(m, "mission_type", 0)) != 0:
            self._mack(m, mavlink2.MAV_MISSION_UNSUPPORTED)
            return
        if kind == "MISSION_COUNT" and self.drop_mission_counts > 0:
            self.drop_mission_counts -= 1
            return
        if kind == "MISSION_ITEM_INT" and self.drop_mission_items > 0:
            self.drop_mission_items -= 1
            return
        if kind == "MISSION_COUNT":
            if m.count == 0:
                self.mission = []
                self._up = None
                self._mack(m, mavlink2.MAV_MISSION_ACCEPTED)
                return
            self._up = {"n": m.count, "next": 0, "items": [], "sys": m.get_srcSystem(),
                        "comp": m.get_srcComponent()}
            self._request_item()
        elif kind == "MISSION_ITEM_INT":
            up = self._up
            if up is None or m.seq != up["next"]:
                return  # not the item asked for: our re-request will follow
            up["items"].append(m)
            up["next"] += 1
            if up["next"] < up["n"]:
                self._request_item()
                return
            self._up = None
            if self.reject_mission:
                self._text(self.reject_mission)
                self._mack(m, mavlink2.MAV_MISSION_INVALID)
            else:
                self.mission = up["items"]
                self._mack(m, mavlink2.MAV_MISSION_ACCEPTED)
        elif kind == "MISSION_REQUEST_LIST":
            self.mav.mission_count_send(m.get_srcSystem(), m.get_srcComponent(),
                                        len(self.mission), 0)
        elif kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            if m.seq >= len(self.mission):
                self._mack(m, mavlink2.MAV_MISSION_INVALID_SEQUENCE)
                return
            it = self.mission[m.seq]
            self.mav.mission_item_int_send(m.get_srcSystem(), m.get_srcComponent(), it.seq,
                                           it.frame, it.command, it.current, it.autocontinue,
                                           it.param1, it.param2, it.param3, it.param4, it.x,
                                           it.y, it.z, 0)
        elif kind == "MISSION_CLEAR_ALL":
            self.mission = []
            self._mack(m, mavlink2.MAV_MISSION_ACCEPTED)
