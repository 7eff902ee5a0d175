"""``flightsw run --dry-run`` and ``flightsw preflight`` against a fake I2C bus, a fake
PWM sysfs tree, a faked INS stream and a ground station on 127.0.0.1 (pymavlink).

Each failing item is named; a broken channel map is refused before any output is
written (the bus saw no write, the sysfs tree is untouched); the dry run and the
preflight never write an output.
"""

from __future__ import annotations

import math
import socket
import threading
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import yaml
from pymavlink.dialects.v20 import common as mavlink2

from flightsw import app, preflight
from flightsw.hal.hardware import NAV_STATUS_ALL, encode_nav_frame
from flightsw.navgate import load_navgate_config
from src_common.config import ConfigError, config_dir, load_yaml

DEG = math.pi / 180
KEY_HEX = "42" * 32


class FakeBus:
    """An smbus2.SMBus stand-in: a PCA9685 at power-on (MODE1 0x11, PRE_SCALE 0x1E)."""

    def __init__(self, present: bool = True):
        self.present = present
        self.regs = {0x00: 0x11, 0xFE: 0x1E}
        self.writes: list = []
        self.reads: list = []

    def read_byte_data(self, addr, reg):
        if not self.present:
            raise OSError(121, "Remote I/O error")
        self.reads.append((addr, reg))
        return self.regs[reg]

    def write_byte_data(self, addr, reg, value):
        self.writes.append((addr, reg, value))

    def write_i2c_block_data(self, addr, reg, data):
        self.writes.append((addr, reg, list(data)))


def fake_pwm_tree(root: Path, channels=(0,), npwm=2) -> Path:
    chip = root / "pwmchip0"
    chip.mkdir(parents=True)
    (chip / "npwm").write_text(f"{npwm}\n")
    (chip / "export").write_text("")
    for ch in channels:
        d = chip / f"pwm{ch}"
        d.mkdir()
        for f in ("period", "duty_cycle", "enable"):
            (d / f).write_text("0\n")
    return root


def tree_state(root: Path) -> dict[str, str]:
    return {str(p.relative_to(root)): p.read_text() for p in sorted(root.rglob("*"))
            if p.is_file()}


def free_udp_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


@pytest.fixture(scope="module")
def schedule_file(tmp_path_factory) -> Path:
    """A schedule artefact for config/flight/onboard.yaml: its provenance the real one
    (every input hashed here, so it loads fresh), its gains placeholders (nothing flies
    in these tests; the design would cost 10-25 s), every point stable (-0.2 1/s)."""
    from flightsw.control.artifact import (
        compute_provenance,
        flight_schedule_spec,
        save_artifact,
    )
    from flightsw.control.schedule import GainSchedule

    spec = flight_schedule_spec("onboard")
    na, nm = len(spec.alts), len(spec.machs)
    z = np.zeros
    sched = GainSchedule(arch=spec.arch, alts=np.array(spec.alts), machs=np.array(spec.machs),
                         K=z((na, nm, 4, 12)), x_trim=z((na, nm, 12)), u_trim=z((na, nm, 5)),
                         tau_trim=z((na, nm, 6)), B_act=z((na, nm, 6, 4)), vt=z((na, nm)),
                         states=(), inputs=(), integrators=(),
                         max_cl_real=np.full((na, nm), -0.2))
    path = tmp_path_factory.mktemp("schedule") / "onboard.npz"
    return save_artifact(path, sched, compute_provenance(spec))


def write_profile(tmp: Path, schedule: Path, *, hal=None, onboard=None, gcs_port=None):
    """config/flight/onboard.yaml with its HAL config beside it (sysfs root: a fake tree
    in ``tmp``; nav on UDP), the log in ``tmp``, the link on an ephemeral port."""
    hw = load_yaml(config_dir() / "hal" / "hardware.yaml")
    hw["pwm_sysfs"]["root"] = str(fake_pwm_tree(tmp / "sys"))
    hw["nav"].update(transport="udp", udp_port=free_udp_port(), bind_host="127.0.0.1")
    for k, v in (hal or {}).items():
        hw[k] = v(hw[k]) if callable(v) else v
    (tmp / "hal.yaml").write_text(yaml.safe_dump(hw))
    fc = load_yaml(config_dir() / "flight" / "onboard.yaml")
    fc["schedule_file"] = str(schedule)
    fc["onboard"] = {"hal_config": "hal.yaml", "log_dir": "log",
                     "link": {"bind_port": 0, "gcs": [f"127.0.0.1:{gcs_port or 9}"]},
                     "preflight": {"nav_wait_s": 0.4, "gcs_wait_s": 0.6}}
    fc["onboard"].update(onboard or {})
    path = tmp / "onboard.yaml"
    path.write_text(yaml.safe_dump(fc))
    return path


def run_args(path: Path, *extra: str):
    return app.build_parser().parse_args(["--config", str(path), "--dry-run", *extra])


def pre_args(path: Path, *extra: str):
    return preflight.build_parser().parse_args(["--config", str(path), *extra])


# ------------------------------------------------------------------------ dry run


def test_dry_run_passes_on_the_fakes_and_writes_nothing(tmp_path, schedule_file, capsys):
    path = write_profile(tmp_path, schedule_file)
    bus = FakeBus()
    before = tree_state(tmp_path / "sys")
    assert app.dry_run(run_args(path), open_bus=lambda n: bus) == 0
    out = capsys.readouterr().out.splitlines()
    items = [ln.split()[1] for ln in out if ln.startswith(("PASS", "FAIL"))]
    assert items == ["config", "schedule", "i2c", "pwm:throttle", "nav_port"]
    assert all(ln.startswith("PASS") for ln in out[:-1]), out
    assert "MODE1 0x11 (asleep, outputs off)" in out[2] and "nothing written" in out[2]
    assert out[-1].endswith("PASS (5 items; no output was written)")
    # the PCA9685 was read (MODE1, PRE_SCALE at 0x40), never written; sysfs untouched
    assert bus.writes == [] and bus.reads == [(0x40, 0x00), (0x40, 0xFE)]
    assert tree_state(tmp_path / "sys") == before
    assert not (tmp_path / "log").exists()  # the --out folder (the profile's) is not made


def test_dry_run_names_each_failing_item(tmp_path, schedule_file, capsys):
    def channels(ch):
        ch["throttle"]["channel"] = 5  # the fake chip has npwm 2
        return ch

    path = write_profile(tmp_path, schedule_file, hal={
        "channels": channels,
        "nav": lambda n: {**n, "transport": "serial", "device": str(tmp_path / "ttyINS")}})
    assert app.dry_run(run_args(path), open_bus=lambda n: FakeBus(present=False)) == 1
    out = capsys.readouterr().out.splitlines()
    fails = {ln.split()[1]: ln for ln in out if ln.startswith("FAIL")}
    assert set(fails) == {"i2c", "pwm:throttle", "nav_port"}
    assert "PCA9685 at 0x40 on /dev/i2c-1: no answer" in fails["i2c"]
    assert "has 2 channels (npwm); channel 5 is not one" in fails["pwm:throttle"]
    assert f"{tmp_path / 'ttyINS'}: cannot open (No such file or directory)" in fails["nav_port"]
    assert out[-1].endswith("FAIL (3 of 5 items: i2c, pwm:throttle, nav_port)")


BROKEN_MAPS = {
    "duplicate channel": (lambda c: c["elevon_left"].update(channel=0),
                          "channels.elevon_left.channel", "used twice"),
    "bad backend": (lambda c: c["flap"].update(backend="gpio"), "channels.flap.backend",
                    "must be one of"),
    "pulse range inverted": (lambda c: c["rudder"].update(min_us=2000, max_us=1000),
                             "channels.rudder.min_us", "must be < max_us"),
    "centre outside the range": (lambda c: c["elevon_right"].update(center_us=2500),
                                 "channels.elevon_right.center_us", "outside"),
}


@pytest.mark.parametrize("case", list(BROKEN_MAPS))
def test_a_broken_channel_map_is_refused_before_any_output(case, tmp_path, schedule_file,
                                                           capsys, monkeypatch):
    edit, key, words = BROKEN_MAPS[case]

    def channels(ch):
        edit(ch)
        return ch

    path = write_profile(tmp_path, schedule_file, hal={"channels": channels})
    hal_path = tmp_path / "hal.yaml"
    bus = FakeBus()
    opened = []
    monkeypatch.setattr("flightsw.hal.hardware.open_i2c_bus",
                        lambda n: opened.append(n) or bus)
    before = tree_state(tmp_path / "sys")
    # the dry run: the config item fails naming the file and the key; nothing opened
    assert app.dry_run(run_args(path), open_bus=lambda n: opened.append(n) or bus) == 2
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith("FAIL config") and f"{hal_path}: key '{key}'" in out[0]
    assert words in out[0] and "nothing was opened" in out[-1]
    if case == "duplicate channel":  # the flight itself: one line, exit 2, no HAL made
        assert app.main(["--config", str(path)]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and f"{hal_path}: key '{key}'" in err[0]
    assert opened == [] and bus.writes == [] and tree_state(tmp_path / "sys") == before


# ----------------------------------------------------------------------- profile


@pytest.mark.parametrize("onboard, key, words", [
    ({"hal_config": "nothere.yaml"}, "onboard.hal_config", "no such HAL config"),
    ({"link": {"gcs": ["localhost"]}}, "onboard.link.gcs[0]", "expected 'HOST:PORT'"),
    ({"link": {"gcs": ["[::1]:14550"]}}, "onboard.link.gcs[0]", "IPv4 address"),
    ({"link": {"bind_port": 70000}}, "onboard.link.bind_port", "must be <= 65535"),
    ({"link": {"signing_key": "missing.key"}}, "onboard.link.signing_key", "missing.key"),
    ({"logdir": "x"}, "onboard.logdir", "unknown key"),
    ({"preflight": {"gcs_wait_s": 0}}, "onboard.preflight.gcs_wait_s", "must be > 0"),
])
def test_profile_errors_name_the_file_and_the_key(onboard, key, words, tmp_path,
                                                  schedule_file):
    path = write_profile(tmp_path, schedule_file, onboard=onboard)
    from flightsw.launch import load_flight_config

    with pytest.raises(ConfigError) as ei:
        app.load_onboard_profile(load_flight_config(str(path)))
    assert ei.value.path == str(path) and ei.value.key == key and words in str(ei.value)


def test_profile_paths_are_taken_from_the_config_folder(tmp_path, schedule_file):
    from flightsw.launch import load_flight_config

    (tmp_path / "signing.key").write_text(KEY_HEX + "\n")
    path = write_profile(tmp_path, schedule_file, gcs_port=14550,
                         onboard={"link": {"bind_port": 14999, "gcs": ["10.0.0.2:14550"],
                                           "signing_key": "signing.key"}})
    prof = app.load_onboard_profile(load_flight_config(str(path)))
    assert prof.hal_config == tmp_path / "hal.yaml" and prof.log_dir == tmp_path / "log"
    assert prof.link.bind_port == 14999 and prof.link.signing.key == bytes.fromhex(KEY_HEX)
    assert [(e.host, e.port) for e in prof.link.endpoints] == [("10.0.0.2", 14550)]


# --------------------------------------------------------------------- preflight


class InsStream:
    """An INS sending one SRC-NAV frame per read (t advancing 20 ms)."""

    def __init__(self, mach=0.45, alt=5000.0, alpha=3 * DEG, status=NAV_STATUS_ALL):
        self.t = 10.0
        self.air = np.array([alpha, 0.0, 0.45 * 320.5, mach, alt, 11000.0])
        self.x = np.zeros(12)
        self.x[2], self.x[3] = -alt, 144.0
        self.status = status

    def read_available(self):
        self.t += 0.02
        return encode_nav_frame(self.t, self.x, self.air, self.status)


class GroundStation:
    """A GCS on 127.0.0.1: answers the vehicle's HEARTBEAT with its own (MAV_TYPE_GCS),
    signed with ``key`` when given."""

    def __init__(self, key: bytes | None = None, answer: bool = True):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.port = self.sock.getsockname()[1]
        self.mav = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
        if key is not None:
            self.mav.signing.secret_key = key
            self.mav.signing.sign_outgoing = True
            # MAVLink signing time: 10 us units since 2015-01-01, as a GCS keeps it
            self.mav.signing.timestamp = int((time.time() - 1420070400) * 1e5)
        self.answer = answer
        self.heard = []
        self._stop = threading.Event()
        self._th = threading.Thread(target=self._loop, daemon=True)

    def _loop(self):
        rx = mavlink2.MAVLink(None)
        rx.robust_parsing = True
        while not self._stop.is_set():
            try:
                data, addr = self.sock.recvfrom(4096)
            except (TimeoutError, OSError):
                continue
            for m in rx.parse_buffer(data) or []:
                if m.get_type() == "HEARTBEAT":
                    self.heard.append((m.get_srcSystem(), m.type, m.autopilot))
                    if self.answer:
                        hb = self.mav.heartbeat_encode(mavlink2.MAV_TYPE_GCS,
                                                       mavlink2.MAV_AUTOPILOT_INVALID, 0, 0, 0)
                        self.sock.sendto(hb.pack(self.mav), addr)

    def __enter__(self):
        self._th.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._th.join()
        self.sock.close()


def link_socket() -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    return s


def test_preflight_passes_every_item_on_the_fakes(tmp_path, schedule_file):
    with GroundStation() as gcs:
        path = write_profile(tmp_path, schedule_file, gcs_port=gcs.port)
        bus = FakeBus()
        sock = link_socket()
        try:
            lines = []
            checks = preflight.run_checks(pre_args(path), open_bus=lambda n: bus,
                                          nav_source=InsStream(), gcs_sock=sock,
                                          report=lines.append)
        finally:
            sock.close()
    names = [c.name for c in checks]
    assert names == ["config", "schedule", "schedule_stable", "lift_table", "i2c",
                     "pwm:throttle", "nav_port", "nav_fresh", "nav_envelope", "ground_link"]
    assert all(c.ok for c in checks), [c for c in checks if not c.ok]
    assert preflight.summary_line(checks) == "PASS (10 items)"
    by = {c.name: c.detail for c in checks}
    assert "Mach 0.450, 5000 m, alpha 3.0 deg" in by["nav_envelope"]
    assert "HEARTBEAT from system 255" in by["ground_link"]
    # the vehicle said HEARTBEAT first, as the flight software says it (PX4, fixed wing)
    assert gcs.heard and gcs.heard[0] == (1, mavlink2.MAV_TYPE_FIXED_WING,
                                          mavlink2.MAV_AUTOPILOT_PX4)
    assert bus.writes == []


def test_preflight_names_each_failing_item(tmp_path, schedule_file, capsys, monkeypatch):
    """Nav outside the envelope (on the ground), a ground station that does not answer,
    the PCA9685 absent; main() prints a line per item and exits 1."""
    with GroundStation(answer=False) as gcs:
        path = write_profile(tmp_path, schedule_file, gcs_port=gcs.port)
        monkeypatch.setattr("flightsw.hal.hardware.open_i2c_bus",
                            lambda n: FakeBus(present=False))
        monkeypatch.setattr(preflight, "open_nav_source",
                            lambda nav: SimpleNamespace(read_available=InsStream(
                                mach=0.0, alt=5.0, alpha=0.0).read_available,
                                close=lambda: None))
        assert preflight.main(["--config", str(path)]) == 1
    out = capsys.readouterr().out.splitlines()
    fails = {ln.split()[1]: ln for ln in out if ln.startswith("FAIL")}
    assert set(fails) == {"i2c", "nav_envelope", "ground_link"}, out
    assert "outside the envelope (mach, altitude;" in fails["nav_envelope"]
    assert "no ground-station HEARTBEAT in 0.6 s" in fails["ground_link"]
    assert out[-1] == ("flightsw preflight: FAIL (3 of 10 items: i2c, nav_envelope, "
                       "ground_link)")


def test_preflight_signed_link_counts_only_a_signed_heartbeat(tmp_path, schedule_file):
    (tmp_path / "signing.key").write_text(KEY_HEX + "\n")
    key = bytes.fromhex(KEY_HEX)
    wrong = bytes(32)  # signed, with another key: refused and counted too
    for n, (gcs_key, ok) in enumerate(((None, False), (wrong, False), (key, True))):
        with GroundStation(key=gcs_key) as gcs:
            path = write_profile(tmp_path / str(n), schedule_file, gcs_port=gcs.port,
                                 onboard={"link": {"bind_port": 0,
                                                   "gcs": [f"127.0.0.1:{gcs.port}"],
                                                   "signing_key": "../signing.key"}})
            from flightsw.launch import load_flight_config

            link = app.load_onboard_profile(load_flight_config(str(path))).link
            sock = link_socket()
            try:
                heard, refused, where = preflight.listen_for_gcs(link, 0.6, sock=sock)
            finally:
                sock.close()
        c = preflight.check_ground_link(heard, where, 0.6, True, refused)
        assert c.ok is ok, c
        if not ok:
            assert refused >= 1 and "unsigned or wrongly signed HEARTBEATs refused" in c.detail
        else:
            assert c.detail.endswith("(signed)")


def test_nav_items_stale_invalid_and_silent():
    gate = load_navgate_config()
    c = preflight.check_nav_fresh(0, False, math.inf, 0.1, "udp 127.0.0.1:1", 0.5)
    assert not c.ok and c.detail == "no nav frame in 0.5 s on udp 127.0.0.1:1"
    assert not preflight.check_nav_fresh(10, False, 0.01, 0.1, "x", 0.5).ok
    c = preflight.check_nav_fresh(10, True, 0.3, 0.1, "x", 0.5)
    assert not c.ok and "0.3 s old (limit 0.1 s)" in c.detail
    assert preflight.check_nav_envelope(None, False, math.inf, gate).ok is False
    nav, valid, age, frames = preflight.read_nav(InsStream(status=0), 0.05)
    assert frames > 0 and not valid
    c = preflight.check_nav_envelope(nav, valid, age, gate)
    assert not c.ok and "nav gate: invalid" in c.detail


def test_schedule_items_unstable_point_and_foreign_lift_table():
    sched = SimpleNamespace(alts=[4000.0, 5000.0], machs=[0.4, 0.5],
                            max_cl_real=np.array([[-0.5, -0.2], [0.03, -0.4]]))
    c = preflight.check_schedule_stable(sched, 0.0)
    assert not c.ok and "design point 5000 m, Mach 0.400 not stable" in c.detail
    assert preflight.check_schedule_stable(sched, 0.05).ok
    c = preflight.check_lift_table("lift.npz", "a" * 64, "b" * 64)
    assert not c.ok and "from aero tables aaaaaaaaaaaa" in c.detail
    assert preflight.check_lift_table("lift.npz", "a" * 64, "a" * 64).ok
    c, loaded = preflight.check_schedule(Path("/nonexistent/s.npz"), "onboard")
    assert not c.ok and loaded is None and "schedule build --config onboard" in c.detail


class Autopilot:
    """A Pixhawk-class autopilot's MAVLink stream (pymavlink): attitude, local and global
    position each poll, time_boot_ms on the wall clock; 140 m/s level at 5000 m."""

    def __init__(self):
        self.m = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
        self.t0 = time.monotonic()

    def read_datagrams(self):
        ms = 100_000 + int((time.monotonic() - self.t0) * 1000)
        m = self.m
        return [m.attitude_quaternion_encode(ms, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0).pack(m),
                m.local_position_ned_encode(ms, 0.0, 0.0, -100.0, 140.0, 0.0, 0.0).pack(m),
                m.global_position_int_encode(ms, 473977420, 85455940, 5_000_000, 100_000,
                                             14000, 0, 0, 0).pack(m)]


def test_preflight_reads_the_nav_of_a_mavlink_autopilot(tmp_path, schedule_file):
    """nav.transport: mavlink (flightsw/hal/mavlink_nav.py): the nav items read the
    autopilot's stream as the hardware binding assembles it."""
    port = free_udp_port()
    path = write_profile(tmp_path, schedule_file, hal={"nav": lambda n: {
        **n, "transport": "mavlink", "mavlink": {**n["mavlink"], "link": "udp",
                                                  "udp_port": port}}})
    checks = preflight.run_checks(pre_args(path, "--no-link"), open_bus=lambda n: FakeBus(),
                                  nav_source=Autopilot(), report=lambda c: None)
    by = {c.name: c for c in checks}
    assert [c.name for c in checks][-3:] == ["nav_port", "nav_fresh", "nav_envelope"]
    assert by["nav_port"].ok and f"MAVLink udp 127.0.0.1:{port} free" in by["nav_port"].detail
    assert by["nav_fresh"].ok, by["nav_fresh"]
    # Mach 140 m/s over the ISA speed of sound at 5000 m (320.5 m/s): 0.437
    assert by["nav_envelope"].ok and "Mach 0.437, 5000 m" in by["nav_envelope"].detail


def test_the_airframe_lift_item_follows_the_tables_an_extract_was_cut_from(tmp_path):
    # flightsw run and the preflight refuse a lift table (onboard: the packed extract
    # standing in for the absent tables) cut from tables other than the schedule's
    from flightsw.control.artifact import sha256_file
    from flightsw.mission_check import simulator_tables_path, write_lift_extract

    tables = simulator_tables_path()
    extract = write_lift_extract(tables, tmp_path / "lift_table.npz")
    airframe = SimpleNamespace(aero_tables=str(extract))
    sha = sha256_file(tables)
    c = preflight.check_airframe_lift(airframe, SimpleNamespace(inputs={"aero_tables": sha}))
    assert c.ok and str(extract) in c.detail
    c = preflight.check_airframe_lift(airframe, SimpleNamespace(inputs={"aero_tables": "c" * 64}))
    assert not c.ok and "the schedule was designed on cccccccccccc" in c.detail
