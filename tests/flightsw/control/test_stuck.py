"""Stuck surfaces: the detector against the simulator's servo, the allocator around a pinned
input (against an analytic least-squares answer), the chain's declaration API."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from flightsw.control.allocation import ConstrainedAllocator, load_allocation_config
from flightsw.control.chain import ControlChain
from flightsw.control.stuck import (
    REASON_CLEARED,
    REASON_DECLARED,
    REASON_DETECTED,
    StuckDetector,
    load_stuck_config,
    parse_stuck_arg,
)
from flightsw.guidance import load_mission
from flightsw.scenario import load_scenario, schedule_for, start_state
from sim.actuators import Actuators
from src_common.config import ConfigError, load_airframe
from src_common.state import NAV_ACT, NAV_ALPHA, NAV_ALT, NAV_BETA, NAV_MACH, NAV_T, NAV_VT, NAV_X
from tests.thesis_data import B513

DEG = math.pi / 180.0
DT = 0.01


@pytest.fixture(scope="module")
def af():
    return load_airframe("default")


@pytest.fixture(scope="module")
def scfg():
    return load_stuck_config()


def _fly_servo(af, scfg, cmd_of_t, n, stick_at=None, surface=1, wn=None):
    """The simulator's servo (sim.actuators, optionally slower) against the detector.

    Returns (detections: list of (t, mask)), the detector."""
    act_cfg = af.actuators if wn is None else dataclasses.replace(
        af.actuators, natural_frequency_rad_s=wn)
    servo = Actuators(act_cfg, DT)
    det = StuckDetector(scfg, af.actuators, DT)
    servo.reset(np.zeros(4))
    det.reset(np.zeros(4), 0.0)
    found = []
    for k in range(n):
        t = k * DT
        if stick_at is not None and abs(t - stick_at) < 1e-9:
            servo.stick(surface)
        f = det.update(t, servo.position)
        if f:
            found.append((t, f))
        cmd = cmd_of_t(t)
        det.predict(cmd, DT)
        servo.step(cmd)
    return found, det


def _doublet(t):
    """Every surface busy: 8 deg doublets at different rates (rate-limited edges)."""
    c = np.zeros(5)
    for i, period in enumerate((0.7, 1.1, 1.3, 2.9)):
        c[i] = 8 * DEG * (1.0 if (t % period) < period / 2 else -0.5) + (10 * DEG if i == 3
                                                                          else 0.0)
    return c


def test_healthy_servos_are_never_stuck_the_model_is_the_simulators(af, scfg):
    found, det = _fly_servo(af, scfg, _doublet, 1000)
    assert found == []
    # the expected position is the simulator's servo, to round-off
    servo = Actuators(af.actuators, DT)
    servo.reset(np.zeros(4))
    d2 = StuckDetector(scfg, af.actuators, DT)
    d2.reset(np.zeros(4), 0.0)
    worst = 0.0
    for k in range(500):
        c = _doublet(k * DT)
        d2.predict(c, DT)
        servo.step(c)
        worst = max(worst, float(np.max(np.abs(servo.position - d2.expected))))
    assert worst < 1e-12


def test_a_slow_servo_moves_so_it_is_not_stuck(af, scfg):
    # half the bandwidth: metres of residual while moving, but it moves
    found, _ = _fly_servo(af, scfg, _doublet, 1000, wn=af.actuators.natural_frequency_rad_s / 2)
    assert found == []


def test_stuck_elevon_found_after_persist_s_at_its_position(af, scfg):
    # the left elevon sticks at 0 deg at t = 1 s; commanded to 2 deg from t = 2 s
    def cmd(t):
        c = np.zeros(5)
        c[1] = c[2] = 2 * DEG if t >= 2.0 else 0.0
        return c

    found, det = _fly_servo(af, scfg, cmd, 400, stick_at=1.0, surface=1)
    assert len(found) == 1 and found[0][1] == 0b0010
    # the model leaves the stuck surface by more than residual_deg at t_away; found
    # persist_s later (to a tick)
    wn, z = af.actuators.natural_frequency_rad_s, af.actuators.damping
    s = Actuators(af.actuators, DT)
    s.reset(np.zeros(4))
    t_away = None
    for k in range(100):
        s.step(np.array([0.0, 2 * DEG, 2 * DEG, 0.0]))
        if s.position[1] > scfg.residual_rad:
            t_away = 2.0 + (k + 1) * DT
            break
    assert wn and z and t_away is not None
    assert found[0][0] == pytest.approx(t_away + scfg.persist_s, abs=DT + 1e-9)
    assert det.position[1] == 0.0 and det.stuck[1] and not det.stuck[2]


def test_a_stale_measurement_is_not_compared(af, scfg):
    det = StuckDetector(scfg, af.actuators, DT, instant=True)
    det.reset(np.zeros(4), 0.0)
    cmd = np.array([0.0, 5 * DEG, 0.0, 0.0, 0.5])
    det.update(0.0, np.zeros(4))
    for _ in range(100):  # a frozen nav: time and positions never move
        det.predict(cmd, DT)
        assert det.update(0.0, np.zeros(4)) == 0
    # time moves: instant model at 5 deg, surface at 0 for persist_s -> stuck
    t, f = 0.0, 0
    while not f:
        t += DT
        det.predict(cmd, DT)
        f = det.update(t, np.zeros(4))
    assert f == 0b0010 and t == pytest.approx(DT + scfg.persist_s, abs=DT + 1e-9)


def test_after_a_gap_the_model_restarts_from_the_measurement(af, scfg):
    """A nav dropout: the surfaces went on without the model seeing them; each
    measurement after a gap of more than 1.5 ticks restarts the model there."""
    det = StuckDetector(scfg, af.actuators, DT, instant=True)
    det.reset(np.zeros(4), 0.0)
    cmd = np.array([0.0, 5 * DEG, 0.0, 0.0, 0.5])
    for k in range(100):  # one measurement every 2 ticks, at 0 deg, model at 5 deg
        det.predict(cmd, DT)
        det.predict(cmd, DT)
        assert det.update((k + 1) * 2 * DT, np.zeros(4)) == 0
        assert det.expected[1] == 0.0


def test_config_errors_name_the_key(tmp_path):
    src = load_allocation_config().source
    text = open(src).read()
    bad = tmp_path / "a.yaml"
    bad.write_text(text.replace("still_deg: 0.01", "still_deg: 0.5"))
    with pytest.raises(ConfigError, match=r"stuck\.still_deg"):
        load_stuck_config(bad)
    bad.write_text(text.replace("persist_s: 0.2", "persist_s: -1"))
    with pytest.raises(ConfigError, match=r"stuck\.persist_s"):
        load_stuck_config(bad)
    bad.write_text(text.replace("release_flap_deg: 0.05", "release_flap_deg: 0"))
    with pytest.raises(ConfigError, match=r"stuck\.release_flap_deg"):
        load_stuck_config(bad)
    bad.write_text(text.replace("  detect: true", "  detect: true\n  typo: 1"))
    with pytest.raises(ConfigError, match=r"stuck\.typo"):
        load_stuck_config(bad)


def test_parse_stuck_arg():
    assert parse_stuck_arg("flap") == ("flap", None)
    assert parse_stuck_arg("elevon_left@12.5") == ("elevon_left", 12.5)
    for bad, word in (("throttle", "unknown surface"), ("rudder@x", "bad time"),
                      ("rudder@-1", "bad time"), ("rudder@nan", "bad time")):
        with pytest.raises(ValueError, match=word):
            parse_stuck_arg(bad)


# --------------------------------------------------------------------------- allocator


def _flat_wide(cfg):
    n = cfg.n_inputs
    return dataclasses.replace(cfg, priorities=(tuple(range(cfg.n_axes)),),
                               pos_min=np.full(n, -1.0), pos_max=np.full(n, 1.0),
                               rate=np.full(n, 1e9))


def test_pinned_input_is_re_allocated_around_as_least_squares_says():
    """(5.13) with the left elevon pinned at 3 deg: a demand the rudder, right elevon
    and throttle can make is met exactly, with their command the unique solution of
    B_free du_free = tau - B_pinned (p - u0); the pinned one never moves."""
    cfg = _flat_wide(load_allocation_config())
    B = B513.copy()
    al = ConstrainedAllocator(B, cfg, demand_space="virtual")
    u0 = np.array([0.0, 1 * DEG, 1 * DEG, 0.5])
    al.set_operating_point(u0)
    al.set_preferred(u0)
    p = 3 * DEG
    al.pin(1, p)
    free = [0, 2, 3]
    v = np.array([2 * DEG, -4 * DEG, 0.1])  # what the free inputs should do
    tau = B[:, free] @ v + B[:, 1] * (p - u0[1])
    res = al.allocate(tau, u0, DT)
    assert res.u[1] == p and not res.saturated[1]
    # analytic: the weighted least-squares solution over the free inputs is exact
    W = np.diag(cfg.axis_weight)
    sol, *_ = np.linalg.lstsq(W @ B[:, free], W @ (tau - B[:, 1] * (p - u0[1])), rcond=None)
    np.testing.assert_allclose(res.u[free] - u0[free], sol, atol=1e-7)
    np.testing.assert_allclose(sol, v, atol=1e-12)
    np.testing.assert_allclose(res.unmet, 0.0, atol=1e-3 * np.abs(tau).max())
    # the same free command with the elevon at its operating point: pinned, the
    # elevon's 2 deg of effect are missing; freed, it goes back (unique: rank 4)
    tau2 = B[:, free] @ v
    res = al.allocate(tau2, u0, DT)
    assert res.u[1] == p and np.abs(res.unmet).max() > 100.0
    al.pin(1, None)
    res = al.allocate(tau2, u0, DT)
    np.testing.assert_allclose(res.u - u0, np.r_[v[0], 0.0, v[1:]], atol=1e-7)


def test_pinned_box_holds_whatever_the_limits_and_rejects_bad_pins(cfg=None):
    cfg = load_allocation_config()
    al = ConstrainedAllocator(B513.copy(), cfg, demand_space="virtual")
    al.pin(0, 25 * DEG)  # beyond the rudder's 20 deg: it is where it is
    res = al.allocate(np.array([0, 5000.0, 0, 0, 0, -3000.0]), np.zeros(4), DT)
    assert res.u[0] == 25 * DEG and res.lo[0] == res.hi[0] == 25 * DEG
    assert not res.saturated[0] and not res.rate_limited[0]
    with pytest.raises(ValueError):
        al.pin(7, 0.0)
    with pytest.raises(ValueError):
        al.pin(1, math.nan)


# --------------------------------------------------------------------------- chain


@pytest.fixture(scope="module")
def design(af):
    scn = load_scenario("hold")
    sched = schedule_for(af, "lq-alloc", scn.weights["lq-alloc"], scn.schedule_alts,
                         scn.schedule_machs, scn.dt)
    mission = load_mission(scn.mission)
    tr, xs = start_state(af, sched, mission)
    return sched, mission, tr, xs


def _nav(xs, t, act):
    nav = np.zeros(26)
    nav[NAV_T] = t
    nav[NAV_X] = xs
    air = xs[3:6]
    vt = float(np.linalg.norm(air))
    nav[NAV_ALPHA] = math.atan2(air[2], air[0])
    nav[NAV_BETA] = 0.0
    nav[NAV_VT] = vt
    nav[NAV_ALT] = -xs[2]
    nav[NAV_MACH] = 0.45
    nav[NAV_ACT] = act
    return nav


def test_declare_and_clear_pin_the_allocator_and_publish(af, design):
    sched, mission, tr, xs = design
    chain = ControlChain(af, sched, mission)
    u = np.asarray(tr.u0, float)
    chain.reset(u)
    chain.guide(0.0)
    chain.compute(_nav(xs, 0.0, u))
    chain.allocate_commands(DT)
    chain.advance(DT)
    assert chain.stuck_mask == 0 and chain.stuck_seq == 0
    chain.declare_stuck("elevon_right", 2 * DEG)
    assert chain.stuck_mask == 0b0100 and chain.stuck_positions[2] == 2 * DEG
    assert chain.stuck_seq == 1 and chain.stuck_reason == REASON_DECLARED
    al = chain.ctrl.allocator
    a = al.config.inputs.index("elevon_right")
    assert al.pinned[a] and al.pin_position[a] == 2 * DEG
    chain.guide(DT)
    chain.compute(_nav(xs, DT, u))
    out = chain.allocate_commands(DT)
    assert out[2] == 2 * DEG  # commanded where it is
    chain.advance(DT)
    chain.declare_stuck(0)  # at the measured position
    assert chain.stuck_mask == 0b0101 and chain.stuck_positions[0] == u[0]
    chain.clear_stuck("elevon_right")
    assert chain.stuck_mask == 0b0001 and math.isnan(chain.stuck_positions[2])
    assert chain.stuck_reason == REASON_CLEARED and chain.stuck_seq == 3
    assert not chain.ctrl.allocator.pinned[a]
    with pytest.raises(ValueError, match="unknown surface"):
        chain.declare_stuck("throttle")
    with pytest.raises(ValueError, match="finite"):
        chain.declare_stuck("flap", math.inf)


def test_detected_from_the_feedback(af, design):
    sched, mission, tr, xs = design
    chain = ControlChain(af, sched, mission)
    u = np.asarray(tr.u0, float)
    chain.reset(u)
    stuck_at = u.copy()
    t = 0.0
    for k in range(200):
        t = k * DT
        meas = chain.detector.expected.copy() if k else u[:4].copy()
        meas[0] = stuck_at[0]  # the rudder never moves
        chain.guide(t)
        # a yaw error makes the controller use the rudder
        x = xs.copy()
        x[8] = 2 * DEG
        chain.compute(_nav(x, t, np.r_[meas, u[4]]))
        chain.allocate_commands(DT)
        chain.advance(DT)
        if chain.stuck_mask:
            break
    assert chain.stuck_mask == 0b0001 and chain.stuck_reason == REASON_DETECTED
    assert chain.stuck_positions[0] == stuck_at[0] and chain.stuck_t == t


def test_thesis_architectures_refuse_a_stuck_surface(af):
    scn = load_scenario("hold")
    sched = schedule_for(af, "thesis-pinv", scn.weights["thesis-pinv"], scn.schedule_alts,
                         scn.schedule_machs, scn.dt)
    chain = ControlChain(af, sched, load_mission(scn.mission))
    assert chain.detector is None
    with pytest.raises(ValueError, match="thesis-pinv cannot re-allocate"):
        chain.declare_stuck("elevon_left", 0.0)
