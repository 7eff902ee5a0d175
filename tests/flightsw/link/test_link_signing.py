"""MAVLink 2 signing on the vehicle, against pymavlink's own signing as the ground station.

pymavlink (``mavutil.setup_signing``, ``MAVLink.signing``) is the independent
implementation: it signs the station's frames and, holding the key with no
unsigned callback, drops every vehicle frame that is not correctly signed,
so a message the station receives is a verified signature of ours.
"""

from __future__ import annotations

import copy
import dataclasses
import socket
import threading
import time
from pathlib import Path
from types import SimpleNamespace

import pytest
import yaml
from pymavlink.dialects.v20 import common as M

from flightsw.guidance import Mission
from flightsw.launch import UsageError
from flightsw.link.port import FakeVehicle
from flightsw.link.runner import check_link_arguments
from flightsw.link.service import LinkService, load_link_config
from flightsw.link.signing import (
    SIGNING_EPOCH_UNIX_S,
    KeyFileError,
    frame_signature,
    read_key_file,
    timestamp_of,
)
from src_common.config import ConfigError, config_dir
from src_common.mission_items import Home, mission_to_items

KEY = bytes.fromhex("00112233445566778899aabbccddeeff" * 2)
WRONG = bytes(32)
HOLD = yaml.safe_load((config_dir() / "missions" / "thesis_hold.yaml").read_text())


@pytest.fixture
def keyfile(tmp_path):
    p = tmp_path / "link.key"
    p.write_text(KEY.hex() + "\n")
    return p


class Vehicle(FakeVehicle):
    """The fake vehicle with a real mission (guidance validates an upload)."""

    def __init__(self):
        super().__init__(sysid=1, auto_complete=True)
        self._mission = copy.deepcopy(HOLD)
        self.rec["leg"] = -1
        self.set_state(alt=1000.0, airspeed=100.0)

    def validate_mission(self, data):
        try:
            Mission.from_dict(data)
        except ConfigError as e:
            return str(e)
        return ""

    def _apply(self, t, a):
        if t.kind == "load_mission":
            self._mission = a["data"]
        super()._apply(t, a)


class Rig:
    """A signing LinkService polled on HAL time = wall time since start (this thread)."""

    def __init__(self, keyfile: Path, **over):
        cfg = dataclasses.replace(load_link_config(signing_key=keyfile), bind_host="127.0.0.1",
                                  bind_port=0, endpoints=(), **over)
        self.v = Vehicle()
        self.epoch = time.time()
        self.svc = LinkService(self.v, cfg, 0.0, signing_epoch_unix_s=self.epoch)
        self.t = 0.0
        self.stations: list = []

    @property
    def addr(self):
        return ("127.0.0.1", self.svc.address[1])

    def station(self, key: bytes | None, compid: int = 190, link_id: int = 0):
        c = Station(self.addr, key, compid, link_id)
        c.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        self.stations.append(c)
        return c

    def step(self, n: int = 3, dt: float = 0.02) -> None:
        for _ in range(n):
            time.sleep(0.001)
            self.svc.poll(self.t)
            self.t += dt

    def close(self):
        self.svc.close()
        for c in self.stations:
            c.close()


class Station:
    """A ground station: pymavlink's MAVLink 2 encoder and parser over a UDP socket,
    signing as ``mavutil.mavfile.setup_signing`` sets it up (timestamp: now)."""

    def __init__(self, vehicle, key: bytes | None, compid: int, link_id: int):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.vehicle = vehicle
        self.mav = M.MAVLink(self, srcSystem=255, srcComponent=compid)
        if key is not None:
            self.mav.signing.secret_key = key
            self.mav.signing.sign_outgoing = True
            self.mav.signing.link_id = link_id
            self.mav.signing.timestamp = timestamp_of(time.time())
        self.rejected = 0

    def write(self, buf: bytes) -> None:
        self.sock.sendto(bytes(buf), self.vehicle)

    def recv(self) -> list:
        """Every message received so far (a parser per datagram, one signing state;
        with a key, pymavlink drops what is unsigned or badly signed)."""
        out = []
        while True:
            try:
                data = self.sock.recv(65535)
            except BlockingIOError:
                return out
            p = M.MAVLink(None)
            p.signing = self.mav.signing
            try:
                out += p.parse_buffer(data) or []
            except M.MAVError:
                self.rejected += 1

    def close(self) -> None:
        self.sock.close()


def drain(c: Station) -> list:
    return c.recv()


@pytest.fixture
def rig(keyfile):
    r = Rig(keyfile)
    yield r
    r.close()


def stats(r):
    return r.svc.stats()


# ----------------------------------------------------------------------------- key and config
def test_key_file_errors_name_the_file_and_what_was_expected(tmp_path, keyfile):
    assert read_key_file(keyfile) == KEY
    cases = {"short": "abcd", "nothex": "zz" * 32, "long": "00" * 33}
    for name, text in cases.items():
        (tmp_path / name).write_text(text)
    (tmp_path / "binary").write_bytes(b"\xff\xfe" * 32)
    for name, why in (("short", "4 characters"), ("nothex", "not hexadecimal"),
                      ("long", "66 characters"), ("binary", "not a text file"),
                      ("missing", "no such file")):
        with pytest.raises(KeyFileError) as e:
            read_key_file(tmp_path / name)
        msg = str(e.value)
        assert str(tmp_path / name) in msg and why in msg
        assert "expected 64 hexadecimal characters, a 32-byte key" in msg
        assert "\n" not in msg


def test_config_key_file_relative_to_the_config_and_its_errors(tmp_path):
    data = yaml.safe_load((config_dir() / "link.yaml").read_text())
    (tmp_path / "keys").mkdir()
    (tmp_path / "keys" / "k.hex").write_text(KEY.hex())
    data["link"]["signing"]["key_file"] = "keys/k.hex"
    cfg_path = tmp_path / "link.yaml"
    cfg_path.write_text(yaml.safe_dump(data))
    cfg = load_link_config(cfg_path)
    assert cfg.signing.enabled and cfg.signing.key == KEY
    assert cfg.signing.key_file == str(tmp_path / "keys" / "k.hex")
    # the shipped config: signing off
    assert not load_link_config().signing.enabled
    # a bad key file named by the config: the config file, its key and the key file
    data["link"]["signing"]["key_file"] = "keys/none.hex"
    cfg_path.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError) as e:
        load_link_config(cfg_path)
    assert e.value.key == "link.signing.key_file"
    assert str(cfg_path) in str(e.value) and "none.hex: no such file" in str(e.value)
    # only HEARTBEAT and RADIO_STATUS may be accepted unsigned
    data["link"]["signing"]["key_file"] = None
    data["link"]["signing"]["allow_unsigned"] = ["HEARTBEAT", "COMMAND_LONG"]
    cfg_path.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError, match=r"link.signing.allow_unsigned.*COMMAND_LONG"):
        load_link_config(cfg_path)
    data["link"]["signing"]["allow_unsigned"] = ["HEARTBEET"]
    cfg_path.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError, match="not a MAVLink message name"):
        load_link_config(cfg_path)


def test_launcher_signing_key_argument(tmp_path, keyfile):
    a = SimpleNamespace(link_port=0, gcs=None, signing_key=str(keyfile))
    assert check_link_arguments(a).signing.key == KEY
    assert check_link_arguments(SimpleNamespace(link_port=0, gcs=None),
                                signing_key=str(keyfile)).signing.key == KEY
    assert not check_link_arguments(SimpleNamespace(link_port=0, gcs=None)).signing.enabled
    bad = tmp_path / "bad.key"
    bad.write_text("12345")
    with pytest.raises(UsageError) as e:
        check_link_arguments(SimpleNamespace(link_port=0, gcs=None, signing_key=str(bad)))
    assert str(e.value).startswith(f"--signing-key {bad}: 5 characters, expected 64")


# ----------------------------------------------------------------------------- outgoing
def test_every_frame_is_signed_with_a_timestamp_from_hal_time(rig):
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.settimeout(1.0)
    rig.svc.transport.endpoints.append(s.getsockname())
    rig.svc.transport._rebuild_dests()
    rig.t = 5.0
    rig.step(1)
    frames = []
    s.settimeout(0.2)
    try:
        while True:
            frames.append(s.recv(512))
    except TimeoutError:
        pass
    s.close()
    assert len(frames) >= 5  # the streams due at the first poll
    expect = timestamp_of(rig.epoch + 5.0)
    ts = []
    for f in frames:
        assert f[0] == 0xFD and f[2] & M.MAVLINK_IFLAG_SIGNED
        assert f[-13] == 0  # link id
        assert frame_signature(KEY, f[:-6]) == f[-6:]  # the spec's sha256 over key + frame
        ts.append(int.from_bytes(f[-12:-6], "little"))
    # 10 us units since 2015: the wall clock at t0 plus 5 s of HAL time, one more per frame
    assert ts == list(range(expect, expect + len(frames)))
    assert abs(ts[0] / 1e5 + SIGNING_EPOCH_UNIX_S - (rig.epoch + 5.0)) < 1e-4


# ----------------------------------------------------------------------------- a signed GCS
def test_signed_station_can_do_everything(rig):
    gcs = rig.station(KEY)
    rig.step(5)
    got = drain(gcs)
    assert "HEARTBEAT" in [m.get_type() for m in got]  # pymavlink verified our signatures
    assert all(m._signed for m in got)
    assert rig.svc.last_gcs_heartbeat_t == 0.0
    assert [p.sysid for p in rig.svc.transport.peers.values()] == [255]
    # arm
    gcs.mav.command_long_send(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    rig.step(3)
    acks = [m for m in drain(gcs) if m.get_type() == "COMMAND_ACK"]
    assert [(a.command, a.result) for a in acks] == [(400, M.MAV_RESULT_ACCEPTED)]
    assert bool(rig.v.rec["armed"])
    # a parameter write
    gcs.mav.param_set_send(1, 1, b"NAV_STALE_S", 0.05, M.MAV_PARAM_TYPE_REAL32)
    rig.step(3)
    assert ("set_param", {"name": "NAV_STALE_S", "value": 0.05}) in rig.v.requests
    assert "PARAM_VALUE" in [m.get_type() for m in drain(gcs)]
    # a mission upload
    cfg = rig.svc.cfg
    items = mission_to_items(HOLD, Home(cfg.home_lat_deg, cfg.home_lon_deg, cfg.home_alt_m))
    gcs.mav.mission_count_send(1, 1, len(items), 0)
    ack = None
    for _ in range(200):
        rig.step(1)
        for m in drain(gcs):
            if m.get_type() == "MISSION_REQUEST_INT":
                it = items[m.seq]
                gcs.mav.mission_item_int_send(1, 1, it.seq, it.frame, it.command, it.current,
                                              it.autocontinue, it.param1, it.param2, it.param3,
                                              it.param4, it.x, it.y, it.z, 0)
            elif m.get_type() == "MISSION_ACK":
                ack = m
        if ack is not None:
            break
    assert ack is not None and ack.type == M.MAV_MISSION_ACCEPTED
    st = stats(rig)
    assert st["rx_unsigned"] == st["rx_bad_signature"] == st["rx_replayed"] == 0
    assert st["rx_msgs"] >= len(items) + 3


def test_unsigned_and_wrongly_signed_stations_are_refused_and_counted(rig):
    plain = rig.station(None, compid=190)
    wrong = rig.station(WRONG, compid=191)
    rig.step(3)
    for c in (plain, wrong):
        c.mav.command_long_send(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
        c.mav.param_set_send(1, 1, b"NAV_STALE_S", 0.05, M.MAV_PARAM_TYPE_REAL32)
        c.mav.mission_count_send(1, 1, 3, 0)
    rig.step(5)
    assert rig.v.requests == [] and not bool(rig.v.rec["armed"])
    st = stats(rig)
    assert st["rx_unsigned"] == 3  # the plain station's three writes
    assert st["rx_bad_signature"] == 4  # the wrong key's heartbeat and three writes
    assert st["rx_unsigned_allowed"] == 1  # the plain station's HEARTBEAT
    assert st["cmd_commands"] == 0 and st["rx_msgs"] == 1
    # the unsigned heartbeat is no ground station: not a peer, no proof of life
    assert rig.svc.transport.peers == {}
    assert rig.svc.last_gcs_heartbeat_t == float("-inf")
    assert st["unsigned_heartbeats"] == 1
    # the wrong key hears nothing it accepts (pymavlink drops our frames as badly signed)
    assert drain(wrong) == []
    # and the refusals are in the telemetry a signed station reads
    ok = rig.station(KEY, compid=192)
    for _ in range(60):
        rig.step(1)
    rows = {m.name: m.value for m in drain(ok) if m.get_type() == "NAMED_VALUE_INT"}
    assert rows["LNK_UNSIGN"] == 3 and rows["LNK_BADSIG"] == 4
    sys_status = [m for m in drain(ok) if m.get_type() == "SYS_STATUS"]
    assert all(m.errors_comm >= 7 for m in sys_status)


def _signed_frame(key: bytes, ts: int, compid: int = 190, link_id: int = 0) -> bytes:
    mav = M.MAVLink(None, srcSystem=255, srcComponent=compid)
    mav.signing.secret_key = key
    mav.signing.sign_outgoing = True
    mav.signing.link_id = link_id
    mav.signing.timestamp = ts
    return mav.command_long_encode(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0,
                                   0).pack(mav)


def test_replayed_and_old_frames_are_refused(rig):
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    now = timestamp_of(time.time())
    arm = _signed_frame(KEY, now + 1000)
    s.sendto(arm, rig.addr)
    rig.step(1)
    assert stats(rig)["cmd_commands"] == 1 and rig.v.requests[-1][0] == "arm"
    # the same frame again (a recorded command replayed): refused
    s.sendto(arm, rig.addr)
    rig.step(1)
    st = stats(rig)
    assert st["rx_replayed"] == 1 and st["cmd_commands"] == 1
    # an older one of the same stream: refused too
    s.sendto(_signed_frame(KEY, now + 999), rig.addr)
    rig.step(1)
    assert stats(rig)["rx_replayed"] == 2
    # a new stream (another component) two minutes behind our timestamp: too old
    s.sendto(_signed_frame(KEY, now - 120 * 100_000, compid=191), rig.addr)
    rig.step(1)
    assert stats(rig)["rx_old_timestamp"] == 1
    # ... within the window (30 s behind): accepted, and then only newer ones
    s.sendto(_signed_frame(KEY, now - 30 * 100_000, compid=191), rig.addr)
    rig.step(1)
    assert stats(rig)["cmd_commands"] == 2
    # another link id is another stream (the spec's key: link id, system, component)
    s.sendto(_signed_frame(KEY, now + 500, link_id=3), rig.addr)
    rig.step(1)
    assert stats(rig)["cmd_commands"] == 3
    s.close()


def test_a_forged_future_timestamp_does_not_lock_the_station_out(rig):
    """pymavlink's own check stores a stream's timestamp before checking the
    signature: one forged frame from the future shuts the real station out.
    Ours moves a stream only on a correct signature."""
    now = timestamp_of(time.time())
    forged = _signed_frame(WRONG, now + 10**12)
    real = _signed_frame(KEY, now + 10)
    p = M.MAVLink(None)
    p.signing.secret_key = KEY
    with pytest.raises(M.MAVError):
        p.decode(bytearray(forged))
    with pytest.raises(M.MAVError, match="signature"):
        p.decode(bytearray(real))  # pymavlink: the real station is now "replaying"
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.sendto(forged, rig.addr)
    rig.step(1)
    s.sendto(real, rig.addr)
    rig.step(1)
    s.close()
    st = stats(rig)
    assert st["rx_bad_signature"] == 1 and st["rx_replayed"] == 0
    assert st["cmd_commands"] == 1 and rig.v.requests[-1][0] == "arm"


def test_gcs_tools_signs_as_the_vehicle_expects(rig, keyfile):
    """The ground tools' link (gcs_tools --signing-key) against the signing vehicle."""
    from gcs_tools.link import Address, Link, LinkError, load_signing_key

    stop = threading.Event()

    def run():
        t0 = time.monotonic()
        while not stop.is_set():
            rig.svc.poll(time.monotonic() - t0)
            time.sleep(0.005)

    th = threading.Thread(target=run, daemon=True)
    th.start()
    try:
        addr = Address("udpout", "127.0.0.1", rig.addr[1])
        with Link(addr, signing_key=load_signing_key(str(keyfile))) as link:
            hb = link.connect(3.0)
            assert hb.get_srcSystem() == 1 and hb._signed
            link.send(link.mav.command_long_encode(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1,
                                                   0, 0, 0, 0, 0, 0))
            ack = link.wait(lambda m: m.command == 400, 3.0, ("COMMAND_ACK",))
            assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
        # a wrong key: the vehicle takes the station for no ground station (no peer),
        # so it sends it nothing, and gcs_tools says so
        with Link(addr, signing_key=WRONG) as link:
            with pytest.raises(LinkError, match="nothing heard: a signing vehicle ignores"):
                link.connect(1.0)
    finally:
        stop.set()
        th.join(2.0)
    assert stats(rig)["rx_bad_signature"] >= 1


def test_the_runner_reads_the_wall_clock_once_for_the_signing_epoch(keyfile):
    from flightsw.link.runner import LinkRunner

    class Hal:
        lockstep = True

        def time_s(self):
            return 123.0  # HAL time at start: not the wall clock

    cfg = dataclasses.replace(check_link_arguments(SimpleNamespace(link_port=0, gcs=None),
                                                   signing_key=str(keyfile)),
                              bind_host="127.0.0.1", endpoints=())
    before = time.time()
    r = LinkRunner(SimpleNamespace(attach_link=lambda sysid: Vehicle()), Hal(), cfg)
    after = time.time()
    try:
        sg = r.service.signer
        assert sg is not None and sg.t0 == 123.0
        assert timestamp_of(before) <= sg.timestamp <= timestamp_of(after)
        sg.clock(123.0 + 2.5)  # 2.5 s of HAL time later: 2.5 s more
        assert timestamp_of(before + 2.5) <= sg.timestamp <= timestamp_of(after + 2.5)
    finally:
        r.close()


def test_rebase_follows_the_wall_clock_and_never_goes_back(keyfile):
    """Lockstep: the glue re-bases the signing clock on the wall clock, so a
    station that connects late is not refused as a stream too old."""
    from flightsw.link.signing import Signer

    cfg = check_link_arguments(SimpleNamespace(link_port=0, gcs=None),
                               signing_key=str(keyfile)).signing
    s = Signer(cfg, t0=0.0, epoch_unix_s=SIGNING_EPOCH_UNIX_S + 1000.0)
    s.clock(80.0)  # 80 s of simulated time
    assert s.timestamp == timestamp_of(SIGNING_EPOCH_UNIX_S + 1080.0)
    s.rebase(80.0, SIGNING_EPOCH_UNIX_S + 1010.0)  # only 10 s of wall time went by
    s.clock(81.0)
    assert s.timestamp == timestamp_of(SIGNING_EPOCH_UNIX_S + 1080.0)  # never back
    s.clock(200.0)
    assert s.timestamp == timestamp_of(SIGNING_EPOCH_UNIX_S + 1130.0)
