"""The vehicle over two-process SITL, as a user runs it (``python -m flightsw sitl``).

- The end of the mission enters hold and the aircraft is still flying, armed
  and on its altitude, 60 s later (nothing disarms in the air).
- SIGKILL during a real-time flight: the flight log reads back with at most
  one second missing (the log's flush interval plus its drain period are
  under 1 s, ``config/flightlog.yaml``).
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from flightsw.commander import Mode
from flightsw.flightlog import read_log
from src_common.config import resolve_config
from src_common.state import NAV_ALT, NAV_X, XN

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[2]


def _short_mission(tmp_path: Path, seconds: float) -> Path:
    data = yaml.safe_load(resolve_config("thesis_hold", "missions").read_text())
    data["legs"] = [{"type": "hold", "duration_s": seconds}]
    data["name"] = f"hold-{seconds:g}s"
    p = tmp_path / "short.yaml"
    p.write_text(yaml.safe_dump(data))
    return p


def test_mission_end_enters_hold_still_flying_60_s_later(tmp_path):
    from flightsw.sitl import main

    out = tmp_path / "sitl"
    mission = _short_mission(tmp_path, 10.0)
    rc = main(["--mission", str(mission), "--duration", "75", "--out", str(out),
               "--no-plots", "--link-port", "0"])
    assert rc == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["final_mode"] == "hold" and summary["failsafe_during_flight"] is False
    r = read_log(out).records
    assert r.size == 7500
    mode = r["mode"]
    change = np.nonzero(np.diff(mode))[0]
    assert change.size == 1 and mode[0] == Mode.MISSION and mode[-1] == Mode.HOLD
    t_hold = r["t"][change[0] + 1]
    assert r["t"][-1] - t_hold >= 60.0
    # armed, flying level at the mission's altitude, surfaces well inside their limits
    late = r["t"] >= t_hold + 55.0
    assert np.all(r["armed"][late] == 1)
    alt = r["nav"][late, NAV_ALT]
    assert np.max(np.abs(alt - 5000.0)) < 0.5
    assert np.max(np.abs(r["u_out"][late, :3])) < np.radians(10.0)
    xn = NAV_X.start + XN
    assert r["nav"][-1, xn] - r["nav"][change[0], xn] > 60 * 130.0  # 60 s at ~140 m/s


def test_sigkill_during_a_realtime_flight_loses_at_most_one_second(tmp_path):
    out = tmp_path / "rt"
    cmd = [sys.executable, "-m", "flightsw", "sitl", "--realtime", "--duration", "60",
           "--out", str(out), "--no-plots", "--progress", "0", "--link-port", "0"]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            text=True)
    sim_pid = None
    t_flying = None
    try:
        deadline = time.monotonic() + 240.0
        for line in proc.stderr:
            m = re.search(r"simulator pid (\d+)", line)
            if m:
                sim_pid = int(m.group(1))
            if "flying '" in line:
                t_flying = time.monotonic()
                break
            assert time.monotonic() < deadline, "the flight did not start"
        assert t_flying is not None and sim_pid is not None
        time.sleep(4.0)
        t_kill = time.monotonic()
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
        if sim_pid is not None:
            try:
                os.kill(sim_pid, signal.SIGKILL)  # the server would idle out after 30 s
            except ProcessLookupError:
                pass
    log = read_log(out)
    r = log.records
    flown = t_kill - t_flying  # wall time the flight ran (an upper bound on HAL time)
    assert r.size > 0
    logged = r["t"][-1] - r["t"][0]
    # at most one second missing (and not more logged than flown)
    assert flown - 1.0 <= logged <= flown + 0.05
    assert np.array_equal(r["tick"], np.arange(r["tick"][0], r["tick"][0] + r.size))


def test_the_readme_main_job_figures(tmp_path):
    """``python -m flightsw sitl``: the default mission, lockstep, calm air.

    The README quotes max altitude error 0.162 m, max path error 0.631 m, 0
    slips and 0 limit violations; the mission's end enters hold.
    """
    from flightsw.sitl import main

    out = tmp_path / "main"
    assert main(["--out", str(out), "--no-plots"]) == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["max_alt_error_m"] < 0.165
    assert s["max_path_error_m"] < 0.64
    assert s["limit_violations"] == 0 and s["executive"]["slips"] == 0
    assert s["final_mode"] == "hold" and s["failsafe_during_flight"] is False
    assert s["vehicle"]["commander"]["transitions"][-1].endswith("mission -> hold "
                                                                 "(mission finished)")
    assert read_log(out).records.size == s["executive"]["ticks"]
