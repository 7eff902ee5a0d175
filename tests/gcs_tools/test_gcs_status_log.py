"""status --once (JSON keys and values from the fake's telemetry), the live view, the tlog
(read back by pymavlink's own tlog reader) and its plots."""

from __future__ import annotations

import json
import sys
import time

import pytest
from gcs_fake_vehicle import FakeVehicle
from pymavlink import mavutil

from gcs_tools.cli import EXIT_OK, EXIT_UNAVAILABLE, EXIT_USAGE, main

KEYS = {"system", "mode", "armed", "in_air", "attitude_deg", "position", "airspeed_m_s",
        "groundspeed_m_s", "climb_m_s", "heading_deg", "errors", "actuators", "health",
        "mission", "texts", "named_values", "age_s"}


def run(v, *argv):
    return main(["--connect", f"udpout:127.0.0.1:{v.port}", "--timeout", "3", *argv])


def test_status_once_json(capsys):
    with FakeVehicle() as v:
        assert run(v, "status", "--once") == EXIT_OK
    s = json.loads(capsys.readouterr().out)
    assert set(s) == KEYS
    assert s["system"]["autopilot"] == "MAV_AUTOPILOT_PX4"
    assert s["system"]["type"] == "MAV_TYPE_FIXED_WING"
    assert s["mode"]["name"] == "standby (AUTO.READY)"
    assert (s["mode"]["main"], s["mode"]["sub"]) == (4, 1)
    assert s["armed"] is False and s["in_air"] is True
    # the fake's numbers: roll 5, pitch 3, yaw 90 deg; 45 N 1 E, 5000 m; 140 m/s
    a = s["attitude_deg"]
    assert a["roll"] == pytest.approx(5.0, abs=1e-5) and a["yaw"] == pytest.approx(90, abs=1e-4)
    assert s["position"] == {"lat_deg": 45.0, "lon_deg": 1.0, "alt_m": 5000.0,
                             "relative_alt_m": 5000.0}
    assert s["airspeed_m_s"] == 140.0 and s["climb_m_s"] == -0.5
    assert s["errors"] == {"altitude_m": 1.25, "airspeed_m_s": -0.5, "cross_track_m": 0.75}
    assert s["actuators"]["rudder"] == 1500 and s["actuators"]["throttle"] == 1700
    assert s["actuators"]["servo_us"][:5] == [1500, 1450, 1550, 1600, 1700]
    assert s["health"]["unhealthy"] == ["GPS"] and s["health"]["word"] == 4
    assert s["health"]["load_percent"] == 25.0


def test_status_once_asks_for_what_is_not_streamed(capsys):
    with FakeVehicle(streams=False) as v:
        assert run(v, "status", "--once") == EXIT_OK
        asked = {int(m.param1) for m in v.of_type("COMMAND_LONG") if m.command == 512}
    s = json.loads(capsys.readouterr().out)
    assert s["mode"] is not None and s["attitude_deg"] is None
    assert {30, 33, 74} <= asked  # ATTITUDE, GLOBAL_POSITION_INT, VFR_HUD by REQUEST_MESSAGE


def test_status_live_view_ends_after_duration(capsys):
    with FakeVehicle() as v:
        t0 = time.monotonic()
        assert run(v, "status", "--duration", "1.2") == EXIT_OK
        took = time.monotonic() - t0
    out = capsys.readouterr().out
    assert 1.1 < took < 2.5
    assert "mode standby (AUTO.READY)" in out
    assert "attitude  roll    5.00  pitch    3.00  yaw   90.00 deg" in out
    assert "actuators rudder 1500  elevon_left 1450" in out
    assert "errors    altitude 1.25 m" in out


def test_log_reads_back_with_pymavlink_and_plots(tmp_path, capsys):
    tlog = tmp_path / "flight.tlog"
    with FakeVehicle() as v:
        t_start = time.time()
        assert run(v, "log", str(tlog), "--duration", "1.5") == EXIT_OK
        t_end = time.time()
    assert "messages" in capsys.readouterr().err
    conn = mavutil.mavlink_connection(str(tlog))
    kinds: dict[str, int] = {}
    stamps = []
    systems = set()
    while (m := conn.recv_match()) is not None:
        kinds[m.get_type()] = kinds.get(m.get_type(), 0) + 1
        stamps.append(m._timestamp)
        systems.add(m.get_srcSystem())
    conn.close()
    assert "BAD_DATA" not in kinds
    assert kinds["HEARTBEAT"] >= 10 and kinds["ATTITUDE"] >= 10  # 10 Hz for 1.5 s
    assert systems == {1, 255}  # the vehicle and our own GCS heartbeat
    assert stamps == sorted(stamps)
    assert t_start - 5 <= stamps[0] and stamps[-1] <= t_end + 0.1

    out_dir = tmp_path / "plots"
    assert main(["plot", str(tlog), "--out", str(out_dir)]) == EXIT_OK
    files = capsys.readouterr().out.split()
    names = sorted(p.rsplit("/", 1)[-1] for p in files)
    assert names == ["actuators.png", "altitude.png", "attitude.png", "path.png"]
    for f in files:
        assert open(f, "rb").read(8) == b"\x89PNG\r\n\x1a\n"


def test_plot_errors(tmp_path, capsys, monkeypatch):
    junk = tmp_path / "junk.tlog"
    junk.write_bytes(b"not a tlog at all" * 10)
    assert main(["plot", str(junk)]) == EXIT_USAGE
    assert f"{junk}: no MAVLink messages" in capsys.readouterr().err
    assert main(["plot", str(tmp_path / "missing.tlog")]) == EXIT_USAGE
    assert "missing.tlog: no such file" in capsys.readouterr().err
    # without matplotlib: how to install it, exit 3, no traceback
    tlog = tmp_path / "one.tlog"
    with FakeVehicle() as v:
        assert run(v, "log", str(tlog), "--duration", "0.3") == EXIT_OK
    capsys.readouterr()
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    assert main(["plot", str(tlog), "--out", str(tmp_path)]) == EXIT_UNAVAILABLE
    err = capsys.readouterr().err
    assert "plot needs matplotlib: pip install .[plot]" in err and "Traceback" not in err
