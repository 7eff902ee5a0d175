"""The failsafe state machine, transition by transition, and its invariants (hypothesis)."""

from __future__ import annotations

import math

import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from flightsw.commander import FailsafeAction
from flightsw.failsafe import (
    LINK_LOST,
    NAV_LOST,
    SOURCES,
    SURFACE_STUCK,
    TASK_FAULT,
    FailsafeMachine,
    link_lost,
    load_failsafe_config,
    parse_failsafe_config,
    source_names,
)
from src_common.config import ConfigError

NONE, HOLD, TERM = FailsafeAction.NONE, FailsafeAction.HOLD, FailsafeAction.TERMINATE


def cfg_dict(nav_action="terminate", **over) -> dict:
    fs = {
        "link_lost": {"timeout_s": 5.0, "trigger_s": 0.0, "clear_s": 2.0, "action": "hold"},
        "nav_lost": {"trigger_s": 0.0, "clear_s": 1.0},
        "task_fault": {"trigger_s": 0.5, "clear_s": 1.0, "action": "terminate"},
        "surface_stuck": {"trigger_s": 0.0, "clear_s": 0.0, "action": "none"},
        "history": 8,
    }
    for k, v in over.items():
        fs[k] = v
    return {"failsafe": fs, "navgate": {"action": nav_action}}


def machine(**kw) -> FailsafeMachine:
    return FailsafeMachine(parse_failsafe_config(cfg_dict(**kw)))


# ------------------------------------------------------------------ detector


def test_link_lost_counts_only_after_a_first_heartbeat_and_after_the_timeout():
    assert not link_lost(math.inf, 5.0)  # never heard: never lost
    assert not link_lost(5.0, 5.0)  # exactly the timeout: not yet
    assert link_lost(5.01, 5.0)
    assert not link_lost(0.0, 5.0)


class _Link:
    last_gcs_heartbeat_t = -math.inf


class _Hal:
    lockstep = False
    speed = 1.0


def test_heartbeat_age_on_the_vehicle_clock_and_in_lockstep_on_the_stations():
    from flightsw.vehicle_port import HeartbeatAge

    link, hal, wall = _Link(), _Hal(), [100.0]
    age = HeartbeatAge(link, hal, lambda: wall[0])
    assert age(3.0) == math.inf  # never heard
    link.last_gcs_heartbeat_t = 2.0
    age.observe(3.5)  # real time at speed 1: nothing to observe
    assert age(3.5) == 1.5  # HAL time since the heartbeat
    assert age(1.0) == 0.0  # HAL time moved back (a reset): not negative
    hal.lockstep = True  # lockstep: simulated time runs 10x here, the station's 1x
    assert age(3.5) == math.inf  # not observed yet on the stations' clock
    age.observe(3.5)
    assert age(3.5) == 0.0  # the heartbeat is new to this clock: age 0 from now
    wall[0] = 100.4
    age.observe(7.5)
    assert age(7.5) == pytest.approx(0.4)  # 4 s simulated, 0.4 s of the station's time
    wall[0] = 100.9
    assert age(7.9) == pytest.approx(0.4)  # the tick reads the stored age, no clock
    link.last_gcs_heartbeat_t = 7.6
    wall[0] = 101.0
    age.observe(7.7)
    assert age(7.7) == 0.0
    wall[0] = 106.5
    age.observe(60.0)
    assert age(60.0) == pytest.approx(5.5)
    hal.lockstep, hal.speed = False, 4.0  # real time at 4x: the stations' clock too
    wall[0] = 107.5
    age.observe(64.0)
    assert age(64.0) == pytest.approx(6.5)
    hal.speed = 1.0
    assert HeartbeatAge(link, hal)(60.0) == pytest.approx(52.4)  # no wall clock: HAL time


# --------------------------------------------------------------- transitions


def test_steady_and_nothing_set():
    m = machine()
    assert not m.update(0.0, 0)
    assert m.active == 0 and m.level == NONE and m.event_count == 0


def test_a_source_with_no_trigger_delay_is_set_at_once_with_its_action():
    m = machine()
    assert m.update(3.0, LINK_LOST, lambda n: "no heartbeat 5 s")
    assert m.active == LINK_LOST and m.level == HOLD
    ev = m.events[-1]
    assert (ev.t, ev.source, ev.set, ev.level_before, ev.level) == (
        3.0, "link_lost", True, NONE, HOLD)
    assert "no heartbeat 5 s" in str(ev) and "action hold" in str(ev)
    assert m.reason() == "link_lost: no heartbeat 5 s"


def test_trigger_delay_set_only_after_the_condition_held_that_long():
    m = machine()
    assert not m.update(1.0, TASK_FAULT)
    assert not m.update(1.49, TASK_FAULT)
    assert m.active == 0
    assert m.update(1.5, TASK_FAULT)
    assert m.active == TASK_FAULT and m.level == TERM


def test_a_condition_gone_before_its_trigger_delay_sets_nothing():
    m = machine()
    m.update(1.0, TASK_FAULT)
    assert not m.update(1.2, 0)
    assert not m.update(5.0, 0)  # the timer was stopped
    assert m.active == 0 and m.event_count == 0
    # and it starts again from the next occurrence, not the first
    m.update(6.0, TASK_FAULT)
    assert not m.update(6.4, TASK_FAULT)
    assert m.update(6.5, TASK_FAULT)


def test_clear_needs_the_condition_gone_for_clear_s():
    m = machine()
    m.update(0.0, LINK_LOST)
    assert not m.update(10.0, 0)
    assert not m.update(11.99, 0)
    assert m.update(12.0, 0)
    assert m.active == 0 and m.level == NONE
    ev = m.events[-1]
    assert (ev.source, ev.set, ev.level_before, ev.level) == ("link_lost", False, HOLD, NONE)


def test_a_condition_back_during_its_clear_delay_keeps_the_source_set():
    m = machine()
    m.update(0.0, LINK_LOST)
    m.update(10.0, 0)
    assert not m.update(11.0, LINK_LOST)  # a heartbeat gap again
    assert not m.update(13.0, LINK_LOST)
    assert m.active == LINK_LOST and m.event_count == 1


def test_level_is_the_most_severe_source_in_force_and_falls_as_they_clear():
    m = machine()
    m.update(0.0, LINK_LOST | SURFACE_STUCK)
    assert m.level == HOLD and source_names(m.active) == ["link_lost", "surface_stuck"]
    m.update(1.0, LINK_LOST | SURFACE_STUCK | NAV_LOST)
    assert m.level == TERM
    m.update(2.0, LINK_LOST | SURFACE_STUCK)
    m.update(3.0, LINK_LOST | SURFACE_STUCK)  # nav_lost clears after 1 s
    assert m.level == HOLD and not m.active & NAV_LOST
    ev = m.events[-1]
    assert (ev.source, ev.set, ev.level_before, ev.level) == ("nav_lost", False, TERM, HOLD)


def test_nav_lost_takes_the_nav_gates_action():
    assert machine(nav_action="terminate").cfg.action("nav_lost") == TERM
    assert machine(nav_action="hold_trim").cfg.action("nav_lost") == HOLD


def test_a_none_action_source_is_reported_but_raises_no_level():
    m = machine()
    assert m.update(0.0, SURFACE_STUCK, lambda n: "elevon_left")
    assert m.active == SURFACE_STUCK and m.level == NONE
    assert m.events[-1].set and "elevon_left" in str(m.events[-1])


def test_two_sources_set_on_one_update_give_two_events_in_bit_order():
    m = machine()
    m.update(0.0, LINK_LOST | NAV_LOST)
    assert [e.source for e in m.events] == ["link_lost", "nav_lost"]
    assert [e.level for e in m.events] == [HOLD, TERM]


def test_events_since_and_history_bound():
    m = machine()
    for k in range(10):
        m.update(2.0 * k, SURFACE_STUCK if k % 2 == 0 else 0)
    assert m.event_count == 10 and len(m.events) == 8  # history 8
    assert [e.set for e in m.events_since(8)] == [True, False]
    assert m.events_since(10) == ()


def test_time_must_be_finite_when_anything_is_timed():
    m = machine()
    with pytest.raises(ValueError, match="finite"):
        m.update(math.nan, LINK_LOST)


# --------------------------------------------------------------- invariants


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(st.floats(0.0, 3.0), st.integers(0, (1 << len(SOURCES)) - 1)),
                min_size=1, max_size=60))
def test_invariants_on_any_sequence(steps):
    """For any sequence of raw conditions: the level is the max action of the
    sources set; a source is set only after its condition held trigger_s and
    cleared only after it was gone clear_s; events alternate per source."""
    m = machine()
    cfg = m.cfg
    t = 0.0
    since = [None] * len(SOURCES)  # when the raw condition last changed
    prev_raw = 0
    last_set: dict[str, bool] = {}
    for dt, raw in steps:
        t += dt
        for i in range(len(SOURCES)):
            if (raw ^ prev_raw) >> i & 1 or since[i] is None:
                since[i] = t
        before = m.event_count
        m.update(t, raw)
        for ev in m.events_since(before):
            i = SOURCES.index(ev.source)
            sc = cfg.sources[i]
            held = t - since[i]
            assert held >= (sc.trigger_s if ev.set else sc.clear_s) - 1e-12
            assert bool(raw >> i & 1) == ev.set
            assert last_set.get(ev.source, False) != ev.set  # set, clear, set ...
            last_set[ev.source] = ev.set
        want = max([cfg.sources[i].action for i in range(len(SOURCES)) if m.active >> i & 1],
                   default=NONE)
        assert m.level == want
        # a source whose raw condition agrees with its state has no timer left
        for i in range(len(SOURCES)):
            if (raw >> i & 1) == (m.active >> i & 1):
                assert not m._pending >> i & 1
        prev_raw = raw


# ------------------------------------------------------------------ config


def test_repo_config_loads():
    cfg = load_failsafe_config()
    assert [s.name for s in cfg.sources] == list(SOURCES)
    assert cfg.link_timeout_s > 0 and cfg.source.endswith("vehicle.yaml")


@pytest.mark.parametrize("over, key", [
    ({"link_lost": {"timeout_s": 5.0, "trigger_s": 0.0, "clear_s": 2.0, "action": "land"}},
     "failsafe.link_lost.action"),
    ({"link_lost": {"timeout_s": 0.0, "trigger_s": 0.0, "clear_s": 2.0, "action": "hold"}},
     "failsafe.link_lost.timeout_s"),
    ({"nav_lost": {"trigger_s": 0.0, "clear_s": 1.0, "action": "hold"}},
     "failsafe.nav_lost.action"),
    ({"task_fault": {"trigger_s": -1.0, "clear_s": 1.0, "action": "hold"}},
     "failsafe.task_fault.trigger_s"),
    ({"gps_lost": {}}, "failsafe.gps_lost"),
])
def test_config_errors_name_file_and_key(tmp_path, over, key):
    p = tmp_path / "vehicle.yaml"
    p.write_text(yaml.safe_dump(cfg_dict(**over)))
    with pytest.raises(ConfigError) as exc:
        load_failsafe_config(p)
    assert str(p) in str(exc.value) and key in str(exc.value)
