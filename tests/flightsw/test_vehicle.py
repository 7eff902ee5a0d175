"""The vehicle application in-process: modes through the executive's tick path.

The aircraft, its gains and the executive are the real ones (the ``hold``
scenario's airframe and schedule); only the HAL is the in-process binding.
"""

import threading

import numpy as np
import pytest

from flightsw.commander import Mode
from flightsw.flightlog import read_log
from flightsw.guidance import Mission
from src_common.config import load_yaml, resolve_config
from src_common.state import NAV_ACT, NAV_ALT, NAV_MACH, NAV_VT
from tests.inproc_vehicle import inproc_vehicle

pytestmark = pytest.mark.slow

DEG = np.pi / 180


def _short_mission(seconds: float) -> Mission:
    """The thesis' hold mission cut to ``seconds``."""
    p = resolve_config("thesis_hold", "missions")
    data = load_yaml(p)
    data["legs"] = [{"type": "hold", "duration_s": seconds}]
    data["name"] = f"hold-{seconds:g}s"
    return Mission.from_dict(data, p)


def _vehicle(tmp_path=None, mission_s: float = 5.0):
    app, exe, hal, sim = inproc_vehicle(log_dir=None if tmp_path is None else tmp_path / "log")
    # the hold mission cut short (the same start: the start trim is the same)
    app.mission = _short_mission(mission_s)
    app.chain.guidance.set_mission(app.mission)
    return app, exe, hal, sim


def test_mission_end_enters_hold_and_keeps_flying(tmp_path):
    app, exe, hal, sim = _vehicle(tmp_path, mission_s=5.0)
    assert app.engage().accepted
    exe.run(duration_s=70.0)
    app.close()
    # the end of the mission entered hold; nothing disarmed; still level at 5000 m
    assert app.mode == Mode.HOLD and hal.armed and not hal.in_failsafe
    assert abs(sim.nav[NAV_ALT] - 5000.0) < 0.5
    assert np.all(np.abs(sim.nav[NAV_ACT][:3]) < 15 * DEG)
    log = read_log(tmp_path / "log")
    r = log.records
    assert r.size == exe.ticks and not log.truncated
    assert np.array_equal(r["tick"], np.arange(r.size))
    modes = r["mode"]
    change = np.nonzero(np.diff(modes))[0]
    assert modes[0] == Mode.MISSION and modes[-1] == Mode.HOLD and change.size == 1
    # the mission's 5 s are over at t_mission 5 s; hold from the next tick on
    assert r["t_mission"][change[0]] == pytest.approx(5.0, abs=0.011)
    assert r["t"][-1] - r["t"][change[0]] > 60.0
    assert log.mode_names[Mode.HOLD] == "hold"
    # the mission's one leg while flying it, none in hold
    assert np.all(r["leg"][modes == Mode.MISSION] == 0)
    assert np.all(r["leg"][modes == Mode.HOLD] == -1)


def test_disarm_in_the_air_is_refused_and_forced_disarm_honoured():
    app, exe, hal, sim = _vehicle()
    assert app.engage().accepted
    exe.run(duration_s=1.0)
    res = app.commander.disarm(hal.time_s(), in_air=True)
    assert not res.accepted and "in the air" in res.reason
    exe.run(duration_s=0.5)
    assert hal.armed and app.mode == Mode.MISSION
    assert app.commander.disarm(hal.time_s(), in_air=True, force=True).accepted
    exe.run(duration_s=0.1)
    assert app.mode == Mode.STANDBY and not hal.armed
    assert np.array_equal(hal.outputs, hal.limits.failsafe)


def test_terminate_puts_the_termination_set_on_the_outputs():
    app, exe, hal, sim = _vehicle()
    assert app.engage().accepted
    exe.run(duration_s=0.5)
    assert not app.commander.set_mode(hal.time_s(), Mode.TERMINATE).accepted  # needs confirm
    assert app.commander.set_mode(hal.time_s(), Mode.TERMINATE, confirm=True).accepted
    exe.run(duration_s=0.1)
    want = np.clip(app.commander.termination_outputs, hal.limits.lo, hal.limits.hi)
    assert app.mode == Mode.TERMINATE and np.array_equal(hal.outputs, want)


def test_prearm_verdict_in_the_record_for_telemetry():
    app, exe, hal, sim = _vehicle()
    assert not app.prearm_ok  # nothing judged yet
    # standby (outputs at failsafe): the health task judges the checks at 1 Hz,
    # its first run three ticks in
    exe.run(duration_s=0.1)
    assert app.mode == Mode.STANDBY and app.prearm_ok and app.prearm().ok
    rec = app.latest
    app.ring.latest(rec)
    assert rec["prearm_ok"] == 1
    # unpowered, the pitch-unstable airframe leaves the envelope within a
    # second: the next judgement says so
    exe.run(duration_s=1.0)
    assert not app.prearm().ok and not app.prearm_ok
    assert app.engage().accepted is False


def test_arming_refused_with_the_failed_check_named():
    app, exe, hal, sim = _vehicle()
    # the HAL's nav says Mach 2: outside the tables' envelope (0.08 to 0.7)
    hal.read_nav()[NAV_MACH] = 2.0
    res = app.engage()
    assert not res.accepted and "in_envelope" in res.reason
    exe.run(duration_s=0.2)
    assert app.mode == Mode.STANDBY and not hal.armed


def test_records_are_consistent_for_a_reader_thread_during_flight():
    app, exe, hal, sim = _vehicle()
    assert app.engage().accepted
    seen = []
    stop = threading.Event()
    out = np.zeros((), app.ring.dtype)

    def reader():
        while not stop.is_set():
            if app.ring.latest(out):
                # nav time and tick belong to the same tick: t = tick * dt
                seen.append((int(out["tick"]), float(out["t"]), float(out["nav"][0])))

    th = threading.Thread(target=reader)
    th.start()
    try:
        exe.run(duration_s=5.0)
    finally:
        stop.set()
        th.join()
    assert len(seen) > 10
    ticks = [s[0] for s in seen]
    assert ticks == sorted(ticks)
    for tick, t, tn in seen:
        assert t == pytest.approx(tick * 0.01, abs=1e-9)
        assert tn == pytest.approx(t, abs=1e-6)


def test_a_low_rate_task_fault_is_reported_not_a_failsafe():
    app, exe, hal, sim = _vehicle(mission_s=30.0)
    assert app.engage().accepted
    calls = {"n": 0}
    real = app.telemetry

    def flaky(t):
        calls["n"] += 1
        if calls["n"] == 20:  # once, about 1 s into the flight (20 Hz)
            raise OSError("telemetry link write failed")
        real(t)

    exe.bind("telemetry", flaky)
    exe.run(duration_s=6.0)
    # the executive restarted the task; the health word said so; the mission flew on
    assert exe.tasks["telemetry"].errors == 1 and exe.tasks["telemetry"].restarts == 1
    assert any(e.name == "task_fault" and e.set for e in app.health.events)
    assert app.mode == Mode.MISSION and app.commander.state.failsafe == 0


@pytest.mark.parametrize("on_arm", [Mode.MISSION, Mode.HOLD])
def test_arming_into_hold_holds_and_into_mission_flies_it(on_arm):
    import dataclasses

    from flightsw.commander import Commander, load_commander_config

    app, exe, hal, sim = _vehicle(mission_s=2.0)
    # the mission: 2 s level, then a 10 m/s descent of 200 m
    p = resolve_config("thesis_hold", "missions")
    data = load_yaml(p)
    data["legs"] = [{"type": "hold", "duration_s": 2.0},
                    {"type": "descent", "rate_m_s": 10.0, "by_m": 200.0}]
    app.mission = Mission.from_dict(data, p)
    app.chain.guidance.set_mission(app.mission)
    app.commander = Commander(dataclasses.replace(load_commander_config(), on_arm=on_arm))
    assert app.engage().accepted
    exe.run(duration_s=45.0)
    alt = sim.nav[NAV_ALT]
    if on_arm == Mode.HOLD:
        # held where it was armed: the mission's descent is not flown
        assert app.mode == Mode.HOLD and abs(alt - 5000.0) < 1.0
    else:
        assert app.mode == Mode.HOLD  # the mission ended, then hold
        assert abs(alt - 4800.0) < 2.0


# ------------------------------------------------------------------ failsafes


class _GroundLink:
    """What the link_lost detector reads of the ground link."""

    last_gcs_heartbeat_t = -float("inf")


def test_ground_link_loss_holds_within_its_timeout_and_clears_when_heard_again():
    from flightsw.failsafe import LINK_LOST, load_failsafe_config
    from flightsw.vehicle_port import HeartbeatAge

    fcfg = load_failsafe_config()
    sc = fcfg.sources[0]
    assert sc.name == "link_lost" and sc.action == 1  # hold, as config/vehicle.yaml says
    app, exe, hal, sim = _vehicle(mission_s=60.0)
    port = app.attach_link()
    link = _GroundLink()
    app.watch_ground_link(HeartbeatAge(link, hal))
    assert app.engage().accepted
    exe.run(duration_s=3.0)  # no ground station yet: never heard, never lost
    assert app.mode == Mode.MISSION and app.failsafe.active == 0
    for _ in range(3):  # a station beating at 1 Hz
        link.last_gcs_heartbeat_t = hal.time_s()
        exe.run(duration_s=1.0)
    t_last = link.last_gcs_heartbeat_t
    exe.run(duration_s=fcfg.link_timeout_s + 2.0)  # the station goes silent
    assert app.mode == Mode.HOLD and app.failsafe.active == LINK_LOST
    ev = app.failsafe.events[-1]
    # set on the first tick the heartbeat is older than the timeout
    assert t_last + fcfg.link_timeout_s < ev.t <= t_last + fcfg.link_timeout_s + app.dt + 1e-9
    tr = app.commander.history[-1]
    assert (tr.from_mode, tr.to_mode, tr.t) == (Mode.MISSION, Mode.HOLD, ev.t)
    # reported: a STATUSTEXT for the set, critical (severity 2)
    _, texts = port.events_since(0)
    assert any(sev == 2 and "failsafe link_lost set" in text for sev, text in texts)
    assert not app.commander.set_mode(hal.time_s(), Mode.MISSION, mission_ok=True).accepted
    # heard again: cleared after clear_s of heartbeats, the mode stays hold
    t_back = hal.time_s()
    for _ in range(4):
        link.last_gcs_heartbeat_t = hal.time_s()
        exe.run(duration_s=1.0)
    assert app.failsafe.active == 0 and app.commander.state.failsafe == 0
    assert app.failsafe.events[-1].t == pytest.approx(t_back + sc.clear_s, abs=app.dt + 1e-9)
    assert app.mode == Mode.HOLD
    assert app.commander.set_mode(hal.time_s(), Mode.MISSION, mission_ok=True).accepted


def test_a_control_chain_fault_is_the_task_fault_failsafe():
    from flightsw.failsafe import TASK_FAULT

    app, exe, hal, sim = _vehicle(mission_s=30.0)
    assert app.engage().accepted
    calls = {"n": 0}
    real = app.controller

    def broken(t):
        calls["n"] += 1
        if calls["n"] == 100:
            raise FloatingPointError("controller diverged")
        real(t)

    exe.bind("controller", broken)
    exe.run(duration_s=3.0)
    # the executive isolated the controller and latched the outputs; the health
    # task (the chain's own tasks no longer run) set task_fault and its action
    assert not exe.chain_ok and hal.in_failsafe
    assert app.failsafe.active & TASK_FAULT
    ev = next(e for e in app.failsafe.events if e.source == "task_fault")
    assert ev.set and "controller" in ev.detail and ev.level == 1
    assert app.commander.state.failsafe == 1  # hold, config/vehicle.yaml
    # and in the record the log and telemetry read (published by the health task)
    rec = app.latest
    app.ring.latest(rec)
    assert rec["failsafe_flags"] & TASK_FAULT and rec["failsafe"] == 1
    assert np.array_equal(rec["u_out"], hal.outputs)  # the latched failsafe outputs


def test_a_hold_entered_outside_the_envelopes_margins_is_flown_back_inside_them():
    """The hold's targets when it is entered at the envelope's edge (the flight
    back is guidance's altitude and speed change, tested with the ground's
    DO_CHANGE_ALTITUDE and DO_CHANGE_SPEED)."""
    from flightsw.mission_check import isa_density_sound
    from flightsw.vehicle_port import load_ground_command_config

    app, exe, hal, sim = _vehicle()
    env = app.gate.cfg.envelope
    calls = []
    app.chain.enter_hold = lambda clock, nav, **kw: calls.append(kw)
    nav = np.array(sim.nav)
    rate = load_ground_command_config().climb_rate_m_s
    # inside the margins: the hold of entry, untouched
    app._enter_hold(0.0, nav)
    assert calls[-1] == {}
    # 30 m above the ceiling's margin, at Mach 0.69 (inside the envelope's 0.7)
    top = env.altitude_max_m - env.hold_altitude_margin_m
    nav[NAV_ALT] = top + 30.0
    _, a_top = isa_density_sound(top)
    _, a_in = isa_density_sound(top + 30.0)
    nav[NAV_VT] = 0.69 * a_in
    app._enter_hold(0.0, nav)
    kw = calls[-1]
    assert kw["altitude_m"] == top and kw["climb_rate_m_s"] == rate
    assert kw["airspeed_m_s"] == pytest.approx((env.mach_max - env.hold_mach_margin) * a_top)
    # a ground target is flown as set (it was checked against the envelope)
    app._hold_alt, app._climb_rate = top + 50.0, 1.0
    app._enter_hold(0.0, nav)
    assert calls[-1]["altitude_m"] == top + 50.0 and calls[-1]["climb_rate_m_s"] == 1.0


def test_a_surface_declared_stuck_by_the_ground_is_flown_around_and_reported():
    from flightsw.failsafe import SURFACE_STUCK

    app, exe, hal, sim = _vehicle(mission_s=30.0)
    assert app.chain.detector is not None  # the simulator measures the surfaces
    port = app.attach_link()
    assert app.engage().accepted
    exe.run(duration_s=1.0)
    bad = port.submit("declare_stuck", surface="aileron")
    assert bad.done and bad.result == 2 and "surface must be one of" in bad.reason
    far = port.submit("declare_stuck", surface="flap", position_rad=80 * DEG)
    exe.run(duration_s=0.05)
    assert far.done and far.result == 2 and "outside its travel 0..40 deg" in far.reason
    t = port.submit("declare_stuck", surface="elevon_left")  # where it is now
    exe.run(duration_s=1.0)
    assert t.done and t.result == 0, t.reason
    assert app.chain.stuck_mask == 1 << 1
    rec = app.latest
    app.ring.latest(rec)
    assert rec["stuck"] == 1 << 1 and rec["failsafe_flags"] & SURFACE_STUCK
    assert rec["failsafe"] == 0 and app.mode == Mode.MISSION  # action none: flies on
    _, texts = port.events_since(0)
    assert any("failsafe surface_stuck set (elevon_left)" in text for _, text in texts)
    t = port.submit("clear_stuck", surface="elevon_left")
    exe.run(duration_s=0.5)
    assert t.done and t.result == 0 and app.chain.stuck_mask == 0
    assert not app.failsafe.active & SURFACE_STUCK


def test_declared_stuck_surfaces_config_errors_name_the_key():
    from flightsw.vehicle import parse_declared_stuck
    from src_common.config import ConfigError

    ok = {"stuck_surfaces": {"declared": [{"surface": "flap", "position_deg": 10.0}]}}
    assert parse_declared_stuck(ok, "v.yaml") == (("flap", pytest.approx(10 * DEG)),)
    for declared, key in (
            ([{"surface": "aileron", "position_deg": 0.0}], "declared[0].surface"),
            ([{"surface": "flap", "position_deg": "x"}], "declared[0].position_deg"),
            ([{"surface": "flap", "position_deg": 1.0}, {"surface": "flap",
                                                          "position_deg": 2.0}],
             "declared[1].surface"),
            ([{"surface": "flap", "position_deg": 10**400}], "declared[0].position_deg"),
            ("flap", "stuck_surfaces.declared")):
        with pytest.raises(ConfigError, match=key.replace("[", r"\[").replace("]", r"\]")):
            parse_declared_stuck({"stuck_surfaces": {"declared": declared}}, "v.yaml")
