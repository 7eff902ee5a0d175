"""Failure injection over two-process SITL (issue 11): ``flightsw sitl --stuck`` sticks the
left elevon in the simulator process at the start of a turn; the flight software, not told,
finds it from the surface feedback, the turn leg is completed and its max path error reported.

The flight flies the weight set ``ours-gust`` (the SITL default, the flap as secondary
pitch effector, as the scenarios): with ``ours`` (flap at zero, ``sitl-ours``) the flap
sits on its stop and an elevon stuck at its 9 deg trim leaves no nose-up authority
(docs/allocation_guidance.md, "Stuck surfaces").
"""

from __future__ import annotations

import json

import numpy as np
import pytest
import yaml

from flightsw.flightlog import read_log
from src_common.config import resolve_config

pytestmark = pytest.mark.slow


def test_sitl_elevon_stuck_in_the_turn_leg_completed(tmp_path):
    from flightsw.sitl import main

    mission = yaml.safe_load(resolve_config("thesis_turn", "missions").read_text())
    mission["name"] = "turn-60"
    mission["legs"] = [{"type": "hold", "duration_s": 5.0},
                       {"type": "turn", "period_s": 300.0, "direction": "right",
                        "heading_change_deg": 60.0},
                       {"type": "hold", "duration_s": 3.0}]
    (tmp_path / "m.yaml").write_text(yaml.safe_dump(mission))
    assert yaml.safe_load(resolve_config("sitl", "flight").read_text())["weights"] == \
        "ours-gust"
    out = tmp_path / "sitl"
    rc = main(["--mission", str(tmp_path / "m.yaml"),
               "--stuck", "elevon_left@8", "--out", str(out), "--no-plots", "--no-link",
               "--progress", "0"])
    assert rc == 0
    s = json.loads((out / "summary.json").read_text())
    st = s["stuck"]
    assert st["surface"] == "elevon_left" and st["leg_kind"] == "turn"
    assert st["detected"] and 8.0 < st["detected_at_s"] < 10.0
    assert st["leg_completed"] and s["final_mode"] == "hold"
    assert st["lost_control"] is False and st["terminated"] is False
    assert st["leg_metrics"]["max_path_error_m"] < 10.0
    # the simulator's surface (the nav's feedback) never moved after 8 s, and the
    # flight software holds it where the simulator has it
    r = read_log(out).records
    late = r["t"] >= 8.05
    el = r["nav"][late, 21]  # NAV_ACT + elevon_left
    assert np.ptp(el) == 0.0
    assert st["position_deg"] == pytest.approx(np.degrees(el[0]), abs=1e-12)
