"""Failure injection in SITL: MAVLink 2 signing on the vehicle, a signed and an unsigned station.

``python -m flightsw sitl --signing-key FILE`` (lockstep, its link on a free
port). A station signing with the key (pymavlink's own signing, timestamps
from its wall clock as ``mavutil``'s ``setup_signing`` sets them) is
answered; the same commands, a parameter write and a mission upload unsigned,
or signed with another key, get no effect and are counted. Every frame the
vehicle sends is signed.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as M

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[2]
KEY = bytes(range(32))
#: the MAVLink signing epoch, 1 Jan 2015 (mavlink.io, "Message signing")
EPOCH = 1420070400


class Station:
    """A pymavlink ground station on its own socket; each datagram parsed alone."""

    def __init__(self, sysid: int, key: bytes | None):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.port = self.sock.getsockname()[1]
        self.mav = M.MAVLink(None, srcSystem=sysid, srcComponent=190)
        if key is not None:
            self.mav.signing.secret_key = key
            self.mav.signing.sign_outgoing = True
            self.mav.signing.link_id = 1
            self.mav.signing.timestamp = int((time.time() - EPOCH) * 1e5)
        self.vehicle: tuple[str, int] | None = None
        self.raw_frames: list[bytes] = []
        self.inbox: list = []
        self.last_beat = 0.0

    def recv(self, timeout: float = 0.1) -> list:
        out = []
        t_end = time.monotonic() + timeout
        while time.monotonic() < t_end:
            if self.vehicle is not None and time.monotonic() - self.last_beat > 0.05:
                self.send(M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID,
                                                      0, 0, M.MAV_STATE_ACTIVE, 3))
                self.last_beat = time.monotonic()
            try:
                data, addr = self.sock.recvfrom(65536)
            except TimeoutError:
                continue
            parser = M.MAVLink(None)
            parser.robust_parsing = True
            for m in parser.parse_buffer(data) or []:
                if m.get_type() == "BAD_DATA":
                    continue
                if m.get_srcSystem() == 1 and m.get_srcComponent() == 1:
                    self.vehicle = addr
                    self.raw_frames.append(m.get_msgbuf())
                out.append(m)
        return out

    def wait(self, mtype: str, timeout: float, cond=lambda m: True):
        """The first matching message received since the last wait took one (or None)."""
        t_end = time.monotonic() + timeout
        while True:
            for i, m in enumerate(self.inbox):
                if m.get_type() == mtype and cond(m):
                    del self.inbox[:i + 1]
                    return m
            if time.monotonic() >= t_end:
                return None
            self.inbox.extend(self.recv(0.1))

    def send(self, msg) -> None:
        self.sock.sendto(msg.pack(self.mav), self.vehicle)

    def close(self) -> None:
        self.sock.close()


def test_signed_station_commands_the_vehicle_unsigned_and_wrong_key_do_not(tmp_path):
    key_file = tmp_path / "key.hex"
    key_file.write_text(KEY.hex() + "\n")
    good = Station(255, KEY)
    unsigned = Station(254, None)
    wrong = Station(253, bytes(32))
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "flightsw", "sitl", "--lockstep", "--no-plots",
           "--duration", "4000", "--progress", "0", "--out", str(out), "--link-port", "0",
           "--signing-key", str(key_file)]
    for s in (good, unsigned, wrong):
        cmd += ["--gcs", f"127.0.0.1:{s.port}"]
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)
    try:
        for s in (good, unsigned, wrong):
            assert s.wait("HEARTBEAT", 240.0) is not None
        # every frame from the vehicle is signed (incompat flag 1, 13-byte block)
        assert good.raw_frames and all(f[2] & M.MAVLINK_IFLAG_SIGNED for f in good.raw_frames)
        req = (M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        for s in (unsigned, wrong):
            s.send(M.MAVLink_command_long_message(1, 1, req[0], 0, req[1], 0, 0, 0, 0, 0, 0))
            s.send(M.MAVLink_param_set_message(1, 1, b"NAV_TIMEOUT_S", 0.2,
                                               M.MAV_PARAM_TYPE_REAL32))
            s.send(M.MAVLink_mission_count_message(1, 1, 3, M.MAV_MISSION_TYPE_MISSION))
            assert s.wait("COMMAND_ACK", 2.0) is None
            assert s.wait("PARAM_VALUE", 1.0, lambda m: m.param_id == "NAV_TIMEOUT_S") is None
            assert s.wait("MISSION_REQUEST_INT", 1.0) is None
        # the signed station: answered, its parameter write taken. First read
        # what queued while it was not listening: lockstep streams at 8x real
        # time fill a socket's buffer in a second, and a full buffer drops the
        # next datagram (the ACK) in the kernel
        good.recv(1.0)
        good.inbox.clear()
        good.send(M.MAVLink_command_long_message(1, 1, req[0], 0, req[1], 0, 0, 0, 0, 0, 0))
        ack = good.wait("COMMAND_ACK", 10.0, lambda m: m.command == req[0])
        assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
        assert good.wait("AUTOPILOT_VERSION", 10.0) is not None
        good.send(M.MAVLink_param_set_message(1, 1, b"NAV_TIMEOUT_S", 0.2,
                                              M.MAV_PARAM_TYPE_REAL32))
        echo = good.wait("PARAM_VALUE", 10.0, lambda m: m.param_id == "NAV_TIMEOUT_S")
        assert echo is not None and echo.param_value == pytest.approx(0.2, abs=1e-6)
        # and the signed station can change the mode (hold: PX4 AUTO.LOITER)
        good.send(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, 4, 3,
                                                 0, 0, 0, 0))
        ack = good.wait("COMMAND_ACK", 10.0, lambda m: m.command == M.MAV_CMD_DO_SET_MODE)
        assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=60) == 143
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        for s in (good, unsigned, wrong):
            s.close()
    summary = json.loads((out / "summary.json").read_text())
    link = summary["link"]
    assert link["rx_unsigned"] >= 3 and link["rx_bad_signature"] >= 3
    # the two commands the signed station sent are the only ones that got through
    assert link["cmd_commands"] == 2
    assert summary["final_mode"] == "hold"
    assert "Traceback" not in proc.stderr.read()
