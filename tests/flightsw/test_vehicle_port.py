"""The vehicle's side of the ground link: requests applied between ticks, in flight.

The real aircraft, gains and executive on the in-process HAL (as
test_vehicle.py); the requests are what the MAVLink link submits.
"""

import math

import numpy as np
import pytest
from test_vehicle import _vehicle

from flightsw.commander import Mode, ResultCode
from flightsw.guidance import load_mission
from src_common.config import load_yaml, resolve_config
from src_common.state import NAV_ALT, NAV_VT

pytestmark = pytest.mark.slow


def _fly(exe, seconds: float) -> None:
    exe.run(duration_s=seconds)


def _flying_hold():
    app, exe, hal, sim = _vehicle(mission_s=2.0)
    port = app.attach_link()
    t = port.submit("arm")
    _fly(exe, 3.0)  # the 2 s mission, then hold
    assert t.done and t.result == ResultCode.ACCEPTED
    assert app.mode == Mode.HOLD
    return app, exe, port, sim


def test_change_altitude_in_hold_is_followed_at_the_configured_rate():
    app, exe, port, sim = _flying_hold()
    h0 = float(sim.nav[NAV_ALT])
    t = port.submit("change_altitude", altitude_m=h0 + 40.0)
    _fly(exe, 0.02)
    assert t.done and t.result == ResultCode.ACCEPTED, t.reason
    _fly(exe, 8.0)
    # the thesis' 2.7 m/s, after the blend: climbing at about that rate
    h1 = float(sim.nav[NAV_ALT])
    _fly(exe, 4.0)
    rate = (float(sim.nav[NAV_ALT]) - h1) / 4.0
    assert rate == pytest.approx(port.cfg.climb_rate_m_s, abs=0.3)
    _fly(exe, 20.0)
    assert float(sim.nav[NAV_ALT]) == pytest.approx(h0 + 40.0, abs=0.5)
    assert app.mode == Mode.HOLD
    app.close()


def test_change_speed_in_hold_reaches_the_new_airspeed_and_keeps_the_altitude():
    app, exe, port, sim = _flying_hold()
    h0 = float(sim.nav[NAV_ALT])
    v0 = float(sim.nav[NAV_VT])
    t = port.submit("change_speed", airspeed_m_s=v0 + 8.0)
    _fly(exe, 80.0)
    assert t.result == ResultCode.ACCEPTED, t.reason
    assert float(sim.nav[NAV_VT]) == pytest.approx(v0 + 8.0, abs=0.5)
    assert float(sim.nav[NAV_ALT]) == pytest.approx(h0, abs=1.0)
    app.close()


def test_targets_outside_the_envelope_or_not_finite_are_refused_with_the_reason():
    app, exe, port, sim = _flying_hold()
    t_hi = port.submit("change_altitude", altitude_m=20000.0)
    t_mach = port.submit("change_speed", airspeed_m_s=400.0)  # Mach 1.25 at 5000 m
    t_nan = port.submit("change_altitude", altitude_m=math.nan)
    assert t_nan.done and t_nan.result == ResultCode.DENIED and "finite" in t_nan.reason
    _fly(exe, 0.02)
    assert t_hi.result == ResultCode.DENIED and "12000" in t_hi.reason
    assert t_mach.result == ResultCode.DENIED and "Mach" in t_mach.reason
    # nothing changed: still holding the entry altitude
    _fly(exe, 5.0)
    assert app.hold_targets() == (None, None)
    app.close()


def test_plain_disarm_in_the_air_is_refused_and_forced_one_honoured():
    app, exe, port, sim = _flying_hold()
    t = port.submit("disarm")
    _fly(exe, 0.02)
    assert t.result == ResultCode.TEMPORARILY_REJECTED and "air" in t.reason
    assert app.commander.armed
    t = port.submit("disarm", force=True)
    _fly(exe, 0.05)
    assert t.result == ResultCode.ACCEPTED and app.mode == Mode.STANDBY
    app.close()


def test_mission_start_from_a_leg_flies_that_leg_and_the_record_counts_it():
    app, exe, hal, sim = _vehicle(mission_s=2.0)
    data = dict(app.mission.data)
    data["legs"] = [{"type": "hold", "duration_s": 2.0},
                    {"type": "descent", "rate_m_s": 2.7, "by_m": 30.0},
                    {"type": "hold", "duration_s": 5.0}]
    port = app.attach_link()
    t_load = port.submit("load_mission", data=data)
    t_arm = port.submit("arm")
    _fly(exe, 0.05)
    assert t_load.result == ResultCode.ACCEPTED and t_arm.result == ResultCode.ACCEPTED
    t = port.submit("mission_start", first_leg=1)
    _fly(exe, 0.05)
    assert t.result == ResultCode.ACCEPTED, t.reason
    rec = np.zeros((), app.ring.dtype)
    port.latest(rec)
    assert rec["mode"] == Mode.MISSION and rec["leg"] == 1
    h0 = float(sim.nav[NAV_ALT])
    _fly(exe, 25.0)
    assert float(sim.nav[NAV_ALT]) == pytest.approx(h0 - 30.0, abs=1.0)
    t = port.submit("set_mission_current", leg=7)
    _fly(exe, 0.02)
    assert t.result == ResultCode.DENIED and "leg 7" in t.reason
    app.close()


def test_a_rejected_mission_leaves_the_loaded_one_and_a_new_one_waits_for_its_start():
    app, exe, port, sim = _flying_hold()
    before = app.mission
    bad = load_yaml(resolve_config("thesis_hold", "missions"))
    bad["start"]["airspeed_m_s"] = 400.0  # Mach 1.25 at 5000 m: outside the tables
    assert "Mach" in port.validate_mission(bad)
    t = port.submit("load_mission", data=bad)
    _fly(exe, 0.02)
    assert t.result == ResultCode.DENIED and "Mach" in t.reason
    assert app.mission is before
    good = load_mission("thesis_turn").data
    t = port.submit("load_mission", data=good)
    _fly(exe, 0.02)
    assert t.result == ResultCode.ACCEPTED and app.mission.name == good["name"]
    assert app.mode == Mode.HOLD  # loaded, not flown: holding until started
    assert port.mission()["legs"] == good["legs"]
    app.close()


def test_unknown_requests_are_unsupported_and_events_are_reported():
    app, exe, port, sim = _flying_hold()
    t = port.submit("fly_to_the_moon")
    assert t.done and t.result == ResultCode.UNSUPPORTED
    seq, events = port.events_since(0)
    texts = [e[1] for e in events]
    assert seq == len(events) >= 2
    assert any("standby -> mission" in s for s in texts)
    assert any("mission -> hold" in s for s in texts)
    assert port.events_since(seq) == (seq, [])
    app.close()


def test_an_lq_weight_parameter_redesigns_the_gain_off_the_control_path():
    from flightsw.control.schedule import design_point
    from flightsw.control.weights import load_weights
    from src_common.config import load_airframe

    app, exe, port, sim = _flying_hold()
    assert app.params.values()["LQ_MAX_ALT"] == pytest.approx(0.1)  # ours-gust's 0.1 m
    t = port.submit("set_param", name="LQ_MAX_ALT", value=0.05)
    _fly(exe, 0.02)
    assert t.result == ResultCode.ACCEPTED, t.reason
    assert app.params.values()["LQ_MAX_ALT"] == 0.05
    r = app.chain.resolver
    _fly(exe, 2.0)  # the design's latency (lockstep: deterministic)
    assert r.designs == 1 and app.chain.ctrl.redesigned
    d = r.current
    # the gain flown is the design with the new maximum at that condition
    w = load_weights(app.spec.weights).with_maxima({"alt_m": 0.05})
    K, *_ = design_point(load_airframe(app.spec.airframe), "lq-alloc", w, d.alt, d.mach,
                         app.dt, app.spec.actuators)
    np.testing.assert_array_equal(app.chain.ctrl.K, K)
    # a tighter altitude maximum weighs the altitude error 4x more: a larger gain on it
    K0, *_ = design_point(load_airframe(app.spec.airframe), "lq-alloc",
                          load_weights(app.spec.weights), d.alt, d.mach, app.dt,
                          app.spec.actuators)
    assert np.abs(K[:, 2]).max() > np.abs(K0[:, 2]).max()
    h0 = float(sim.nav[NAV_ALT])
    _fly(exe, 10.0)
    assert app.mode == Mode.HOLD and abs(float(sim.nav[NAV_ALT]) - h0) < 0.5
    t = port.submit("set_param", name="LQ_MAX_ALT", value=0.0)
    _fly(exe, 0.02)
    assert t.result == ResultCode.DENIED
    app.close()
