"""Property-based tests (hypothesis) of the validators hostile input reaches.

Missions (from YAML or uploaded as MISSION_ITEM_INTs), the mission-item
mapping and the vehicle config: for any input the validator either accepts
something that keeps its own invariants, or refuses with its one error type
naming where; never another exception (a TypeError, a KeyError, an
OverflowError would be a crash on the link's thread or a traceback for a
user).
"""

from __future__ import annotations

import copy
import math

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from flightsw.commander import parse_commander_config
from flightsw.failsafe import parse_failsafe_config
from flightsw.guidance import Mission
from flightsw.health import parse_health_config
from flightsw.mission_check import LiftTable, check_mission
from flightsw.navgate import load_envelope, parse_envelope, parse_navgate_config
from src_common.config import ConfigError, config_dir, load_airframe, load_yaml, resolve_config
from src_common.mission_items import (
    Home,
    MissionItem,
    MissionItemError,
    items_to_mission,
    mission_to_items,
)

MISSION_PATH = resolve_config("default", "missions")
MISSION = load_yaml(MISSION_PATH)
VEHICLE_PATH = config_dir() / "vehicle.yaml"
VEHICLE = load_yaml(VEHICLE_PATH)
HOME = Home(45.0, 0.0, 0.0)

#: values an attacker or a typo puts in a field
junk = st.one_of(
    st.none(), st.booleans(), st.integers(-10**12, 10**12),
    st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=8),
    st.lists(st.integers(), max_size=3), st.dictionaries(st.text(max_size=4), st.integers(),
                                                         max_size=2))


def _paths(d, prefix=()):
    """Every key path of a nested mapping/list (leaves and inner nodes)."""
    if isinstance(d, dict):
        for k, v in d.items():
            yield prefix + (k,)
            yield from _paths(v, prefix + (k,))
    elif isinstance(d, list):
        for i, v in enumerate(d):
            yield prefix + (i,)
            yield from _paths(v, prefix + (i,))


def _mutated(base: dict, paths: list, edits) -> dict:
    d = copy.deepcopy(base)
    for (k, value, delete) in edits:
        path = paths[k % len(paths)]
        node = d
        try:
            for p in path[:-1]:
                node = node[p]
            if delete and isinstance(node, dict):
                del node[path[-1]]
            else:
                node[path[-1]] = value
        except (KeyError, IndexError, TypeError):
            pass  # the path went away with an earlier edit
    return d


edits = st.lists(st.tuples(st.integers(0, 10**6), junk, st.booleans()), min_size=1, max_size=4)
M_PATHS = list(_paths(MISSION))
V_PATHS = list(_paths(VEHICLE))


@pytest.fixture(scope="module")
def lift():
    return LiftTable.for_airframe(load_airframe("default"))


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(edits)
def test_a_mission_is_accepted_with_its_invariants_or_refused_naming_the_key(e):
    data = _mutated(MISSION, M_PATHS, e)
    try:
        m = Mission.from_dict(data, MISSION_PATH)
    except ConfigError as exc:
        assert str(MISSION_PATH) in str(exc)
        return
    # accepted: what guidance will fly is finite and inside the mission's limits
    st_ = m.start
    assert all(math.isfinite(float(v)) for v in st_.values())
    assert st_["airspeed_m_s"] > 0
    lim = m.limits
    assert lim.min_altitude_m <= st_["altitude_m"] <= lim.max_altitude_m
    assert m.legs and all(math.isfinite(leg.duration_s) and leg.duration_s > 0
                          for leg in m.legs)
    assert all(math.isfinite(v) for leg in m.legs for v in (
        leg.alt_rate_m_s, leg.alt_change_m, leg.turn_rate_rad_s, leg.heading_change_rad))


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                 HealthCheck.function_scoped_fixture])
@given(edits)
def test_the_envelope_check_of_any_valid_mission_returns_a_verdict(lift, e):
    """The vehicle's check of an uploaded mission: a list of problems, never a crash."""
    data = _mutated(MISSION, M_PATHS, e)
    try:
        m = Mission.from_dict(data, MISSION_PATH)
    except ConfigError:
        return
    bad = check_mission(m, load_airframe("default"), load_envelope(), lift)
    assert isinstance(bad, list)
    assert all(b.key and b.problem for b in bad)


item_fields = st.fixed_dictionaries({
    "frame": st.integers(0, 255), "command": st.sampled_from([16, 17, 18, 19, 21, 178, 30, 31,
                                                              112, 0, 65535]),
    "param1": st.floats(width=32), "param2": st.floats(width=32),
    "param3": st.floats(width=32), "param4": st.floats(width=32),
    "x": st.integers(-2**31, 2**31 - 1), "y": st.integers(-2**31, 2**31 - 1),
    "z": st.floats(width=32), "current": st.integers(0, 255),
    "autocontinue": st.integers(0, 255), "mission_type": st.sampled_from([0, 0, 0, 1, 2, 255]),
})


@settings(max_examples=150, deadline=None)
@given(st.lists(item_fields, min_size=0, max_size=12))
def test_any_uploaded_items_map_to_a_mission_or_are_refused_naming_the_item(fields):
    items = [MissionItem(seq=i, **f) for i, f in enumerate(fields)]
    try:
        data = items_to_mission(items, HOME, MISSION)
    except MissionItemError as exc:
        assert str(exc).startswith(("mission item ", "mission: "))
        return
    try:
        Mission.from_dict(data, "<uploaded>")
    except ConfigError:
        pass


@settings(max_examples=100, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 12), st.sampled_from(
    ["param1", "param2", "param3", "param4", "x", "y", "z"]), junk), min_size=1, max_size=3))
def test_the_default_missions_items_with_any_field_changed(changes):
    """A real upload with fields corrupted (a broken radio, a hostile station)."""
    items = mission_to_items(MISSION, HOME)
    for k, name, value in changes:
        it = items[k % len(items)]
        if not isinstance(value, (int, float)) or isinstance(value, bool):
            continue
        if name in ("x", "y"):
            if not (isinstance(value, int) and -2**31 <= value < 2**31):
                continue
        items[k % len(items)] = MissionItem(**{**it.__dict__, name: value})
    try:
        data = items_to_mission(items, HOME, MISSION)
    except MissionItemError:
        return
    try:
        Mission.from_dict(data, "<uploaded>")
    except ConfigError:
        pass


VALIDATORS = (parse_commander_config, parse_failsafe_config, parse_navgate_config,
              parse_envelope, parse_health_config)


@settings(max_examples=300, deadline=None)
@given(edits)
def test_vehicle_config_validators_refuse_with_the_file_and_key_or_accept(e):
    data = _mutated(VEHICLE, V_PATHS, e)
    for parse in VALIDATORS:
        try:
            parse(data, VEHICLE_PATH)
        except ConfigError as exc:
            assert str(VEHICLE_PATH) in str(exc), parse.__name__
