"""Stuck surfaces in closed-loop flight (issue 11): the simulator sticks a surface, the
flight software finds it from the feedback and flies the leg on the others.

- The thesis' 300 s turn with the left elevon stuck at its trim from the start of
  the turn: the turn is completed and its max path error is below 10 m (the
  issue's target).
- Each surface stuck at the start of a shorter turn: no departure through the
  roll-in and 25 s of the turn.
- ``scenario --stuck``: bad values are one line naming the argument.
"""

from __future__ import annotations

import json
import math

import pytest
import yaml

from flightsw.cli import main as cli_main
from flightsw.scenario import fly, load_scenario
from src_common.config import resolve_config

pytestmark = pytest.mark.slow


def test_turn_with_an_elevon_stuck_is_completed_within_10_m():
    scn = load_scenario("turn")
    m = fly(scn, stuck=("elevon_left", None), record=False)["metrics"]
    st = m["stuck"]
    # stuck at the start of the turn (leg 1 of thesis_turn: after 15 s of hold)
    assert st["at_s"] == 15.0 and st["leg_kind"] == "turn"
    assert st["detected"] and 0.0 < st["detection_delay_s"] < 2.0
    assert abs(st["position_deg"]) < 1.0  # the elevon's trim (the flap trims pitch)
    assert st["leg_completed"] and not m["departed"]
    lm = st["leg_metrics"]
    assert lm["duration_s"] == pytest.approx(311.25, abs=0.02)  # the whole turn
    assert lm["max_path_error_m"] < 10.0  # the target
    assert lm["limit_violations"] == 0


@pytest.fixture(scope="module")
def short_turn(tmp_path_factory):
    d = tmp_path_factory.mktemp("stuck")
    mission = yaml.safe_load(resolve_config("thesis_turn", "missions").read_text())
    mission["name"] = "turn-90"
    mission["legs"] = [{"type": "hold", "duration_s": 5.0},
                       {"type": "turn", "period_s": 300.0, "direction": "right",
                        "heading_change_deg": 90.0},
                       {"type": "hold", "duration_s": 5.0}]
    (d / "turn90.yaml").write_text(yaml.safe_dump(mission))
    scn = yaml.safe_load(resolve_config("turn", "scenarios").read_text())
    scn.update({"name": "turn-90", "mission": str(d / "turn90.yaml"), "duration_s": 42.0})
    (d / "scn.yaml").write_text(yaml.safe_dump(scn))
    return load_scenario(str(d / "scn.yaml"))


@pytest.mark.parametrize("surface", ["rudder", "elevon_right", "flap"])
def test_each_surface_stuck_at_the_turn_start_no_departure(short_turn, surface):
    m = fly(short_turn, stuck=(surface, None), record=False)["metrics"]
    st = m["stuck"]
    assert st["at_s"] == 5.0 and st["leg_kind"] == "turn"
    assert not m["departed"] and st["leg_completed"]  # flown to the flight's end
    assert st["leg_metrics"]["max_path_error_m"] < 10.0
    assert st["leg_metrics"]["max_alt_error_m"] < 2.0


@pytest.mark.parametrize("argv, word", [
    (["--stuck", "aileron"], "unknown surface 'aileron'"),
    (["--stuck", "rudder@-3"], "bad time '-3'"),
    (["--stuck", "rudder", "--arch", "thesis-pinv"], "only lq-alloc"),
    (["--stuck", "rudder@400"], "after the flight's end (340 s)"),
])
def test_scenario_stuck_bad_values_one_line(capsys, argv, word):
    with pytest.raises(SystemExit) as e:
        cli_main(["scenario", "turn", *argv])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert word in err and "--stuck" in err and len(err.strip().splitlines()) == 1


def test_scenario_stuck_json_keys(capsys, short_turn):
    rc = cli_main(["scenario", short_turn.source, "--stuck", "elevon_left@5", "--duration",
                   "8", "--json"])
    assert rc == 0
    m = json.loads(capsys.readouterr().out)
    assert "max_path_error_m" in m and m["departed"] is False  # the old keys stay
    st = m["stuck"]
    assert st["surface"] == "elevon_left" and st["at_s"] == 5.0
    for k in ("max_path_error_m", "max_alt_error_m", "time_at_limit_s"):
        assert math.isfinite(st["leg_metrics"][k])


def test_freeing_the_last_stuck_elevon_hands_the_flap_back_without_a_step():
    """`ours` (the configured allocation keeps the flap at trim) flies the stuck-surface
    allocation while an elevon is stuck, the flap taking pitch. Freeing the elevon
    hands pitch back to it: the flap returns to trim no faster than its servo can
    move (flap-secondary's rate limit per tick), and the aircraft holds within the
    hold target (2 m). Stepping the flap back to trim in one tick (3.2 deg here)
    lost the aircraft (600 m down within 12 s)."""
    import numpy as np

    from flightsw.control.allocation import load_allocation_config
    from src_common.state import NAV_ACT, NAV_ALT
    from tests.inproc_vehicle import inproc_vehicle

    deg = math.pi / 180.0
    dt = load_scenario("hold").dt
    app, exe, hal, sim = inproc_vehicle("ours")
    assert app.engage().accepted
    exe.start()
    ctrl = app.chain.ctrl
    flap, alt = [], []

    def fly_s(s):
        for _ in range(round(s / dt)):
            exe.tick()
            flap.append(app.chain.output[3])
            alt.append(sim.nav[NAV_ALT])

    fly_s(1.0)
    app.chain.declare_stuck("elevon_left", float(sim.nav[NAV_ACT][1]) - 6 * deg)
    fly_s(3.0)
    f_trim = ctrl.u_trim[3]
    assert flap[-1] - f_trim > 2 * deg  # the flap is taking pitch
    k0 = len(flap)
    app.chain.clear_stuck("elevon_left")
    fly_s(8.0)
    exe.shutdown()
    fs = load_allocation_config(variant="flap-secondary")
    rate = fs.rate[fs.inputs.index("flap")]  # rad/s
    step = np.abs(np.diff(flap[k0 - 1:]))
    assert step.max() <= rate * dt * (1 + 1e-9)
    assert ctrl._binding_k == 0 and ctrl.allocator.config.inputs.count("flap") == 0
    assert abs(flap[-1] - ctrl.u_trim[3]) < 1e-9
    assert np.max(np.abs(np.asarray(alt[k0:]) - 5000.0)) < 2.0
