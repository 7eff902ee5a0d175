"""The parameter microservice against pymavlink messages, a fake vehicle and the real table."""

from __future__ import annotations

import re
import struct

import pytest
from pymavlink.dialects.v20 import common as M

from flightsw.link.params import ParamService, decode, doc_table, encode, load_param_table
from flightsw.link.port import FakeVehicle
from src_common.config import ConfigError, config_dir

GCS = ("127.0.0.1", 14550)
ROWS = load_param_table()


class Vehicle(FakeVehicle):
    def __init__(self):
        super().__init__(sysid=1)
        self._params = {r["name"]: r["default"] for r in ROWS if r["apply"] == "vehicle"}

    def _apply(self, t, a):
        if t.kind == "set_param":
            self._params[a["name"]] = a["value"]
        super()._apply(t, a)


@pytest.fixture
def link():
    gcs = M.MAVLink(None, srcSystem=255, srcComponent=190)
    veh = M.MAVLink(None, srcSystem=1, srcComponent=1)
    out = []
    applied = []

    def on_link(name, value):
        applied.append((name, value))
        return ""

    v = Vehicle()
    svc = ParamService(v, lambda m, to=None: out.append((veh.parse_char(m.pack(veh)), to)),
                       on_link_param=on_link, timeout_s=1.0)

    def rx(msg, t=0.0):
        return svc.handle(gcs.parse_char(msg.pack(gcs)), t, GCS)
    return v, svc, rx, out, applied


def values(out):
    got = [(m, to) for m, to in out if m.get_type() == "PARAM_VALUE"]
    return got


def test_full_list_has_every_row_with_count_and_index(link):
    v, svc, rx, out, _ = link
    assert rx(M.MAVLink_param_request_list_message(1, 1))
    pv = [m for m, _ in values(out)]
    assert [m.param_index for m in pv] == list(range(len(ROWS)))
    assert all(m.param_count == len(ROWS) for m in pv)
    assert [m.param_id for m in pv] == [r["name"] for r in ROWS]
    by = {m.param_id: m.param_value for m in pv}
    assert by["NAV_TIMEOUT_S"] == pytest.approx(0.25)  # config/vehicle.yaml navgate.timeout_s
    assert by["GC_CLIMB_RATE"] == pytest.approx(2.7)


def test_read_by_name_and_by_index(link):
    _, _, rx, out, _ = link
    rx(M.MAVLink_param_request_read_message(1, 1, b"SR_ATTITUDE", -1))
    rx(M.MAVLink_param_request_read_message(1, 1, b"", 0))
    (a, _), (b, _) = values(out)
    assert (a.param_id, a.param_index) == ("SR_ATTITUDE", [r["name"] for r in ROWS].index(
        "SR_ATTITUDE"))
    assert (b.param_id, b.param_index) == (ROWS[0]["name"], 0)


def test_vehicle_set_is_answered_after_the_tick_with_the_read_back(link):
    v, svc, rx, out, _ = link
    rx(M.MAVLink_param_set_message(1, 1, b"NAV_TIMEOUT_S", 0.4, M.MAV_PARAM_TYPE_REAL32))
    assert values(out) == []  # applied between ticks
    assert v.requests[-1] == ("set_param", {"name": "NAV_TIMEOUT_S", "value": 0.4})
    v.tick()
    svc.poll(0.01)
    ((m, to),) = values(out)
    assert m.param_id == "NAV_TIMEOUT_S" and m.param_value == pytest.approx(0.4) and to is None
    out.clear()
    rx(M.MAVLink_param_request_read_message(1, 1, b"NAV_TIMEOUT_S", -1))
    assert values(out)[0][0].param_value == pytest.approx(0.4)


def test_link_set_goes_to_the_link_handler(link):
    _, svc, rx, out, applied = link
    rx(M.MAVLink_param_set_message(1, 1, b"SR_ATTITUDE", 2.7, M.MAV_PARAM_TYPE_REAL32))
    assert applied == [("SR_ATTITUDE", 2.7)]  # the decimal the station meant, not 2.70000005
    ((m, to),) = values(out)
    assert m.param_value == pytest.approx(2.7) and to is None and svc.value("SR_ATTITUDE") == 2.7


@pytest.mark.parametrize("value", [0.001, 3.0, float("nan"), float("inf")])
def test_out_of_range_is_refused_with_the_value_in_force_and_a_reason(link, value):
    v, svc, rx, out, _ = link
    rx(M.MAVLink_param_set_message(1, 1, b"NAV_TIMEOUT_S", value, M.MAV_PARAM_TYPE_REAL32))
    assert not [k for k, _ in v.requests if k == "set_param"]
    ((m, to),) = values(out)
    assert m.param_value == pytest.approx(0.25) and to == GCS
    texts = [m.text for m, _ in out if m.get_type() == "STATUSTEXT"]
    assert texts and "outside 0.05..2 s" in texts[0]


def test_vehicle_refusal_and_timeout_send_the_value_in_force(link):
    v, svc, rx, out, _ = link
    v.hold = True
    rx(M.MAVLink_param_set_message(1, 1, b"NAV_STALE_S", 0.1, M.MAV_PARAM_TYPE_REAL32))
    svc.poll(1.5)
    ((m, _),) = values(out)
    assert m.param_value == pytest.approx(0.025)
    assert any("did not answer" in m.text for m, _ in out if m.get_type() == "STATUSTEXT")


def test_unknown_names_and_indices_get_no_param_value(link):
    _, svc, rx, out, _ = link
    rx(M.MAVLink_param_set_message(1, 1, b"NO_SUCH", 1.0, M.MAV_PARAM_TYPE_REAL32))
    rx(M.MAVLink_param_request_read_message(1, 1, b"", len(ROWS)))
    assert values(out) == [] and svc.counters["unknown"] == 2
    out.clear()
    assert rx(M.MAVLink_param_request_list_message(5, 1))  # another system: ignored
    assert out == []


def test_int32_travels_bytewise():
    wire = encode(7, M.MAV_PARAM_TYPE_INT32)
    assert struct.pack("<f", wire) == struct.pack("<i", 7)
    assert decode(wire, M.MAV_PARAM_TYPE_INT32) == 7.0
    assert encode(2.5, M.MAV_PARAM_TYPE_REAL32) == 2.5


def test_names_fit_mavlink_and_defaults_mirror_their_config_keys():
    assert all(len(r["name"]) <= 16 for r in ROWS)
    import yaml
    link = yaml.safe_load((config_dir() / "link.yaml").read_text())["link"]["streams"]
    for r in ROWS:
        if r["key"].startswith("link.yaml:link.streams."):
            assert r["default"] == link[r["key"].rsplit(".", 1)[1]]


def test_bad_table_names_the_key(tmp_path):
    p = tmp_path / "params.yaml"
    p.write_text("params:\n  - {name: a_very_long_parameter, type: REAL32, min: 0, max: 1, "
                 "units: s, apply: link, key: 'vehicle.yaml:navgate.stale_s', description: x}\n")
    with pytest.raises(ConfigError, match=r"params\[0\]\.name"):
        load_param_table(p)
    p.write_text("params:\n  - {name: A, type: REAL32, min: 0, max: 0.01, units: s, "
                 "apply: link, key: 'vehicle.yaml:navgate.timeout_s', description: x}\n")
    with pytest.raises(ConfigError, match="outside"):
        load_param_table(p)


def test_docs_table_is_the_yaml():
    text = (config_dir().parent / "docs" / "link.md").read_text()
    section = re.search(r"<!-- params table -->\n(.*?)<!-- end params table -->", text, re.S)
    assert section is not None and section.group(1) == doc_table(ROWS)
