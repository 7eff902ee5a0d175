"""End to end: examples/mavsdk_session.py's MAVSDK session against the real SITL.

``python -m flightsw sitl`` (lockstep, its ground link on a free port) sends to
a free loopback UDP port where MAVSDK 4 (the native binding, in this process)
listens; the example's steps run against it: discover, telemetry (flight
mode, in air, position, attitude, home), parameters (count, get, set, read
back, restore), mission_raw upload and download, arm, start, progress, pause.
Expected values come from the config files and the mission YAML, not from the
vehicle: the link's system id and home (config/link.yaml), the parameter
table (config/params.yaml) and the parameter's default (config/vehicle.yaml),
the mission items computed here from the YAML about the configured home.
"""

from __future__ import annotations

import asyncio
import importlib.util
import math
import signal
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from src_common.mission_items import Home, mission_to_items

REPO = Path(__file__).resolve().parents[3]
EXAMPLE = REPO / "examples" / "mavsdk_session.py"
MISSION = REPO / "config" / "missions" / "default.yaml"
PARAM = "GC_CLIMB_RATE"
SIGTERM_EXIT = 143  # python -m flightsw sitl --help: "143 by SIGTERM (summary and log written)"

pytestmark = pytest.mark.slow


def _example():
    spec = importlib.util.spec_from_file_location("mavsdk_session", EXAMPLE)
    mod = importlib.util.module_from_spec(spec)
    sys.modules["mavsdk_session"] = mod  # dataclasses look their module up
    spec.loader.exec_module(mod)
    return mod


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _yaml(rel: str) -> dict:
    return yaml.safe_load((REPO / rel).read_text())


def _tail(path: Path, n: int = 40) -> str:
    try:
        return "\n".join(path.read_text(errors="replace").splitlines()[-n:])
    except OSError:
        return "(no output)"


def test_bad_mission_argument_is_one_line_and_exit_2(tmp_path):
    r = subprocess.run([sys.executable, str(EXAMPLE), "--mission", str(tmp_path / "none.yaml")],
                       capture_output=True, text=True, timeout=60, cwd=tmp_path)
    assert r.returncode == 2
    assert r.stderr.strip().count("\n") == 0 and "--mission" in r.stderr
    assert "Traceback" not in r.stderr


def test_mavsdk_session_against_sitl(tmp_path):
    ms = _example()
    link = _yaml("config/link.yaml")["link"]
    home_cfg = Home(float(link["home"]["lat_deg"]), float(link["home"]["lon_deg"]),
                    float(link["home"]["alt_m"]))
    table = _yaml("config/params.yaml")["params"]
    climb_default = float(_yaml("config/vehicle.yaml")["ground_commands"]["climb_rate_m_s"])
    mission = yaml.safe_load(MISSION.read_text())
    expected_items = ms.to_raw(mission_to_items(mission, home_cfg))
    new_value = climb_default + 1.5  # inside the table's 0.5 .. 20 m/s

    port = _free_udp_port()
    log = tmp_path / "sitl.log"
    with open(log, "w") as out:
        proc = subprocess.Popen(
            [sys.executable, "-m", "flightsw", "sitl", "--lockstep", "--no-plots",
             "--duration", "3000", "--out", str(tmp_path / "out"), "--progress", "0",
             "--link-port", "0", "--gcs", f"127.0.0.1:{port}"],
            cwd=REPO, stdout=out, stderr=subprocess.STDOUT)
    lines: list[str] = []
    try:
        # the first leg is a 15 s (simulated) hold: lockstep runs at about 1-2x real time here
        timeouts = ms.Timeouts(discover_s=45.0, progress_s=45.0)
        results = asyncio.run(ms.run_session(f"udpin://127.0.0.1:{port}", mission, PARAM,
                                             new_value, timeouts, say=lines.append))
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
        try:
            rc = proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
            rc = proc.wait(timeout=10)
    report = "\n".join(lines) + "\n--- sitl output ---\n" + _tail(log)
    by = {r.name: r for r in results}
    assert [r.name for r in results] == ["discover", "telemetry", "params", "upload",
                                         "download", "arm", "start", "progress", "pause"]
    assert all(r.ok for r in results), report

    d = by["discover"].value
    assert (d["system_id"], d["autopilot"], d["vehicle"]) == \
        (int(link["system_id"]), "PX4", "FIXED_WING"), report

    t = by["telemetry"].value
    assert t["in_air"] is True
    assert t["flight_mode"] in ("MISSION", "HOLD"), report
    h = t["home"]
    assert abs(h.lat_deg - home_cfg.lat_deg) < 1e-7 and abs(h.lon_deg - home_cfg.lon_deg) < 1e-7
    assert abs(h.alt_m - home_cfg.alt_m) < 1e-3
    # airborne near the mission's start: 5000 m, north from the home point
    assert abs(t["rel_alt_m"] - mission["start"]["altitude_m"]) < 50.0, report
    assert abs(t["abs_alt_m"] - (home_cfg.alt_m + t["rel_alt_m"])) < 0.01
    assert 0.0 <= t["lat_deg"] - home_cfg.lat_deg < 0.2 and abs(t["lon_deg"]) < 0.01
    assert all(math.isfinite(t[k]) for k in ("roll_deg", "pitch_deg", "yaw_deg"))
    assert abs(t["roll_deg"]) < 10.0 and abs(t["pitch_deg"]) < 15.0

    p = by["params"].value
    assert p["count"] == len(table), report
    assert sorted(p["names"]) == sorted(e["name"] for e in table)
    assert np.float32(p["before"]) == np.float32(climb_default)
    assert np.float32(p["read_back"]) == np.float32(new_value)
    assert np.float32(p["restored"]) == np.float32(climb_default)

    assert by["upload"].value["count"] == len(expected_items) == 11
    assert ms.item_differences(expected_items, by["download"].value["items"]) == []

    seen = by["progress"].value["seen"]
    assert seen[-1][0] > seen[0][0] >= 0 and seen[-1][1] == len(expected_items)
    assert by["pause"].value["in_air"] is True

    assert rc == SIGTERM_EXIT, report
    assert (tmp_path / "out" / "summary.json").is_file()
