"""Nav gate: statuses from crafted samples, kinematic propagation, the dropout machine."""

from __future__ import annotations

import dataclasses
import math
import tracemalloc
from pathlib import Path

import numpy as np
import pytest
import yaml

from flightsw.navgate import (
    CLAMP_BIT_NAMES,
    ENV_ALPHA,
    ENV_ALTITUDE,
    ENV_BANK,
    ENV_CLAMP,
    ENV_MACH,
    NavGate,
    NavPhase,
    NavStatus,
    envelope_names,
    load_envelope,
    load_navgate_config,
    propagate_nav,
)
from src_common.config import ConfigError, config_dir
from src_common.state import (
    N_NAV,
    NAV_ALPHA,
    NAV_ALT,
    NAV_CLAMP,
    NAV_MACH,
    NAV_QBAR,
    NAV_T,
    NAV_THRUST,
    NAV_VT,
    NAV_X,
)

DEG = math.pi / 180
DT = 0.01  # the control tick
# state indices inside the nav vector
IX = NAV_X.start
IN, IE, ID, IU, IV, IW, IPHI, ITH, IPSI, IP, IQ, IR = range(IX, IX + 12)


def cfg(**kw):
    """The vehicle's config with fields replaced (the tests' numbers stay independent)."""
    return dataclasses.replace(load_navgate_config(), **kw)


def level_nav(t: float = 0.0) -> np.ndarray:
    """Level flight at 5000 m, Mach 0.45, alpha 2 deg, heading north."""
    nav = np.zeros(N_NAV)
    nav[NAV_T] = t
    nav[ID] = -5000.0
    nav[IU], nav[IW] = 140.0 * math.cos(2 * DEG), 140.0 * math.sin(2 * DEG)
    nav[ITH] = 2 * DEG
    nav[NAV_ALPHA] = 2 * DEG
    nav[NAV_VT] = 140.0
    nav[NAV_MACH] = 0.45
    nav[NAV_ALT] = 5000.0
    nav[NAV_QBAR] = 5000.0
    nav[NAV_THRUST] = 1400.0
    return nav


class Feed:
    """Ticks a gate at 100 Hz with a sample that advances unless told otherwise."""

    def __init__(self, gate: NavGate, nav: np.ndarray | None = None):
        self.gate = gate
        self.nav = level_nav() if nav is None else nav
        self.k = 0

    @property
    def t(self) -> float:
        return self.k * DT

    def tick(self, valid=True, age=0.0, advance=True, nav=None):
        self.k += 1
        if advance:
            self.nav[NAV_T] = self.t
        st = self.gate.check(self.nav if nav is None else nav, self.t, valid, age)
        return st


def started(**kw) -> Feed:
    f = Feed(NavGate(cfg(**kw)))
    for _ in range(10):
        assert f.tick() == NavStatus.OK
    return f


# --------------------------------------------------------------------------- statuses


def test_each_status_from_a_crafted_sample():
    g = NavGate(cfg())
    nav = level_nav(1.0)
    assert g.check(nav, 1.0, True, 0.0) == NavStatus.OK
    assert g.check(None, 1.01, True, 0.0) == NavStatus.NO_DATA
    assert g.check(nav, 1.02, True, math.inf) == NavStatus.NO_DATA  # never received
    nav[NAV_T] = 1.03
    assert g.check(nav, 1.03, False, 0.0) == NavStatus.INVALID
    nav[NAV_T] = 1.04
    assert g.check(nav, 1.04, True, 0.026) == NavStatus.STALE  # stale_s 0.025
    bad = level_nav(1.05)
    bad[IQ] = math.nan
    assert g.check(bad, 1.05, True, 0.0) == NavStatus.NONFINITE
    bad = level_nav(1.06)
    bad[NAV_QBAR] = math.inf
    assert g.check(bad, 1.06, True, 0.0) == NavStatus.NONFINITE
    bad = level_nav(1.07)
    bad[NAV_CLAMP] = math.nan
    assert g.check(bad, 1.07, True, 0.0) == NavStatus.NONFINITE
    # the hardware binding has no thrust measurement: NaN there is fine
    ins = level_nav(1.08)
    ins[NAV_THRUST] = math.nan
    assert g.check(ins, 1.08, True, 0.0) != NavStatus.NONFINITE
    assert g.counts[NavStatus.NO_DATA] == 2 and g.counts[NavStatus.NONFINITE] == 3
    assert g.rejected == 2 + 1 + 1 + 3


def test_age_outranks_the_hal_flag_and_a_fresh_invalid_sample_is_invalid():
    g = NavGate(cfg())
    nav = level_nav(1.0)
    # a HAL that timed its sample out says invalid; the gate says why: stale
    assert g.check(nav, 1.0, False, 0.2) == NavStatus.STALE
    nav[NAV_T] = 1.01
    assert g.check(nav, 1.01, False, 0.0) == NavStatus.INVALID


def test_out_of_envelope_each_limit():
    cases = [
        (NAV_MACH, 0.07, ENV_MACH), (NAV_MACH, 0.71, ENV_MACH),
        (NAV_ALT, 9.0, ENV_ALTITUDE), (NAV_ALT, 12001.0, ENV_ALTITUDE),
        (NAV_ALPHA, -2.1 * DEG, ENV_ALPHA), (NAV_ALPHA, 20.1 * DEG, ENV_ALPHA),
        (IPHI, 61 * DEG, ENV_BANK), (IPHI, -61 * DEG, ENV_BANK),
        (NAV_CLAMP, 1.0, ENV_CLAMP),  # alpha clamped by the tables
        (NAV_CLAMP, 4.0 + 2.0, ENV_CLAMP),  # mach and altitude
        (NAV_CLAMP, 128.0, ENV_CLAMP),  # beta
    ]
    for i, (idx, val, bit) in enumerate(cases):
        g = NavGate(cfg())
        nav = level_nav(float(i))
        nav[idx] = val
        assert g.check(nav, float(i), True, 0.0) == NavStatus.OUT_OF_ENVELOPE, (idx, val)
        assert g.envelope_bits == bit
        # valid data: flown on, not a dropout
        assert g.phase == NavPhase.OK and not g.hold_outputs and g.nav_for_control is nav
        assert g.out_of_envelope == 1 and g.dropouts == 0
    g = NavGate(cfg())
    nav = level_nav()
    nav[IPHI] = 59 * DEG
    nav[NAV_CLAMP] = 2.0 + 64.0  # altitude (the flap's tables end at 4000 m) and flap
    assert g.check(nav, 0.0, True, 0.0) == NavStatus.OK and g.envelope_bits == 0
    assert envelope_names(ENV_MACH | ENV_BANK) == ["mach", "bank"]


def test_envelope_limits_are_the_tables():
    """The configured envelope is where sim/data/aero_tables.npz has data."""
    env = load_envelope()
    tab = np.load(Path(__file__).resolve().parents[2] / "sim" / "data" / "aero_tables.npz")
    assert (env.mach_min, env.mach_max) == (tab["mach"][0], tab["mach"][-1])
    assert (env.altitude_min_m, env.altitude_max_m) == (tab["alt_m"][0], tab["alt_m"][-1])
    assert env.alpha_min_rad == pytest.approx(tab["alpha_deg"][0] * DEG)
    assert env.alpha_max_rad == pytest.approx(tab["alpha_deg"][-1] * DEG)


def test_clamp_bit_names_match_the_model():
    from sim.aero.buildup import CLAMP_NAMES

    assert CLAMP_BIT_NAMES == CLAMP_NAMES


def test_frozen_time_stamp_is_stale_after_the_limit_only():
    f = started()
    t_last = f.t
    # the INS keeps sending the same frame: valid, fresh by the HAL's age
    for _ in range(2):
        assert f.tick(advance=False) == NavStatus.OK  # 10, 20 ms: within stale_s
        assert f.gate.phase == NavPhase.OK
    assert f.tick(advance=False) == NavStatus.STALE  # 30 ms > 25 ms
    assert f.t - t_last == pytest.approx(0.03)
    assert f.gate.phase == NavPhase.COAST and f.gate.dropouts == 1
    # the dropout clock runs from the last sample that advanced
    assert f.gate.dropout_s == pytest.approx(0.03)


# --------------------------------------------------------------------------- propagation


def rk4_kinematics(nav: np.ndarray, T: float, n: int = 4000) -> np.ndarray:
    """Thesis (4.2)-(4.7) kinematics with constant body velocity and rates, RK4."""
    u, v, w, p, q, r = nav[IU], nav[IV], nav[IW], nav[IP], nav[IQ], nav[IR]

    def f(s):
        ph, th, ps = s[3], s[4], s[5]
        c = np.array([
            [math.cos(th) * math.cos(ps),
             math.sin(ph) * math.sin(th) * math.cos(ps) - math.cos(ph) * math.sin(ps),
             math.cos(ph) * math.sin(th) * math.cos(ps) + math.sin(ph) * math.sin(ps)],
            [math.cos(th) * math.sin(ps),
             math.sin(ph) * math.sin(th) * math.sin(ps) + math.cos(ph) * math.cos(ps),
             math.cos(ph) * math.sin(th) * math.sin(ps) - math.sin(ph) * math.cos(ps)],
            [-math.sin(th), math.sin(ph) * math.cos(th), math.cos(ph) * math.cos(th)]])
        qr = q * math.sin(ph) + r * math.cos(ph)
        return np.concatenate([c @ [u, v, w], [p + qr * math.tan(th),
                                               q * math.cos(ph) - r * math.sin(ph),
                                               qr / math.cos(th)]])

    s = np.array([nav[IN], nav[IE], nav[ID], nav[IPHI], nav[ITH], nav[IPSI]])
    h = T / n
    for _ in range(n):
        k1 = f(s)
        k2 = f(s + h / 2 * k1)
        k3 = f(s + h / 2 * k2)
        k4 = f(s + h * k3)
        s = s + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return s


def test_propagation_constant_velocity_and_attitude_is_a_straight_line():
    nav = level_nav(3.0)
    nav[IN], nav[IE], nav[ID] = 100.0, -50.0, -5000.0
    nav[IU], nav[IV], nav[IW] = 140.0, 0.0, 0.0
    nav[ITH], nav[IPSI] = 10 * DEG, 30 * DEG  # climbing 10 deg, heading 030
    out = np.zeros(N_NAV)
    propagate_nav(nav, 2.0, out)
    d = 140.0 * 2.0
    assert out[IN] == pytest.approx(100.0 + d * math.cos(10 * DEG) * math.cos(30 * DEG))
    assert out[IE] == pytest.approx(-50.0 + d * math.cos(10 * DEG) * math.sin(30 * DEG))
    assert out[ID] == pytest.approx(-5000.0 - d * math.sin(10 * DEG))
    assert out[NAV_ALT] == pytest.approx(5000.0 + d * math.sin(10 * DEG))
    assert out[NAV_T] == 5.0
    assert (out[IPHI], out[ITH], out[IPSI]) == pytest.approx((0.0, 10 * DEG, 30 * DEG))
    rest = [i for i in range(N_NAV) if i not in (NAV_T, IN, IE, ID, NAV_ALT, IPHI, ITH, IPSI)]
    assert np.array_equal(out[rest], nav[rest])


def test_propagation_constant_yaw_rate_is_a_heading_ramp_on_a_circle():
    nav = level_nav()
    nav[IU], nav[IW], nav[ITH], nav[NAV_ALPHA] = 140.0, 0.0, 0.0, 0.0
    nav[IPSI] = 170 * DEG
    r = 0.1
    nav[IR] = r
    out = np.zeros(N_NAV)
    for T in (0.01, 0.25, 3.0):
        propagate_nav(nav, T, out)
        # heading ramps through 180 deg without wrapping
        assert out[IPSI] == pytest.approx(170 * DEG + r * T, abs=1e-12)
        assert out[IPHI] == pytest.approx(0.0, abs=1e-12)
        assert out[ITH] == pytest.approx(0.0, abs=1e-12)
        R = 140.0 / r  # circle of radius V / r
        p0 = 170 * DEG
        assert out[IN] == pytest.approx(R * (math.sin(p0 + r * T) - math.sin(p0)), abs=1e-9)
        assert out[IE] == pytest.approx(-R * (math.cos(p0 + r * T) - math.cos(p0)), abs=1e-9)
        assert out[ID] == pytest.approx(-5000.0)


def test_propagation_general_case_against_integrated_euler_kinematics():
    nav = level_nav()
    nav[IN], nav[IE], nav[ID] = 10.0, 20.0, -3000.0
    nav[IU], nav[IV], nav[IW] = 130.0, 4.0, 6.0
    nav[IPHI], nav[ITH], nav[IPSI] = 25 * DEG, 8 * DEG, -40 * DEG
    nav[IP], nav[IQ], nav[IR] = 0.3, 0.15, -0.2
    out = np.zeros(N_NAV)
    for T in (0.05, 0.5, 2.0):
        propagate_nav(nav, T, out)
        ref = rk4_kinematics(nav, T)
        assert out[[IN, IE, ID]] == pytest.approx(ref[:3], abs=1e-6)
        assert out[[IPHI, ITH, IPSI]] == pytest.approx(ref[3:], abs=1e-9)


def test_propagation_attitude_horizon_then_straight_on():
    nav = level_nav()
    nav[IU], nav[IW], nav[ITH], nav[NAV_ALPHA] = 140.0, 0.0, 0.0, 0.0
    nav[IR] = 0.2
    at_h = propagate_nav(nav, 0.5, np.zeros(N_NAV))
    out = propagate_nav(nav, 2.0, np.zeros(N_NAV), attitude_horizon_s=0.5)
    assert out[IPSI] == pytest.approx(0.1)  # held at the horizon: 0.2 rad/s * 0.5 s
    assert out[IN] == pytest.approx(at_h[IN] + 1.5 * 140.0 * math.cos(0.1))
    assert out[IE] == pytest.approx(at_h[IE] + 1.5 * 140.0 * math.sin(0.1))
    assert out[NAV_T] == pytest.approx(2.0)


# --------------------------------------------------------------------------- dropouts


def test_first_good_sample_is_taken_at_once_and_no_action_before_it():
    f = Feed(NavGate(cfg()))
    assert f.gate.phase == NavPhase.TIMEOUT and f.gate.hold_outputs
    for _ in range(50):
        assert f.tick(age=math.inf) == NavStatus.NO_DATA
        assert not f.gate.action_due
    assert f.tick() == NavStatus.OK
    assert f.gate.phase == NavPhase.OK and not f.gate.hold_outputs and not f.gate.resumed
    assert f.gate.timeouts == 0 and f.gate.recoveries == 0 and f.gate.dropouts == 0


def test_coast_then_recovery():
    f = started(recover_samples=2)
    g = f.gate
    live = f.nav.copy()
    t_good = f.t
    for k in range(5):  # 50 ms of invalid data (a burst of lost frames)
        assert f.tick(valid=False) == NavStatus.INVALID
        assert g.phase == NavPhase.COAST and g.hold_outputs and not g.action_due
        assert g.dropout_s == pytest.approx((k + 1) * DT)
        # the last good sample propagated: 140 m/s along the flight path
        dtp = f.t - t_good
        assert g.nav_for_control is not f.nav
        assert g.nav_for_control[NAV_T] == pytest.approx(live[NAV_T] + dtp)
        assert g.nav_for_control[IN] == pytest.approx(140.0 * dtp)
        assert g.nav_for_control[ID] == pytest.approx(-5000.0, abs=1e-9)
    assert g.dropouts == 1
    assert f.tick() == NavStatus.OK  # one good sample is not a recovery yet
    assert g.phase == NavPhase.COAST and g.hold_outputs and not g.resumed
    assert f.tick() == NavStatus.OK
    assert g.phase == NavPhase.OK and not g.hold_outputs and g.resumed
    assert g.nav_for_control is f.nav and g.dropout_s == 0.0
    assert f.tick() == NavStatus.OK and not g.resumed  # edge only
    assert (g.dropouts, g.recoveries, g.timeouts) == (1, 1, 0)


def test_coast_then_timeout_action_exactly_once():
    f = started()
    g = f.gate
    t_good = f.t
    due = []
    phases = []
    for _ in range(300):  # 3 s of NO_DATA
        f.tick(age=math.inf if f.k % 2 else 1.0)
        phases.append(g.phase)
        if g.action_due:
            due.append(f.t)
    assert len(due) == 1
    assert due[0] - t_good == pytest.approx(0.25)  # timeout_s, on the tick grid
    n_coast = phases.count(NavPhase.COAST)
    assert phases[:n_coast] == [NavPhase.COAST] * n_coast
    assert phases[n_coast:] == [NavPhase.TIMEOUT] * (300 - n_coast)
    assert g.hold_outputs and (g.dropouts, g.timeouts, g.recoveries) == (1, 1, 0)
    # data back after the timeout: the dropout ends (the commander decides what then)
    f.tick()
    f.tick()
    assert g.phase == NavPhase.OK and g.resumed and not g.action_due


def test_flicker_is_not_a_recovery():
    f = started(recover_samples=2)
    g = f.gate
    due = 0
    for k in range(60):  # every other frame bad
        f.tick(valid=bool(k % 2))
        due += g.action_due
        if g.phase == NavPhase.TIMEOUT:
            break
    assert g.phase == NavPhase.TIMEOUT and due == 1 and g.recoveries == 0
    # the prediction is re-anchored on the good frames in between
    assert g.nav_for_control[NAV_T] == pytest.approx(f.t)


def test_check_does_not_allocate():
    """No memory held per tick. Traced from before a warm-up past 256 samples, so a
    counter that has become an int object (replaced each tick) is in both snapshots."""
    here = str(Path(__file__).resolve().parents[2] / "flightsw" / "navgate.py")
    f = started()
    for mode in ("ok", "coast"):
        valid = mode == "ok"
        tracemalloc.start()
        try:
            for _ in range(300 if valid else 2):
                f.tick(valid=valid)
            before = tracemalloc.take_snapshot()
            for _ in range(2000 if valid else 15):  # coast: stays inside timeout_s
                f.tick(valid=valid)
            after = tracemalloc.take_snapshot()
        finally:
            tracemalloc.stop()
        assert f.gate.phase == (NavPhase.OK if valid else NavPhase.COAST)
        flt = [tracemalloc.Filter(True, here)]
        diff = after.filter_traces(flt).compare_to(before.filter_traces(flt), "lineno")
        assert sum(d.size_diff for d in diff) == 0, (mode, diff[:3])
        assert sum(d.count_diff for d in diff) == 0, (mode, diff[:3])

# --------------------------------------------------------------------------- hardware binding


class _Stream:
    def __init__(self):
        self.chunks: list[bytes] = []

    def read_available(self) -> bytes:
        return self.chunks.pop(0) if self.chunks else b""


class _Bus:
    def write_byte_data(self, *a):
        pass

    def write_i2c_block_data(self, *a):
        pass


class _Clock:
    def __init__(self):
        self.t = 50.0

    def __call__(self) -> float:
        return self.t


def hardware(tmp_path):
    from flightsw.hal.hardware import HardwareHal

    for ch in (0,):
        d = tmp_path / "pwmchip0" / f"pwm{ch}"
        d.mkdir(parents=True)
        for name in ("period", "duty_cycle", "enable"):
            (d / name).write_text("0\n")
    (tmp_path / "pwmchip0" / "export").write_text("")
    clock, stream = _Clock(), _Stream()
    hal = HardwareHal(bus=_Bus(), nav_source=stream, pwm_root=tmp_path, clock=clock,
                      sleep=lambda s: None)
    return hal, clock, stream


def ins_frame(t_ins: float, status=None) -> bytes:
    from flightsw.hal.hardware import NAV_STATUS_ALL, encode_nav_frame

    x = np.array([0, 0, -5000, 140, 0, 4.9, 0, 0.035, 0, 0, 0, 0], float)
    air = np.array([2 * DEG, 0.0, 140.0, 0.45, 5000.0, 5000.0])
    return encode_nav_frame(t_ins, x, air, NAV_STATUS_ALL if status is None else status)


@pytest.mark.parametrize("failure", ["silent", "not_aligned", "frozen"])
def test_hardware_binding_ins_failure_phase_and_action_sequence(tmp_path, failure):
    """100 Hz INS frames for 2 s, then 5 s of a failed INS; the gate ticks at 100 Hz."""
    hal, clock, stream = hardware(tmp_path)
    g = NavGate(cfg())
    log = []
    t_last = None
    for k in range(700):
        t_ins = 1000.0 + k * DT
        if k < 200:
            stream.chunks.append(ins_frame(t_ins))
            t_last = hal.time_s()
        elif failure == "not_aligned":
            stream.chunks.append(ins_frame(t_ins, status=0))
        elif failure == "frozen":
            stream.chunks.append(ins_frame(1000.0 + 199 * DT))
        nav = hal.read_nav()
        st = g.check(nav, hal.time_s(), hal.nav_valid(), hal.nav_age_s())
        log.append((hal.time_s(), st, g.phase, g.action_due, g.hold_outputs))
        clock.t += DT
    t = np.array([r[0] for r in log])
    phase = [r[2] for r in log]
    assert all(p == NavPhase.OK for p in phase[:200])
    first_bad = next(i for i, p in enumerate(phase) if p != NavPhase.OK)
    expected = {"silent": NavStatus.STALE, "not_aligned": NavStatus.INVALID,
                "frozen": NavStatus.STALE}[failure]
    assert log[first_bad][1] == expected
    # silent and frozen: detected once the last frame is older than stale_s (25 ms);
    # not aligned: the first frame that says so
    delay = t[first_bad] - t_last
    assert delay == pytest.approx(0.03 if failure != "not_aligned" else 0.01, abs=1e-9)
    due = [i for i, r in enumerate(log) if r[3]]
    assert len(due) == 1
    assert t[due[0]] - t_last == pytest.approx(0.25, abs=1e-9)
    assert phase[first_bad:due[0]] == [NavPhase.COAST] * (due[0] - first_bad)
    assert phase[due[0]:] == [NavPhase.TIMEOUT] * (700 - due[0])
    assert all(r[4] for r in log[first_bad:])  # outputs held from the first bad sample on
    assert g.dropouts == 1 and g.timeouts == 1
    # the prediction keeps moving north at the last velocity, attitude held
    assert g.nav_for_control[IN] == pytest.approx(140.0 * (t[-1] - t_last), rel=1e-3)


# --------------------------------------------------------------------------- config


def write_vehicle(tmp_path, edit) -> Path:
    data = yaml.safe_load((config_dir() / "vehicle.yaml").read_text())
    edit(data)
    p = tmp_path / "vehicle.yaml"
    p.write_text(yaml.safe_dump(data))
    return p


@pytest.mark.parametrize("edit, key", [
    (lambda d: d["navgate"].pop("timeout_s"), "navgate.timeout_s"),
    (lambda d: d["navgate"].update(coast_s=0.5), "navgate.coast_s"),
    (lambda d: d["navgate"].update(stale_s=0.3), "navgate.stale_s"),
    (lambda d: d["navgate"].update(action="land"), "navgate.action"),
    (lambda d: d["navgate"].update(recover_samples=0), "navgate.recover_samples"),
    (lambda d: d["navgate"].update(clamp_bits=["alpha", "wing"]), "navgate.clamp_bits[1]"),
    (lambda d: d["navgate"].update(clamp_bits="alpha"), "navgate.clamp_bits"),
    (lambda d: d["navgate"].update(coast=1), "navgate.coast"),
    (lambda d: d.pop("navgate"), "navgate"),
    (lambda d: d["envelope"].update(mach_max=0.05), "envelope.mach_max"),
    (lambda d: d["envelope"].update(bank_max_deg="steep"), "envelope.bank_max_deg"),
    (lambda d: d.pop("envelope"), "envelope"),
])
def test_config_errors_name_file_and_key(tmp_path, edit, key):
    p = write_vehicle(tmp_path, edit)
    with pytest.raises(ConfigError) as exc:
        load_navgate_config(p)
    assert exc.value.key == key and exc.value.path == str(p)
    assert str(p) in str(exc.value)
