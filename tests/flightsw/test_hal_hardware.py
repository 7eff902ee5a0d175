"""Hardware binding against a fake PWM sysfs tree, a fake I2C bus and a fake INS stream."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from flightsw.hal.base import HalError
from flightsw.hal.config import load_hardware_config
from flightsw.hal.hardware import (
    LED0_ON_L,
    MODE1,
    NAV_FRAME_SIZE,
    NAV_STATUS_ALL,
    PRESCALE,
    HardwareHal,
    NavFrameParser,
    Pca9685,
    PwmSysfsChannel,
    crc16_ccitt,
    encode_nav_frame,
)
from src_common.config import ConfigError, config_dir
from src_common.state import NAV_ACT, NAV_ALPHA, NAV_T, NAV_THRUST, NAV_X

DEG = math.pi / 180


class FakeBus:
    """Records writes; tracks the LEDn registers like the chip would."""

    def __init__(self):
        self.writes = []
        self.regs = {}
        self.fail = False

    def write_byte_data(self, addr, reg, value):
        if self.fail:
            raise OSError(121, "Remote I/O error")
        self.writes.append((addr, reg, value))
        self.regs[reg] = value

    def write_i2c_block_data(self, addr, reg, data):
        if self.fail:
            raise OSError(121, "Remote I/O error")
        self.writes.append((addr, reg, list(data)))
        for i, v in enumerate(data):
            self.regs[reg + i] = v

    def off_count(self, ch):
        base = LED0_ON_L + 4 * ch
        return self.regs[base + 2] | (self.regs[base + 3] << 8)


class FakeStream:
    def __init__(self):
        self.chunks = []

    def read_available(self):
        return self.chunks.pop(0) if self.chunks else b""


class Clock:
    def __init__(self):
        self.t = 100.0

    def __call__(self):
        return self.t


def fake_pwm_tree(tmp_path, chip=0, channels=(0,), exported=True):
    chip_dir = tmp_path / f"pwmchip{chip}"
    chip_dir.mkdir(parents=True, exist_ok=True)
    (chip_dir / "export").write_text("")
    for ch in channels:
        if exported:
            d = chip_dir / f"pwm{ch}"
            d.mkdir(exist_ok=True)
            for f in ("period", "duty_cycle", "enable"):
                (d / f).write_text("0\n")
    return tmp_path


def duty_ns(root, chip=0, ch=0):
    return int((root / f"pwmchip{chip}" / f"pwm{ch}" / "duty_cycle").read_text())


def make_hal(tmp_path, cfg=None, clock=None):
    cfg = cfg or load_hardware_config()
    root = fake_pwm_tree(tmp_path)
    bus = FakeBus()
    stream = FakeStream()
    hal = HardwareHal(cfg, bus=bus, nav_source=stream, pwm_root=root,
                      clock=clock or Clock(), sleep=lambda s: None)
    return hal, bus, stream, root


def pca_counts(us, freq):
    return round(us * 1e-6 * freq * 4096)


def test_pca9685_init_sequence_and_prescale():
    bus = FakeBus()
    pca = Pca9685(bus, 0x40, 50.0, 25e6, sleep=lambda s: None)
    assert pca.prescale == 121  # round(25e6 / (4096 * 50)) - 1
    assert pca.frequency_hz == pytest.approx(25e6 / (4096 * 122))
    regs = [(r, v) for _, r, v in bus.writes]
    assert regs[0] == (MODE1, 0x30)  # sleep + auto-increment before PRESCALE
    assert regs[1] == (PRESCALE, 121)
    assert regs[-1] == (MODE1, 0xA0)  # restart + auto-increment
    pca.set_pulse_us(3, 1500.0)
    assert bus.writes[-1] == (0x40, LED0_ON_L + 12, [0, 0, 0x33, 0x01])  # 307 counts
    assert bus.off_count(3) == pca_counts(1500, pca.frequency_hz)


def test_pulse_widths_for_known_angles_reversal_and_limits(tmp_path):
    hal, bus, _, root = make_hal(tmp_path)
    f = hal.pca.frequency_hz
    hal.arm()
    hal.write_actuators(np.array([10 * DEG, -5 * DEG, 5 * DEG, 20 * DEG, 0.25]))
    assert bus.off_count(0) == pca_counts(1500 + 200, f)  # rudder 20 us/deg
    assert bus.off_count(1) == pca_counts(1500 - 100, f)  # left elevon
    assert bus.off_count(2) == pca_counts(1500 - 100, f)  # right elevon is reversed
    assert bus.off_count(3) == pca_counts(1000 + 500, f)  # flap 25 us/deg from 1000
    assert duty_ns(root) == 1_250_000  # throttle 0.25 of 1000..2000 us
    # Commands beyond the surface limits (20 deg) are clipped before mapping.
    hal.write_actuators(np.array([45 * DEG, 0.0, 0.0, -10 * DEG, 1.7]))
    assert bus.off_count(0) == pca_counts(1900, f)
    assert bus.off_count(3) == pca_counts(1000, f)
    assert duty_ns(root) == 2_000_000
    period = int((root / "pwmchip0" / "pwm0" / "period").read_text())
    assert period == 20_000_000
    assert (root / "pwmchip0" / "pwm0" / "enable").read_text().strip() == "1"


def test_trims_and_reversed_throttle(tmp_path):
    base = load_hardware_config()
    ch = list(base.channels)
    ch[0] = dataclasses.replace(ch[0], trim_us=15.0)
    ch[4] = dataclasses.replace(ch[4], reversed=True)
    cfg = dataclasses.replace(base, channels=tuple(ch))
    hal, bus, _, root = make_hal(tmp_path, cfg)
    f = hal.pca.frequency_hz
    assert duty_ns(root) == 2_000_000  # reversed ECU input: idle is the long pulse
    hal.arm()
    hal.write_actuators(np.array([0.0, 0.0, 0.0, 0.0, 0.75]))
    assert bus.off_count(0) == pca_counts(1515, f)
    assert duty_ns(root) == 1_250_000


def test_failsafe_on_startup_disarm_and_fault(tmp_path):
    hal, bus, _, root = make_hal(tmp_path)
    f = hal.pca.frequency_hz
    # Start-up: surfaces at failsafe (0 deg), throttle idle, before any arm.
    assert [bus.off_count(c) for c in range(4)] == [pca_counts(u, f) for u in
                                                     (1500, 1500, 1500, 1000)]
    assert duty_ns(root) == 1_000_000
    # Disarmed: commands are ignored, failsafe goes out.
    hal.write_actuators(np.array([10 * DEG, 0, 0, 0, 0.9]))
    assert bus.off_count(0) == pca_counts(1500, f) and duty_ns(root) == 1_000_000
    hal.arm()
    hal.write_actuators(np.array([10 * DEG, 0, 0, 0, 0.9]))
    assert duty_ns(root) == 1_900_000
    hal.disarm()
    assert bus.off_count(0) == pca_counts(1500, f) and duty_ns(root) == 1_000_000
    # Fault: the I2C bus fails; the throttle (PWM sysfs) still goes to idle.
    hal.arm()
    hal.write_actuators(np.array([10 * DEG, 0, 0, 0, 0.9]))
    bus.fail = True
    with pytest.raises(HalError):
        hal.write_actuators(np.array([5 * DEG, 0, 0, 0, 0.8]))
    assert hal.in_failsafe and hal.failsafe_reason == "output error"
    assert duty_ns(root) == 1_000_000
    bus.fail = False
    hal.write_actuators(np.array([5 * DEG, 0, 0, 0, 0.8]))  # latched until re-armed
    assert bus.off_count(0) == pca_counts(1500, f)
    # A non-finite command is a fault too.
    hal.arm()
    hal.write_actuators(np.array([np.nan, 0, 0, 0, 0.5]))
    assert hal.in_failsafe and duty_ns(root) == 1_000_000


def test_pwm_export_waits_for_udev(tmp_path):
    root = fake_pwm_tree(tmp_path, channels=(2,), exported=False)
    chip = root / "pwmchip0"

    def udev(_s):  # the kernel/udev creates pwm2 after the export write
        if (chip / "export").read_text().strip() == "2":
            d = chip / "pwm2"
            d.mkdir(exist_ok=True)
            for name in ("period", "duty_cycle", "enable"):
                (d / name).touch()

    ch = PwmSysfsChannel(root, 0, 2, 20000.0, export_wait_s=1.0, sleep=udev)
    ch.set_pulse_us(1234.4)
    assert duty_ns(root, 0, 2) == 1_234_000
    with pytest.raises(HalError, match="did not appear"):
        PwmSysfsChannel(root, 0, 3, 20000.0, export_wait_s=0.05, sleep=lambda s: None)
    with pytest.raises(HalError, match="no PWM chip"):
        PwmSysfsChannel(root, 7, 0, 20000.0)


def frame(t=1.0, status=NAV_STATUS_ALL, x=None):
    x = np.arange(12, dtype=float) * 0.5 if x is None else x
    air = np.array([0.05, -0.01, 80.0, 0.24, 500.0, 3800.0])
    return encode_nav_frame(t, x, air, status)


def test_nav_frame_parser_chunking_crc_and_resync():
    assert crc16_ccitt(b"123456789") == 0x29B1  # the CRC-16/CCITT-FALSE check value
    f1, f2 = frame(1.0), frame(2.0)
    assert len(f1) == NAV_FRAME_SIZE
    p = NavFrameParser()
    for b in f1:  # one byte at a time
        p.feed(bytes([b]))
    assert p.frames == 1 and p.t_ins == 1.0 and p.x[3] == 1.5
    bad = bytearray(f1)
    bad[20] ^= 0xFF
    assert p.feed(b"\x00\xa5junk" + bytes(bad) + b"\xa5" + f2) == 1
    assert p.crc_errors >= 1 and p.frames == 2 and p.t_ins == 2.0
    assert p.air[2] == pytest.approx(80.0)


def test_hardware_nav_input_validity_and_age(tmp_path):
    clock = Clock()
    hal, _, stream, _ = make_hal(tmp_path, clock=clock)
    assert not hal.nav_valid()
    stream.chunks.append(frame(5.0)[:40])
    stream.chunks.append(frame(5.0)[40:])
    hal.read_nav()
    assert not hal.nav_valid()  # half a frame
    nav = hal.read_nav()
    assert hal.nav_valid() and nav[NAV_T] == 5.0
    assert np.allclose(nav[NAV_X], np.arange(12) * 0.5)
    assert nav[NAV_ALPHA] == pytest.approx(0.05)
    assert math.isnan(nav[NAV_THRUST])
    assert np.array_equal(nav[NAV_ACT], hal.outputs)  # commanded, not measured
    clock.t += 0.5  # longer than nav.timeout_s with no frame
    hal.read_nav()
    assert not hal.nav_valid() and hal.nav_age_s() == pytest.approx(0.5)
    stream.chunks.append(frame(6.0, status=0))  # INS says: not aligned
    hal.read_nav()
    assert not hal.nav_valid()


def test_hardware_config_errors_name_the_key(tmp_path):
    data = yaml.safe_load((config_dir() / "hal" / "hardware.yaml").read_text())
    data["channels"]["elevon_left"]["channel"] = 0  # same PCA channel as the rudder
    p = tmp_path / "hw.yaml"
    p.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError) as ei:
        load_hardware_config(p)
    assert ei.value.key == "channels.elevon_left.channel" and str(p) in str(ei.value)
    data["channels"]["elevon_left"]["channel"] = 1
    data["outputs"]["flap"]["failsafe_deg"] = 50.0
    p.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError) as ei:
        load_hardware_config(p)
    assert ei.value.key == "outputs.flap.failsafe_deg"


def test_nav_frames_replayed_out_of_order_or_with_a_nonfinite_time_are_dropped_and_counted():
    p = NavFrameParser()
    assert p.feed(frame(1.0)) == 1
    assert p.feed(frame(1.0)) == 0 and p.replayed == 1  # the same frame again
    assert p.feed(frame(0.5)) == 0 and p.replayed == 2  # older
    assert p.feed(frame(float("nan"))) == 0 and p.invalid == 1
    assert p.feed(frame(float("inf"))) == 0 and p.invalid == 2
    assert p.t_ins == 1.0 and p.frames == 1
    # a truncated frame does not swallow the good one after it
    assert p.feed(frame(2.0)[:25] + frame(3.0)) == 1 and p.t_ins == 3.0


def test_one_frame_stamped_far_ahead_does_not_lock_the_nav_input_out():
    """A forged (or corrupt but CRC-valid) frame at t = 1e12, then the real INS
    at 50 Hz: RESET_FRAMES frames agreeing with each other take the INS's clock
    back; a replay of one old frame between them does not count as agreement."""
    from flightsw.hal.hardware import RESET_FRAMES

    p = NavFrameParser()
    assert p.feed(frame(10.0)) == 1
    assert p.feed(frame(1e12)) == 1 and p.t_ins == 1e12
    got = [p.feed(frame(10.02 + 0.02 * k)) for k in range(RESET_FRAMES + 2)]
    assert got == [0] * (RESET_FRAMES - 1) + [1, 1, 1]
    assert p.resets == 1 and p.replayed == RESET_FRAMES - 1
    assert p.t_ins == pytest.approx(10.02 + 0.02 * (RESET_FRAMES + 1))
    # a replayed old frame in between breaks the run: still dropped
    q = NavFrameParser()
    q.feed(frame(50.0))
    for k in range(RESET_FRAMES - 1):
        assert q.feed(frame(1.0 + k)) == 0
    assert q.feed(frame(1.0)) == 0 and q.resets == 0  # not newer than the last: run restarts


@settings(max_examples=150, deadline=None)
@given(junk=st.lists(st.binary(max_size=120), max_size=6),
       cuts=st.lists(st.integers(0, NAV_FRAME_SIZE - 1), max_size=6))
def test_nav_frame_parser_never_raises_and_finds_every_intact_frame(junk, cuts):
    """Any junk, and truncated frames, between intact frames: no exception, and
    every intact frame is decoded, in order (the sync word re-found after junk)."""
    p = NavFrameParser()
    stream = bytearray()
    times = []
    for k in range(max(len(junk), len(cuts)) + 1):
        if k < len(junk):
            stream += junk[k]  # sync bytes and false headers in it too
        if k < len(cuts):
            stream += frame(100.0 + 2 * k)[:cuts[k]]  # a truncated frame
        t = 101.0 + 2 * k
        stream += frame(t)
        times.append(t)
    for i in range(0, len(stream), 37):  # arbitrary chunking
        p.feed(bytes(stream[i:i + 37]))
    assert p.frames == len(times) and p.t_ins == times[-1]


def test_udp_nav_source_reads_a_bounded_number_of_datagrams_per_call():
    import socket

    from flightsw.hal.hardware import UdpByteSource

    src = UdpByteSource("127.0.0.1", 0)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        addr = src.sock.getsockname()
        for k in range(40):
            tx.sendto(frame(1.0 + k), addr)
        import time

        time.sleep(0.05)
        first = src.read_available()
        assert len(first) == UdpByteSource.MAX_DATAGRAMS * NAV_FRAME_SIZE
        p = NavFrameParser()
        assert p.feed(first) == UdpByteSource.MAX_DATAGRAMS
        rest = src.read_available() + src.read_available()
        assert p.feed(rest) == 40 - UdpByteSource.MAX_DATAGRAMS and p.t_ins == 40.0
    finally:
        tx.close()
        src.close()
