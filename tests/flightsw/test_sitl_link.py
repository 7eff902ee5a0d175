"""The ground link end to end: a pymavlink client against ``python -m flightsw sitl``.

The real launcher, simulator process and flight software, in lockstep; the
client is pymavlink's MAVLink 2 codec on a UDP socket of the test's (each
datagram parsed on its own). One session does what a ground station does:
parameters, a mission up and down, arm, start, watch the mission advance,
change altitude, a refused disarm; and what a hostile or confused one does:
an unknown command, a command for another system, an invalid mission, junk.
"""

from __future__ import annotations

import json
import math
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as M

from flightsw.flightlog.reader import read_log
from src_common.config import load_yaml, resolve_config
from src_common.mission_items import Home, mission_to_items

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[2]
GCS_SYSID = 255
# PX4 custom_mode (main mode 4 AUTO in bits 16-23, sub mode in bits 24-31):
# AUTO.MISSION (4) and AUTO.LOITER (3), px4_custom_mode.h
PX4_MISSION = (4 << 16) | (4 << 24)
PX4_LOITER = (4 << 16) | (3 << 24)


class Client:
    """A minimal pymavlink ground station: one socket, every datagram parsed alone."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.port = self.sock.getsockname()[1]
        self.mav = M.MAVLink(None, srcSystem=GCS_SYSID, srcComponent=190)
        self.mav.robust_parsing = True
        self.vehicle: tuple[str, int] | None = None
        self.seen: list = []  # everything received, in order
        # a ground station beats its HEARTBEAT on its own clock; lockstep flies
        # several times faster than real time, so beat often enough that the
        # vehicle never sees a gap near its link_lost timeout by accident
        self.beating = True
        self.beat_period_s = 0.05
        self.last_beat = -1.0

    def recv(self, timeout: float = 0.2) -> list:
        out = []
        t_end = time.monotonic() + timeout
        while time.monotonic() < t_end:
            now = time.monotonic()
            if self.beating and self.vehicle is not None and now - self.last_beat > \
                    self.beat_period_s:
                self.heartbeat()
            try:
                data, addr = self.sock.recvfrom(65536)
            except TimeoutError:
                continue
            parser = M.MAVLink(None)
            parser.robust_parsing = True
            msgs = parser.parse_buffer(data) or []
            for m in msgs:
                if m.get_type() == "BAD_DATA":
                    continue
                if m.get_srcSystem() == 1 and m.get_srcComponent() == 1:
                    self.vehicle = addr
                out.append(m)
            if out:
                break
        self.seen.extend(out)
        return out

    def wait(self, mtype: str, timeout: float = 10.0, cond=lambda m: True):
        t_end = time.monotonic() + timeout
        while time.monotonic() < t_end:
            for m in self.recv(0.1):
                if m.get_type() == mtype and cond(m):
                    return m
        raise AssertionError(f"no {mtype} within {timeout} s")

    def send(self, msg) -> None:
        assert self.vehicle is not None
        self.sock.sendto(msg.pack(self.mav), self.vehicle)

    def raw(self, data: bytes) -> None:
        self.sock.sendto(data, self.vehicle)

    def command(self, cmd: int, *p: float, target: int = 1, timeout: float = 5.0):
        params = list(p) + [0.0] * (7 - len(p))
        self.send(M.MAVLink_command_long_message(target, 1, cmd, 0, *params))
        return self.wait("COMMAND_ACK", timeout, lambda m: m.command == cmd)

    def heartbeat(self) -> None:
        self.last_beat = time.monotonic()
        self.send(M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID,
                                              0, 0, M.MAV_STATE_ACTIVE, 3))

    def close(self) -> None:
        self.sock.close()


@pytest.fixture(scope="module")
def sitl(tmp_path_factory):
    out = tmp_path_factory.mktemp("sitl_link")
    client = Client()
    cmd = [sys.executable, "-m", "flightsw", "sitl", "--lockstep", "--no-plots",
           "--duration", "4000", "--progress", "0", "--out", str(out),
           "--link-port", "0", "--gcs", f"127.0.0.1:{client.port}"]
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        hb = client.wait("HEARTBEAT", timeout=240.0)
        client.heartbeat()
        yield proc, client, hb, out
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=60)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        client.close()


def _home(client: Client) -> Home:
    client.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_HOME_POSITION)
    h = client.wait("HOME_POSITION")
    return Home(h.latitude * 1e-7, h.longitude * 1e-7, h.altitude * 1e-3)


def _upload(client: Client, items) -> object:
    n = len(items)
    client.send(M.MAVLink_mission_count_message(1, 1, n, M.MAV_MISSION_TYPE_MISSION))
    t_end = time.monotonic() + 20.0
    while time.monotonic() < t_end:
        for m in client.recv(0.1):
            if m.get_type() in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
                it = items[m.seq]
                client.send(M.MAVLink_mission_item_int_message(
                    1, 1, it.seq, it.frame, it.command, it.current, it.autocontinue,
                    it.param1, it.param2, it.param3, it.param4, it.x, it.y, it.z,
                    M.MAV_MISSION_TYPE_MISSION))
            elif m.get_type() == "MISSION_ACK":
                return m
    raise AssertionError("no MISSION_ACK to the upload")


def _download(client: Client) -> list:
    client.send(M.MAVLink_mission_request_list_message(1, 1, M.MAV_MISSION_TYPE_MISSION))
    n = client.wait("MISSION_COUNT").count
    got = []
    for seq in range(n):
        client.send(M.MAVLink_mission_request_int_message(1, 1, seq,
                                                          M.MAV_MISSION_TYPE_MISSION))
        got.append(client.wait("MISSION_ITEM_INT", cond=lambda m, s=seq: m.seq == s))
    client.send(M.MAVLink_mission_ack_message(1, 1, M.MAV_MISSION_ACCEPTED,
                                              M.MAV_MISSION_TYPE_MISSION))
    return got


def _fields(m) -> tuple:
    """An item's fields as MISSION_ITEM_INT carries them (params and z as float32)."""
    f32 = [float(np.float32(v)) for v in (m.param1, m.param2, m.param3, m.param4, m.z)]
    return (m.seq, m.frame, m.command, m.autocontinue, *f32[:4], m.x, m.y, f32[4])


def test_a_ground_station_session(sitl):
    proc, c, hb, out = sitl
    # identity: the autopilot, component 1, a fixed wing with PX4's mode layout
    assert hb.get_srcSystem() == 1 and hb.get_srcComponent() == 1
    assert hb.type == M.MAV_TYPE_FIXED_WING and hb.autopilot == M.MAV_AUTOPILOT_PX4

    # the whole parameter table, every index once
    c.send(M.MAVLink_param_request_list_message(1, 1))
    first = c.wait("PARAM_VALUE")
    params = {first.param_index: first}
    t_end = time.monotonic() + 10.0
    while len(params) < first.param_count and time.monotonic() < t_end:
        for m in c.recv(0.1):
            if m.get_type() == "PARAM_VALUE":
                params[m.param_index] = m
    assert sorted(params) == list(range(first.param_count))
    names = {m.param_id: m for m in params.values()}
    # set one and read it back
    name = "NAV_TIMEOUT_S"
    assert name in names, sorted(names)
    c.send(M.MAVLink_param_set_message(1, 1, name.encode(), 0.3, M.MAV_PARAM_TYPE_REAL32))
    echo = c.wait("PARAM_VALUE", cond=lambda m: m.param_id == name)
    assert echo.param_value == pytest.approx(0.3, abs=1e-6)
    c.send(M.MAVLink_param_request_read_message(1, 1, name.encode(), -1))
    back = c.wait("PARAM_VALUE", cond=lambda m: m.param_id == name)
    assert back.param_value == pytest.approx(0.3, abs=1e-6)

    # the default mission up, and down identical
    home = _home(c)
    mission = load_yaml(resolve_config("default", "missions"))
    items = mission_to_items(mission, home)
    ack = _upload(c, items)
    assert ack.type == M.MAV_MISSION_ACCEPTED and ack.mission_type == M.MAV_MISSION_TYPE_MISSION
    down = _download(c)
    assert [_fields(m) for m in down] == [_fields(it) for it in items]

    # an invalid mission is rejected whole; the old one stays
    bad = dict(mission, start=dict(mission["start"], airspeed_m_s=700.0))
    ack = _upload(c, mission_to_items(bad, home))
    assert ack.type != M.MAV_MISSION_ACCEPTED
    assert [_fields(m) for m in _download(c)] == [_fields(it) for it in items]

    # arm (engages the autopilot; the launcher armed already), start the mission
    ack = c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    ack = c.command(M.MAV_CMD_MISSION_START, 0, 0)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    seqs = set()
    reached = []
    t_end = time.monotonic() + 120.0
    while time.monotonic() < t_end and not (len(seqs) >= 3 and reached):
        for m in c.recv(0.1):
            if m.get_type() == "MISSION_CURRENT":
                seqs.add(m.seq)
            elif m.get_type() == "MISSION_ITEM_REACHED":
                reached.append(m.seq)
    assert len(seqs) >= 3, seqs
    assert reached and reached == sorted(reached)

    # change altitude: a hold at the new altitude, and the aircraft follows
    alt0 = c.wait("GLOBAL_POSITION_INT").alt * 1e-3
    target = alt0 + 30.0
    ack = c.command(M.MAV_CMD_DO_CHANGE_ALTITUDE, target, M.MAV_FRAME_GLOBAL)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    reached_alt = c.wait("GLOBAL_POSITION_INT", timeout=120.0,
                         cond=lambda m: abs(m.alt * 1e-3 - target) < 0.5)
    assert reached_alt is not None
    # out of the envelope: denied, with the reason said
    ack = c.command(M.MAV_CMD_DO_CHANGE_ALTITUDE, 30000.0, M.MAV_FRAME_GLOBAL)
    assert ack.result == M.MAV_RESULT_DENIED

    # a plain disarm in the air is refused, with a reason
    ack = c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0)
    assert ack.result != M.MAV_RESULT_ACCEPTED
    text = c.wait("STATUSTEXT", cond=lambda m: "air" in m.text)
    assert text.severity <= M.MAV_SEVERITY_WARNING

    # unknown command: UNSUPPORTED; another system's command: no answer
    assert c.command(31999).result == M.MAV_RESULT_UNSUPPORTED
    c.send(M.MAVLink_command_long_message(42, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                          0, 21196, 0, 0, 0, 0, 0))
    with pytest.raises(AssertionError):
        c.wait("COMMAND_ACK", timeout=1.0,
               cond=lambda m: m.command == M.MAV_CMD_COMPONENT_ARM_DISARM)

    # junk and a truncated frame: the link and the flight go on
    good = M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, 8, 0, 0, 4, 3).pack(c.mav)
    for k in range(200):
        c.raw(os.urandom(1 + k % 280))
    c.raw(good[:-5])
    c.raw(good)
    n0 = sum(1 for m in c.seen if m.get_type() == "HEARTBEAT")
    c.wait("HEARTBEAT", timeout=10.0)
    assert sum(1 for m in c.seen if m.get_type() == "HEARTBEAT") > n0
    assert c.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION).result \
        == M.MAV_RESULT_ACCEPTED
    av = c.wait("AUTOPILOT_VERSION")
    assert av.capabilities & M.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    assert av.capabilities & M.MAV_PROTOCOL_CAPABILITY_MAVLINK2

    # the ground link cut while flying the mission: the configured action
    # (hold) once no heartbeat came for the timeout (in lockstep on the
    # station's clock, flightsw.vehicle_port.HeartbeatAge); heard again, cleared
    fs = load_yaml(ROOT / "config" / "vehicle.yaml")["failsafe"]["link_lost"]
    assert fs["action"] == "hold"
    ack = c.command(M.MAV_CMD_MISSION_START, 0, 0)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    c.wait("HEARTBEAT", cond=lambda m: m.get_srcSystem() == 1 and m.custom_mode == PX4_MISSION)
    c.beating = False
    t_cut = c.last_beat
    lost = c.wait("STATUSTEXT", timeout=fs["timeout_s"] + 10.0,
                  cond=lambda m: "failsafe link_lost set" in m.text)
    t_lost = time.monotonic()
    assert lost.severity == M.MAV_SEVERITY_CRITICAL
    assert fs["timeout_s"] < t_lost - t_cut < fs["timeout_s"] + 1.5
    c.wait("HEARTBEAT", cond=lambda m: m.get_srcSystem() == 1 and m.custom_mode == PX4_LOITER)
    c.beating = True
    c.wait("STATUSTEXT", timeout=fs["clear_s"] + 10.0,
           cond=lambda m: "failsafe link_lost cleared" in m.text)

    # SIGTERM: a clean stop, the summary written with the link's counters
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=60) == 143
    summary = json.loads((out / "summary.json").read_text())
    assert summary["final_mode"] == "hold"
    link = summary["link"]
    # the junk was seen and counted, the good frames read
    assert link["rx_truncated"] + link["rx_bad_crc"] > 0 and link["rx_junk_bytes"] > 0
    assert link["ignored_target"] >= 1 and link["cmd_unsupported"] >= 1
    assert summary["executive"]["slips"] == 0
    assert math.isfinite(summary["max_alt_error_m"])
    # the link loss in the flight log: mission -> hold on the tick it was set
    log = read_log(out)
    r = log.records
    flagged = np.nonzero(r["failsafe_flags"] & 1)[0]
    assert flagged.size and np.all(np.diff(flagged) == 1)  # one episode
    k = flagged[0]
    assert r["mode"][k - 1] == 1 and r["mode"][k] == 2 and r["failsafe"][k] == 1
    assert r["failsafe"][flagged[-1] + 1] == 0
    # and `flightsw log` lists the two transitions
    from flightsw.flightlog.cli import summarise

    fs = summarise(log)["failsafe"]
    assert fs == [[r["t"][k], ["link_lost"]], [r["t"][flagged[-1] + 1], []]]
