"""Commander: every transition and every refusal, with its reason."""

from __future__ import annotations

import math
import threading
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

from flightsw.commander import (
    ACTION_NAMES,
    MODE_NAMES,
    Cause,
    Commander,
    FailsafeAction,
    InAirConfig,
    Mode,
    ResultCode,
    in_air,
    in_air_nav,
    load_commander_config,
    mode_from_name,
    parse_commander_config,
)
from flightsw.prearm import CHECK_NAMES, Check, PrearmReport
from src_common.config import ConfigError
from src_common.state import N_NAV, NAV_ALT, NAV_VT

HOLD, MISSION, STANDBY, TERMINATE = Mode.HOLD, Mode.MISSION, Mode.STANDBY, Mode.TERMINATE
FS_HOLD, FS_TERM = FailsafeAction.HOLD, FailsafeAction.TERMINATE


def cfg_dict(**over) -> dict:
    c = {
        "on_arm": "mission",
        "in_air": {"min_airspeed_m_s": 15.0, "min_height_m": 5.0, "ground_altitude_m": 100.0},
        "termination": {"rudder_deg": 10.0, "elevon_left_deg": 20.0, "elevon_right_deg": -15.0,
                        "flap_deg": 30.0, "throttle": 0.25},
        "history": 64,
    }
    c.update(over)
    return {"commander": c}


def make(**over) -> Commander:
    return Commander(parse_commander_config(cfg_dict(**over), "test.yaml"), t0=0.0)


def report(failed: dict[str, str] | None = None, required=CHECK_NAMES) -> PrearmReport:
    failed = failed or {}
    return PrearmReport(tuple(Check(n, n not in failed, failed.get(n, "fine"))
                              for n in CHECK_NAMES), tuple(required))


ALL_OK = report()


def armed(mode: Mode = HOLD, t: float = 1.0, **over) -> Commander:
    c = make(on_arm="hold" if mode == HOLD else "mission", **over)
    assert c.arm(t, ALL_OK).accepted
    c.tick(t)
    assert c.mode == mode
    return c


# ------------------------------------------------------------------ contracts


def test_mode_names_contract():
    assert MODE_NAMES == ("standby", "mission", "hold", "terminate")
    assert [MODE_NAMES[m] for m in Mode] == [m.name.lower() for m in Mode]
    assert mode_from_name(" Hold ") == HOLD
    with pytest.raises(ValueError, match="unknown mode 'land'"):
        mode_from_name("land")
    assert ACTION_NAMES == ("none", "hold", "terminate")
    assert FailsafeAction.NONE < FS_HOLD < FS_TERM


def test_result_codes_are_mav_result():
    from pymavlink.dialects.v20 import common as mav

    for code in ResultCode:
        assert code == getattr(mav, f"MAV_RESULT_{code.name}")


def test_initial_state_is_standby():
    c = make()
    st = c.tick(0.01)
    assert (st.mode, st.armed, st.changed, c.armed) == (STANDBY, False, False, False)
    assert c.history == () and c.last_seq == 0


# ------------------------------------------------------------------ arm


def test_arm_enters_mission_at_the_next_tick():
    c = make()
    r = c.arm(2.0, ALL_OK)
    assert (r.accepted, r.code, r.reason) == (True, ResultCode.ACCEPTED, "armed: mission")
    assert c.mode == STANDBY and c.pending  # not before the tick
    st = c.tick(2.01)
    assert (st.mode, st.armed, st.changed, st.mode_since_t) == (MISSION, True, True, 2.01)
    (ev,) = c.history
    assert (ev.seq, ev.t, ev.t_request, ev.from_mode, ev.to_mode, ev.kind) == (
        1, 2.01, 2.0, STANDBY, MISSION, Cause.ARM)
    assert str(ev) == "2.01 s: standby -> mission (armed: mission)"
    st = c.tick(2.02)
    assert (st.mode, st.changed, st.mode_since_t) == (MISSION, False, 2.01)


def test_arm_enters_hold_without_a_valid_mission_or_when_configured():
    c = make()  # mission_valid only advisory here: the arm goes on, into hold
    rep = report({"mission_valid": "no mission loaded"},
                 required=[n for n in CHECK_NAMES if n != "mission_valid"])
    assert c.arm(0.0, rep).reason == "armed: hold"
    assert c.tick(0.0).mode == HOLD
    c = make(on_arm="hold")
    assert c.arm(0.0, ALL_OK).reason == "armed: hold"
    assert c.tick(0.0).mode == HOLD


@pytest.mark.parametrize("name", CHECK_NAMES)
def test_arm_refused_for_each_check_alone(name):
    c = make()
    r = c.arm(0.0, report({name: "broken on purpose"}))
    assert not r.accepted and r.code == ResultCode.TEMPORARILY_REJECTED
    assert f"{name}: broken on purpose" in r.reason
    assert all(n not in r.reason for n in CHECK_NAMES if n != name)
    assert not c.pending and c.tick(0.01).mode == STANDBY and c.history == ()


def test_arm_refusal_names_every_failed_check():
    r = make().arm(0.0, report({"nav_valid": "stale", "in_envelope": "Mach 0.9"}))
    assert r.reason == "pre-arm failed: nav_valid: stale; in_envelope: Mach 0.9"


def test_arm_when_armed_changes_nothing():
    c = armed(HOLD)
    r = c.arm(2.0, ALL_OK)
    assert (r.accepted, r.reason) == (False, "already armed")
    assert not c.pending and len(c.history) == 1


# ------------------------------------------------------------------ disarm


def test_disarm_on_the_ground():
    c = armed(MISSION)
    r = c.disarm(3.0, in_air=False)
    assert (r.accepted, r.reason) == (True, "disarmed")
    assert c.mode == MISSION  # until the tick
    st = c.tick(3.01)
    assert (st.mode, st.armed, st.changed) == (STANDBY, False, True)
    assert c.history[-1].kind == Cause.DISARM


def test_disarm_in_the_air_refused_forced_honoured():
    c = armed(HOLD)
    r = c.disarm(3.0, in_air=True)
    assert (r.accepted, r.code, r.reason) == (
        False, ResultCode.TEMPORARILY_REJECTED, "in the air: use a forced disarm")
    assert not c.pending and c.tick(3.01).mode == HOLD
    r = c.disarm(4.0, in_air=True, force=True)
    assert (r.accepted, r.reason) == (True, "forced disarm in the air")
    assert c.tick(4.01).mode == STANDBY
    assert c.history[-1].kind == Cause.FORCED_DISARM


def test_disarm_when_disarmed_changes_nothing():
    c = make()
    r = c.disarm(0.0, in_air=False)
    assert (r.accepted, r.reason) == (False, "already disarmed")
    assert not c.pending


# ------------------------------------------------------------------ set_mode


def test_set_mode_refusals():
    c = make()
    cases = [
        (dict(mode=MISSION), ResultCode.TEMPORARILY_REJECTED, "no valid mission loaded"),
        (dict(mode=TERMINATE), ResultCode.DENIED, "terminate needs confirm"),
        (dict(mode=7), ResultCode.UNSUPPORTED, "unknown mode 7"),
        (dict(mode=STANDBY), ResultCode.ACCEPTED, "already in standby"),
    ]
    for kw, code, reason in cases:
        r = c.set_mode(0.0, **kw)
        assert (r.accepted, r.code, r.reason) == (False, code, reason), kw
    c = armed(HOLD)
    for kw, code, reason in [
        (dict(mode=STANDBY), ResultCode.DENIED, "standby only by disarm"),
        (dict(mode=MISSION), ResultCode.TEMPORARILY_REJECTED, "no valid mission loaded"),
        (dict(mode=HOLD), ResultCode.ACCEPTED, "already in hold"),
    ]:
        r = c.set_mode(2.0, **kw)
        assert (r.accepted, r.code, r.reason) == (False, code, reason), kw
    assert not c.pending and len(c.history) == 1


def test_set_mode_hold_mission_hold():
    c = armed(HOLD)
    r = c.set_mode(2.0, MISSION, mission_ok=True)
    assert (r.accepted, r.reason) == (True, "mission commanded")
    st = c.tick(2.01)
    assert (st.mode, st.changed, st.mode_since_t) == (MISSION, True, 2.01)
    assert c.set_mode(3.0, HOLD).reason == "hold commanded"
    st = c.tick(3.01)
    assert (st.mode, st.changed) == (HOLD, True)
    assert [e.kind for e in c.history] == [Cause.ARM, Cause.COMMAND, Cause.COMMAND]


def test_terminate_by_confirmed_command_and_latched():
    c = armed(MISSION)
    r = c.set_mode(5.0, TERMINATE, confirm=True)
    assert (r.accepted, r.reason) == (True, "terminate commanded")
    st = c.tick(5.01)
    assert (st.mode, st.armed, st.changed) == (TERMINATE, True, True)
    latched = "terminate is latched: only a disarm on the ground leaves it"
    for mode in (HOLD, MISSION, STANDBY):
        r = c.set_mode(6.0, mode, mission_ok=True)
        assert (r.accepted, r.code, r.reason) == (False, ResultCode.DENIED, latched)
    for force in (False, True):
        r = c.disarm(6.0, in_air=True, force=force)
        assert (r.accepted, r.reason) == (False, latched)
    assert c.arm(6.0, ALL_OK).reason == "already armed"
    assert not c.pending and c.tick(6.01).mode == TERMINATE
    assert c.disarm(7.0, in_air=False).accepted
    assert c.tick(7.01).mode == STANDBY
    assert c.arm(8.0, ALL_OK).accepted  # a new flight after the latch was released on the ground


def test_terminate_from_standby_with_confirm():
    c = make()
    assert c.set_mode(0.0, TERMINATE, confirm=True).accepted
    assert c.tick(0.01).mode == TERMINATE


def test_termination_outputs_in_actuator_order():
    c = make()
    d = math.pi / 180
    np.testing.assert_allclose(c.termination_outputs, [10 * d, 20 * d, -15 * d, 30 * d, 0.25])
    with pytest.raises(ValueError):
        c.termination_outputs[0] = 0.0


# ------------------------------------------------------------------ mission end


def test_mission_end_enters_hold_never_disarms():
    c = armed(MISSION)
    r = c.mission_finished(100.0)
    assert (r.accepted, r.reason) == (True, "mission finished")
    st = c.tick(100.01)
    assert (st.mode, st.armed, st.changed) == (HOLD, True, True)
    assert c.history[-1].kind == Cause.MISSION_FINISHED
    r = c.mission_finished(101.0)
    assert (r.accepted, r.reason) == (False, "not in mission mode")
    assert not c.pending


# ------------------------------------------------------------------ failsafe


def test_failsafe_escalates_in_order_of_severity():
    c = armed(MISSION)
    assert not c.failsafe(2.0, FailsafeAction.NONE, "nothing").accepted
    r = c.failsafe(3.0, FS_HOLD, "link lost")
    assert (r.accepted, r.reason) == (True, "failsafe hold: link lost")
    st = c.tick(3.01)
    assert (st.mode, st.changed, st.failsafe) == (HOLD, True, FS_HOLD)
    ev = c.history[-1]
    assert (ev.kind, ev.from_mode, ev.to_mode, ev.failsafe) == (
        Cause.FAILSAFE, MISSION, HOLD, FS_HOLD)
    r = c.failsafe(4.0, FS_HOLD, "link lost again")
    assert (r.accepted, r.reason) == (False, "failsafe: not an escalation (ignored)")
    assert c.failsafe(5.0, FS_TERM, "task fault").accepted
    assert c.tick(5.01).mode == TERMINATE
    assert not c.failsafe(6.0, FS_HOLD, "late hold").accepted  # hold while terminating
    assert not c.pending and c.tick(6.01).mode == TERMINATE


def test_failsafe_hold_while_commanded_terminate_is_ignored():
    c = armed(HOLD)
    c.set_mode(2.0, TERMINATE, confirm=True)
    c.tick(2.01)
    assert not c.failsafe(3.0, FS_HOLD, "link lost").accepted
    assert not c.pending


def test_failsafe_hold_in_hold_raises_the_level_and_blocks_mission_until_cleared():
    c = armed(HOLD)
    assert c.failsafe(2.0, FS_HOLD, "link lost").accepted
    st = c.tick(2.01)
    assert (st.mode, st.changed, st.failsafe) == (HOLD, False, FS_HOLD)
    r = c.set_mode(3.0, MISSION, mission_ok=True)
    assert (r.accepted, r.code, r.reason) == (
        False, ResultCode.TEMPORARILY_REJECTED, "failsafe hold in force (link lost)")
    r = c.failsafe_clear(4.0, "link back")
    assert (r.accepted, r.reason) == (True, "failsafe cleared: link back")
    st = c.tick(4.01)
    assert (st.mode, st.failsafe) == (HOLD, FailsafeAction.NONE)
    assert c.history[-1].kind == Cause.FAILSAFE_CLEAR
    assert c.set_mode(5.0, MISSION, mission_ok=True).accepted
    assert not c.failsafe_clear(6.0, "again").accepted


def test_failsafe_sources_swapping_at_one_level_refresh_the_reason():
    c = armed(HOLD)
    c.failsafe(2.0, FS_HOLD, "link_lost")
    c.tick(2.01)
    # link_lost clears while surface_stuck (also hold) holds: same level, new reason
    r = c.failsafe_reason_update(3.0, "surface_stuck: elevon_left")
    assert (r.accepted, r.reason) == (True, "failsafe hold: surface_stuck: elevon_left")
    st = c.tick(3.01)
    assert (st.mode, st.changed, st.failsafe) == (HOLD, False, FS_HOLD)
    assert c.history[-1].kind == Cause.FAILSAFE and c.history[-1].failsafe == FS_HOLD
    r = c.set_mode(4.0, MISSION, mission_ok=True)
    assert r.reason == "failsafe hold in force (surface_stuck: elevon_left)"
    assert not c.failsafe_reason_update(5.0, "surface_stuck: elevon_left").accepted
    c.failsafe_clear(6.0, "gone")
    c.tick(6.01)
    assert not c.failsafe_reason_update(7.0, "anything").accepted  # none in force
    assert not c.pending


def test_failsafe_never_arms():
    c = make()
    assert c.failsafe(1.0, FS_HOLD, "link lost").accepted
    st = c.tick(1.01)
    assert (st.mode, st.armed, st.failsafe) == (STANDBY, False, FS_HOLD)
    assert c.arm(2.0, ALL_OK).reason == "armed: hold"  # not mission while a hold is in force
    c = make()
    c.failsafe(1.0, FS_TERM, "task fault")
    assert c.tick(1.01).mode == STANDBY
    r = c.arm(2.0, ALL_OK)
    assert (r.accepted, r.code, r.reason) == (
        False, ResultCode.DENIED, "failsafe terminate in force (task fault)")


# ------------------------------------------------------------------ ticks


def test_requests_in_one_tick_validate_against_the_pending_state():
    c = make()
    assert c.arm(1.0, ALL_OK).accepted
    assert c.set_mode(1.001, HOLD).accepted  # armed once the arm applies
    st = c.tick(1.01)
    assert (st.mode, st.changed) == (HOLD, True)
    assert [(e.from_mode, e.to_mode, e.t) for e in c.history] == [
        (STANDBY, MISSION, 1.01), (MISSION, HOLD, 1.01)]
    # hold -> mission -> hold between two ticks: the chain never left hold
    c.set_mode(2.0, MISSION, mission_ok=True)
    c.set_mode(2.001, HOLD)
    st = c.tick(2.01)
    assert (st.mode, st.changed, st.mode_since_t) == (HOLD, False, 1.01)
    # arm then disarm on the ground within one tick
    c = make()
    c.arm(1.0, ALL_OK)
    c.disarm(1.001, in_air=False)
    st = c.tick(1.01)
    assert (st.mode, st.changed, len(c.history)) == (STANDBY, False, 2)


def test_history_is_bounded_and_readable_by_sequence():
    c = make(history=3)
    c.arm(0.0, ALL_OK)
    c.tick(0.0)
    for k in range(4):
        c.set_mode(1.0 + k, HOLD if k % 2 == 0 else MISSION, mission_ok=True)
        c.tick(1.0 + k)
    assert [e.seq for e in c.history] == [3, 4, 5] and c.last_seq == 5
    assert [e.seq for e in c.events_since(4)] == [5]
    assert c.events_since(5) == ()


def test_tick_without_requests_does_not_allocate():
    c = armed(MISSION)
    c.tick(1.0)
    here = str(Path(__file__).resolve().parent.parent.parent / "flightsw" / "commander.py")
    tracemalloc.start()
    try:
        before = tracemalloc.take_snapshot()
        for _ in range(2000):
            c.tick(1.5)
        after = tracemalloc.take_snapshot()
    finally:
        tracemalloc.stop()
    flt = [tracemalloc.Filter(True, here)]
    diff = after.filter_traces(flt).compare_to(before.filter_traces(flt), "lineno")
    assert sum(d.size_diff for d in diff) == 0, diff[:3]
    assert sum(d.count_diff for d in diff) == 0


def test_commands_from_another_thread():
    c = armed(HOLD)
    accepted = []

    def link() -> None:
        for k in range(400):
            r = c.set_mode(2.0, MISSION if k % 2 == 0 else HOLD, mission_ok=True)
            accepted.append(r.accepted)

    th = threading.Thread(target=link)
    th.start()
    t = 2.0
    while th.is_alive():
        c.tick(t)
        t += 0.01
    th.join()
    c.tick(t)
    assert all(accepted) and c.last_seq == 1 + len(accepted)
    assert c.mode == HOLD and not c.pending


def test_reset_returns_to_standby_at_once():
    c = armed(MISSION)
    c.failsafe(2.0, FS_HOLD, "link lost")
    c.reset(3.0, "simulator reset")
    assert (c.mode, c.state.failsafe, c.pending) == (STANDBY, FailsafeAction.NONE, False)
    assert c.history[-1].kind == Cause.RESET
    assert c.arm(4.0, ALL_OK).reason == "armed: mission"


def test_non_finite_time_is_a_caller_error():
    with pytest.raises(ValueError, match="time must be finite"):
        make().arm(math.nan, ALL_OK)


# ------------------------------------------------------------------ in air


def test_in_air_decision():
    cfg = InAirConfig(min_airspeed_m_s=15.0, min_height_m=5.0, ground_altitude_m=100.0)
    assert in_air(15.1, 0.0, cfg) and in_air(0.0, 5.1, cfg)
    assert not in_air(15.0, 5.0, cfg) and not in_air(0.0, 0.0, cfg)
    assert in_air(math.nan, 0.0, cfg) and in_air(0.0, math.inf, cfg)
    nav = np.zeros(N_NAV)
    nav[NAV_VT], nav[NAV_ALT] = 3.0, 104.0  # 4 m above the 100 m ground
    assert not in_air_nav(nav, cfg)
    assert in_air_nav(nav, cfg, ground_altitude_m=90.0)
    nav[NAV_ALT] = math.nan
    assert in_air_nav(nav, cfg)


# ------------------------------------------------------------------ config


def test_repo_config_loads():
    cfg = load_commander_config()
    assert cfg.source.endswith("vehicle.yaml")
    assert cfg.termination_outputs.shape == (5,)
    assert 0.0 <= cfg.termination_outputs[4] <= 1.0


@pytest.mark.parametrize("over, key", [
    (dict(on_arm="fly"), "commander.on_arm"),
    (dict(history=0), "commander.history"),
    (dict(in_air={"min_airspeed_m_s": 15.0, "min_height_m": 5.0}),
     "commander.in_air.ground_altitude_m"),
    (dict(termination={"rudder_deg": 0, "elevon_left_deg": 0, "elevon_right_deg": 0,
                       "flap_deg": 0, "throttle": 1.5}), "commander.termination.throttle"),
    (dict(termination={"rudder_deg": 0, "elevon_left_deg": 0, "elevon_right_deg": 0,
                       "flap_deg": 0, "throttle": 0, "aileron_deg": 3}),
     "commander.termination.aileron_deg"),
    (dict(termination={"rudder_deg": 0, "elevon_left_deg": 0, "elevon_right_deg": 0,
                       "throttle": 0}), "commander.termination.flap_deg"),
    (dict(failsafe_actions={"link_lost": "hold"}), "commander.failsafe_actions"),
    (dict(mode="x"), "commander.mode"),
])
def test_config_errors_name_file_and_key(tmp_path, over, key):
    import yaml

    p = tmp_path / "vehicle.yaml"
    p.write_text(yaml.safe_dump(cfg_dict(**over)))
    with pytest.raises(ConfigError) as exc:
        load_commander_config(p)
    assert exc.value.key == key and str(p) in str(exc.value)


def test_config_missing_section(tmp_path):
    p = tmp_path / "v.yaml"
    p.write_text("prearm: {}\n")
    with pytest.raises(ConfigError, match="key 'commander': missing section"):
        load_commander_config(p)


def test_a_mode_set_in_standby_is_what_the_next_arm_engages():
    # QGroundControl's "start mission": set the mode, then arm
    c = make(on_arm="hold")
    r = c.set_mode(0.0, MISSION, mission_ok=True)
    assert (r.accepted, r.code, r.reason) == (True, ResultCode.ACCEPTED,
                                              "mission selected: arming engages it")
    assert c.mode == STANDBY and not c.pending and c.state.arm_mode == MISSION
    assert c.last_seq == 0  # a selection is not a transition
    assert c.arm(1.0, ALL_OK).reason == "armed: mission"
    c.tick(1.0)
    assert c.mode == MISSION and c.state.arm_mode == STANDBY  # the arm used it up
    # hold selected over on_arm mission; a disarm clears a selection
    c = make(on_arm="mission")
    assert c.set_mode(0.0, HOLD).accepted
    assert c.arm(1.0, ALL_OK).reason == "armed: hold"
    c.tick(1.0)
    assert c.mode == HOLD
    assert c.disarm(2.0, in_air=False).accepted
    c.tick(2.0)
    assert c.state.arm_mode == STANDBY
    assert c.arm(3.0, ALL_OK).reason == "armed: mission"  # on_arm again


def test_a_selected_mission_still_needs_a_valid_mission_and_no_failsafe_at_the_arm():
    c = make(on_arm="hold")
    assert c.set_mode(0.0, MISSION, mission_ok=True).accepted
    r = c.arm(1.0, report({"mission_valid": "no mission loaded"}, required=("nav_valid",)))
    assert r.reason == "armed: hold"
