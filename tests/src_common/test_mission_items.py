"""Mission legs <-> MISSION_ITEM_INT: the mapping against independent numbers, round trip,
validation."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
import yaml
from pymavlink.dialects.v20 import common as mavlink

from src_common.mission_items import (
    MAV_CMD_DO_CHANGE_SPEED,
    MAV_CMD_NAV_CONTINUE_AND_CHANGE_ALT,
    MAV_CMD_NAV_LOITER_TURNS,
    MAV_CMD_NAV_WAYPOINT,
    Home,
    MissionItem,
    MissionItemError,
    items_to_mission,
    latlon_to_ned,
    leg_item_seqs,
    mission_to_items,
    ned_to_latlon,
)
from tests.geodesy import meridian_arc, vincenty_inverse

MISSIONS = sorted((Path(__file__).resolve().parents[2] / "config" / "missions").glob("*.yaml"))
HOME = Home(45.0, 0.0, 0.0)


def load(name: str) -> dict:
    return yaml.safe_load((MISSIONS[0].parent / f"{name}.yaml").read_text())


def over_the_wire(items: list[MissionItem]) -> list[MissionItem]:
    """Pack every item into a MAVLink 2 MISSION_ITEM_INT and decode it (float32 params)."""
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    out = []
    for it in items:
        msg = mavlink.MAVLink_mission_item_int_message(
            1, 1, it.seq, it.frame, it.command, it.current, it.autocontinue, it.param1,
            it.param2, it.param3, it.param4, it.x, it.y, it.z, it.mission_type)
        back = mav.parse_char(msg.pack(mav))
        out.append(MissionItem(back.seq, back.frame, back.command, back.current,
                               back.autocontinue, back.param1, back.param2, back.param3,
                               back.param4, back.x, back.y, back.z, back.mission_type))
    return out


def test_offsets_are_the_geodesic_distance_and_azimuth_from_home():
    # north: the meridian arc at the point's altitude; 1e-7 deg is 1.1 cm
    lat, lon = ned_to_latlon(HOME, 10_000.0, 0.0)
    assert lon == 0 and meridian_arc(45.0, lat * 1e-7) == pytest.approx(10_000.0, abs=0.012)
    lat, _ = ned_to_latlon(HOME, 10_000.0, 0.0, 5000.0)
    assert meridian_arc(45.0, lat * 1e-7, h=5000.0) == pytest.approx(10_000.0, abs=0.012)
    # east: a geodesic of 10 km leaving home due east (not along the parallel)
    lat, lon = ned_to_latlon(HOME, 0.0, 10_000.0)
    d, az = vincenty_inverse(45.0, 0.0, lat * 1e-7, lon * 1e-7)
    assert d == pytest.approx(10_000.0, abs=0.012) and az == pytest.approx(math.pi / 2, abs=2e-6)
    # and back
    n, e = latlon_to_ned(HOME, lat, lon)
    assert n == pytest.approx(0.0, abs=0.012) and e == pytest.approx(10_000.0, abs=0.012)
    lat, lon = ned_to_latlon(HOME, 10_000.0, 0.0, 5000.0)
    n, e = latlon_to_ned(HOME, lat, lon, 5000.0)
    assert n == pytest.approx(10_000.0, abs=0.012) and e == 0.0


@pytest.mark.parametrize("path", MISSIONS, ids=lambda p: p.stem)
def test_every_config_mission_round_trips_exactly_over_the_wire(path):
    m = yaml.safe_load(path.read_text())
    items = over_the_wire(mission_to_items(m, Home(47.3977, 8.5456, 488.0)))
    back = items_to_mission(items, Home(47.3977, 8.5456, 488.0), base=m)
    assert back["start"] == m["start"]
    assert back["legs"] == m["legs"]
    assert {k: v for k, v in back.items() if k not in ("start", "legs")} == \
        {k: v for k, v in m.items() if k not in ("start", "legs")}


def test_default_mission_items_against_hand_numbers():
    m = load("default")
    items = mission_to_items(m, HOME)
    cmds = [it.command for it in items]
    W, S, C, T = (MAV_CMD_NAV_WAYPOINT, MAV_CMD_DO_CHANGE_SPEED,
                  MAV_CMD_NAV_CONTINUE_AND_CHANGE_ALT, MAV_CMD_NAV_LOITER_TURNS)
    assert cmds == [W, S, W, S, C, W, T, W, S, C, W]
    assert [it.seq for it in items] == list(range(11))
    assert leg_item_seqs(items) == [2, 4, 5, 6, 7, 9, 10]
    assert items[0].current == 1 and all(it.current == 0 for it in items[1:])
    V = 140.2
    # start: waypoint at home, 5000 m, heading 0; airspeed by DO_CHANGE_SPEED type 0
    assert (items[0].x, items[0].y, items[0].z, items[0].param4) == (450_000_000, 0, 5000.0, 0.0)
    assert (items[1].param1, items[1].param2) == (0.0, V)
    # hold 15 s north: 2103 m at the meridian radius + 5000 m
    assert meridian_arc(45.0, items[2].x * 1e-7, h=5000.0) == pytest.approx(V * 15, abs=0.012)
    # descent: rate 10 m/s as descent speed (type 3), by 500 m to 4500 m (descending: 1 = 2)
    assert (items[3].param1, items[3].param2) == (3.0, 10.0)
    assert (items[4].param1, items[4].z, items[4].x, items[4].y) == (2.0, 4500.0, 0, 0)
    # the hold after it ends 20 s further on, the descent's horizontal run between:
    # 50 s at sqrt(V^2 - 10^2)
    north = V * 15 + math.sqrt(V**2 - 100) * 50 + V * 20
    assert meridian_arc(45.0, items[5].x * 1e-7, h=4500.0) == pytest.approx(north, abs=0.012)
    # the 300 s right turn: R = V T / 2 pi = 6694 m, clockwise positive, one turn; centre east
    assert items[6].param3 == pytest.approx(6694.06, abs=0.01)
    assert items[6].param1 == 1.0 and items[6].z == 4500.0
    _, east = latlon_to_ned(HOME, items[6].x, items[6].y, 4500.0)
    assert east == pytest.approx(6694.06, abs=0.01)


def test_left_turn_has_a_negative_radius_and_a_centre_to_the_left():
    m = {"start": {"altitude_m": 1000.0, "airspeed_m_s": 100.0, "heading_deg": 90.0},
         "legs": [{"type": "turn", "period_s": 120.0, "direction": "left",
                   "heading_change_deg": 90.0}]}
    items = mission_to_items(m, HOME)
    R = 100.0 * 120.0 / (2 * math.pi)
    assert items[2].param3 == pytest.approx(-R) and items[2].param1 == 0.25
    north, east = latlon_to_ned(HOME, items[2].x, items[2].y, 1000.0)
    assert north == pytest.approx(R, abs=0.01) and east == pytest.approx(0.0, abs=0.01)
    back = items_to_mission(over_the_wire(items), HOME)
    assert back["legs"] == [{"type": "turn", "period_s": 120.0, "direction": "left",
                             "heading_change_deg": 90.0}]


def test_base_gives_the_form_of_each_leg():
    m = load("thesis_descent_10")  # descent to_altitude_m
    back = items_to_mission(over_the_wire(mission_to_items(m, HOME)), HOME, base=m)
    assert back["legs"][1] == {"type": "descent", "rate_m_s": 10.0, "to_altitude_m": 1000.0}
    no_base = items_to_mission(mission_to_items(m, HOME), HOME)
    assert no_base["legs"][1] == {"type": "descent", "rate_m_s": 10.0, "by_m": 4000.0}
    assert set(no_base) == {"start", "legs"}
    turn = {"start": {"altitude_m": 1000.0, "airspeed_m_s": 100.0},
            "legs": [{"type": "turn", "rate_deg_s": 1.5}]}
    back = items_to_mission(over_the_wire(mission_to_items(turn, HOME)), HOME, base=turn)
    assert back["legs"] == turn["legs"] and back["start"] == turn["start"]


def _qgc_like() -> list[MissionItem]:
    """A plan as a ground station would make it: NaN yaw, one descent rate for two descents,
    items in MAV_FRAME_GLOBAL (AMSL) with Home at 300 m AMSL."""
    home = Home(45.0, 0.0, 300.0)
    nan = math.nan

    def wp(seq, cmd, north=None, z=0.0, p1=0.0, p2=0.0, p3=0.0, p4=nan, frame=0):
        x = y = 0
        if north is not None:
            x, y = ned_to_latlon(home, north[0], north[1], z - 300.0)
        return MissionItem(seq, frame, cmd, 0, 1, p1, p2, p3, p4, x, y, z)

    V = 100.0
    d = math.sqrt(V * V - 25.0) * 100.0 / 5.0  # 100 m at 5 m/s
    return home, [
        wp(0, MAV_CMD_NAV_WAYPOINT, (0.0, 0.0), 2300.0),
        wp(1, MAV_CMD_DO_CHANGE_SPEED, p1=0, p2=V, p3=-1, frame=2),
        wp(2, MAV_CMD_DO_CHANGE_SPEED, p1=3, p2=5.0, p3=-1, frame=2),
        wp(3, MAV_CMD_NAV_WAYPOINT, (0.0, 1000.0), 2300.0),      # heading east from it
        wp(4, MAV_CMD_NAV_CONTINUE_AND_CHANGE_ALT, z=2200.0, p1=0),
        wp(5, MAV_CMD_NAV_CONTINUE_AND_CHANGE_ALT, z=2100.0, p1=2),
        wp(6, MAV_CMD_NAV_WAYPOINT, (0.0, 1000.0 + 2 * d + 500.0), 2100.0),
    ]


def test_a_ground_station_style_plan_is_understood():
    home, items = _qgc_like()
    m = items_to_mission(items, home)
    assert m["start"] == {"north_m": 0.0, "east_m": 0.0, "altitude_m": 2000.0,
                          "airspeed_m_s": 100.0, "heading_deg": 90.0}
    assert m["legs"] == [{"type": "hold", "duration_s": 10.0},
                         {"type": "descent", "rate_m_s": 5.0, "by_m": 100.0},
                         {"type": "descent", "rate_m_s": 5.0, "by_m": 100.0},
                         {"type": "hold", "duration_s": 5.0}]
    assert leg_item_seqs(items) == [3, 4, 5, 6]


def _broken(at: int, **change) -> list[MissionItem]:
    items = mission_to_items(load("default"), HOME)
    items[at] = dataclasses.replace(items[at], **change)
    return items


@pytest.mark.parametrize("seq, change, field, words", [
    (3, {"command": 31}, "command", "not supported"),
    (2, {"frame": 1}, "frame", "not supported"),
    (6, {"param3": math.nan}, "param3", "finite"),
    (6, {"param3": 0.0}, "param3", "radius 0"),
    (6, {"param1": -1.0}, "param1", "turns"),
    (2, {"y": 2000}, "x/y", "off the track"),
    (6, {"y": 870000}, "x/y", "turn centre"),
    (2, {"z": 4990.0}, "z", "level"),
    (4, {"param1": 1.0}, "param1", "contradicts"),
    (4, {"z": 5000.0}, "z", "no altitude change"),
    (3, {"param1": 1.0}, "param1", "speed type"),
    (8, {"param1": 0.0}, "param2", "airspeed change"),
    (5, {"seq": 7}, "seq", "expected 5"),
    (0, {"mission_type": 1}, "mission_type", "not a mission item"),
    (9, {"autocontinue": 0}, "autocontinue", "continue"),
    (0, {"command": MAV_CMD_NAV_LOITER_TURNS}, "command", "start"),
    (2, {"x": 950_000_000}, "x", "outside"),
    # > 0 as doubles, 0 once rounded to the wire's float32 (hypothesis found the first)
    (3, {"param2": 2.5e-50}, "param2", "float32"),
    (8, {"param2": 1e-46}, "param2", "float32"),
    (6, {"param3": 1e-46}, "param3", "float32"),
    (6, {"param1": 1e-46}, "param1", "float32"),
    # float32's largest value plus half an ulp is infinite on the wire (hypothesis)
    (0, {"param4": float(np.finfo(np.float32).max) * (1 + 2.0**-24)}, "param4", "float32"),
    (0, {"param4": math.inf}, "param4", "finite"),
])
def test_invalid_items_name_the_seq_and_the_field(seq, change, field, words):
    with pytest.raises(MissionItemError) as exc:
        items_to_mission(_broken(seq, **change), HOME, base=load("default"))
    assert exc.value.seq == seq and exc.value.field == field
    assert words in str(exc.value) and str(exc.value).startswith(f"mission item {seq}: {field}:")


def test_descent_without_a_rate_and_a_mission_without_airspeed_are_refused():
    items = mission_to_items(load("thesis_descent_2p7"), HOME)
    no_rate = [it for it in items if it.seq != 3]
    no_rate = [dataclasses.replace(it, seq=i) for i, it in enumerate(no_rate)]
    with pytest.raises(MissionItemError, match="no descent rate") as exc:
        items_to_mission(no_rate, HOME)
    assert exc.value.seq == 3
    no_speed = [dataclasses.replace(it, seq=i) for i, it in enumerate(items[:1] + items[2:])]
    with pytest.raises(MissionItemError, match="no airspeed"):
        items_to_mission(no_speed, HOME)
    # the base's airspeed stands in when no DO_CHANGE_SPEED gives one
    assert items_to_mission(no_speed, HOME, base=load("thesis_descent_2p7"))["start"][
        "airspeed_m_s"] == 140.2
    with pytest.raises(MissionItemError, match="count"):
        items_to_mission([], HOME)
    with pytest.raises(MissionItemError, match="no leg"):
        items_to_mission(items[:2], HOME)


def test_bad_mission_dicts_name_the_key():
    with pytest.raises(MissionItemError, match=r"legs\[0\]\.type"):
        mission_to_items({"start": {"altitude_m": 1.0, "airspeed_m_s": 1.0},
                          "legs": [{"type": "loop"}]}, HOME)
    with pytest.raises(MissionItemError, match=r"start\.airspeed_m_s"):
        mission_to_items({"start": {"altitude_m": 1.0, "airspeed_m_s": "fast"}, "legs": []}, HOME)
