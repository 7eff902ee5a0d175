"""Issue-4 targets, our architecture with realistic actuators (thesis' figure in brackets).

Turbulent targets on the first seeds (the README's table has 25 per scenario,
from ``python benchmarks/scenarios.py --seeds``); the scenarios start the
Dryden filters at rest, as the thesis' Simulink blocks did.
"""

import numpy as np
import pytest

from flightsw.scenario import fly, load_scenario

pytestmark = pytest.mark.slow


def _fly(name, **kw):
    return fly(load_scenario(name), arch="lq-alloc", actuators="realistic", **kw)["metrics"]


def test_altitude_hold_calm_steady_state_below_0p1m():
    # [5-10 m without integral action (6.1.1, 6.2.1); 0 with it (7.2.1)]
    m = _fly("hold", duration_s=60.0)
    assert abs(m["steady_alt_error_m"]) < 0.1
    assert m["limit_violations"] == 0


def test_descent_10_mps_5000_to_1000m_max_error_below_2m():
    # [10 m, Figure 6.5]
    m = _fly("descent-10")
    assert m["final_alt_m"] == pytest.approx(1000.0, abs=2.0)
    assert m["max_alt_error_m"] < 2.0
    assert m["limit_violations"] == 0
    # Figure 6.6: about 2000 N to hold 140 m/s level at 1000 m
    assert m["max_thrust_N"] == pytest.approx(2000.0, rel=0.15)


def test_turn_300s_path_error_below_3m_and_attitude_settled_in_20s():
    # [12 m absolute course error (Figure 6.15); about 90 s to settle (6.2.3)]
    m = _fly("turn")
    assert m["max_path_error_m"] < 3.0
    assert m["settling_time_s"] < 20.0
    assert m["limit_violations"] == 0


@pytest.mark.parametrize("seed", range(5))
def test_altitude_hold_moderate_turbulence_max_error_below_2m(seed):
    # [about 1 m with force input (6.1.1); up to 25 m once allocated (Fig 6.8)]
    m = _fly("hold", turbulence="moderate", seed=seed)
    assert m["duration_s"] == pytest.approx(60.0)  # flown to the end: no departure
    assert m["max_alt_error_m"] < 2.0
    assert m["limit_violations"] == 0


@pytest.mark.parametrize("seed", range(3))
def test_descent_2p7_mps_moderate_turbulence_mean_below_0p5m_max_below_3m(seed):
    # [1.67 m mean, +4/-6 m with integral action and instant actuators (Fig 7.4)]
    m = _fly("descent-2.7", turbulence="moderate", seed=seed)
    assert m["duration_s"] == pytest.approx(170.0)
    assert m["mean_abs_alt_error_m"] < 0.5
    assert m["max_alt_error_m"] < 3.0
    assert m["limit_violations"] == 0


def test_online_redesign_with_the_flap_in_turbulence_keeps_the_target():
    # the re-design replaces the gain only; the flap's column still comes from
    # the schedule, and the flap is used (the elevons' box binds) meanwhile
    m = _fly("descent-2.7", turbulence="moderate", seed=0, resolve=True)
    assert m["online_redesigns"] >= 1 and m["max_flap_from_trim_deg"] > 0.5
    assert m["duration_s"] == pytest.approx(170.0)
    assert m["mean_abs_alt_error_m"] < 0.5 and m["max_alt_error_m"] < 3.0
    assert m["limit_violations"] == 0


def test_hold_in_turbulence_uses_the_flap_only_as_a_secondary_effector():
    # the flap follows its scheduled pitch trim and leaves it only when the
    # elevons' box binds: in light turbulence (elevons well inside +-15 deg; the
    # margins design's high-gain elevons touch their rate limit now and then, and
    # the pitch compensator's lead, 4.4x at high frequency, makes that more
    # frequent: the flap off its trim on 7.3 % of the ticks, under 1 % without) by under a
    # degree, its largest excursion on a tick the allocator reports saturated
    r = fly(load_scenario("hold"), arch="lq-alloc", actuators="realistic",
            turbulence="light", seed=0)
    m, log = r["metrics"], r["log"]
    assert m["flap_range_deg"][0] > 4.0  # the scheduled pitch trim of ours-gust, ~5 deg
    assert m["max_surface_deg"] < 15.0
    off = np.abs(log["flap_from_trim"])
    assert np.mean(off > 1e-6) < 0.1 and m["max_flap_from_trim_deg"] < 1.0
    assert log["saturated"][int(np.argmax(off))]
    m = _fly("hold", turbulence="moderate", seed=2)
    assert m["max_flap_from_trim_deg"] > 1.0  # ... and in moderate turbulence it is used


def test_same_seed_same_flight():
    a = fly(load_scenario("hold"), turbulence="light", seed=7, duration_s=5.0)["log"]
    b = fly(load_scenario("hold"), turbulence="light", seed=7, duration_s=5.0)["log"]
    assert (a["x"] == b["x"]).all()


# ---- the thesis' architectures reproduce the thesis' behaviour qualitatively


def test_thesis_force_input_holds_with_a_standing_error():
    # Figure 6.1: "the steady state error is roughly 5 m, and does not tend to zero"
    m = fly(load_scenario("hold"), arch="thesis-force", actuators="instant",
            duration_s=60.0)["metrics"]
    assert 2.0 < abs(m["steady_alt_error_m"]) < 15.0


def test_thesis_integral_action_removes_the_standing_error():
    # Figure 7.1: with the altitude integrator of C.2.3 the error decays to zero
    scn = load_scenario("hold")
    scn.weights["thesis-force"] = "thesis-integral"
    m = fly(scn, arch="thesis-force", actuators="instant", duration_s=60.0)["metrics"]
    assert abs(m["steady_alt_error_m"]) < 0.1


def test_thesis_pseudo_inverse_settles_to_another_equilibrium():
    # 6.2.1: with pinv(B) the aircraft "tends to a different equilibrium point"
    # (the thesis saw +9 m; ours settles on the other side, magnitude alike)
    m = fly(load_scenario("hold"), arch="thesis-pinv", actuators="instant",
            duration_s=60.0)["metrics"]
    assert 2.0 < abs(m["steady_alt_error_m"]) < 20.0


def test_thesis_pseudo_inverse_settles_more_slowly_than_force_input():
    # 6.2.1 / Fig 6.7: the allocated controller takes about 30 s to settle,
    # the force-input one (Fig 6.1) a few seconds
    def settle(arch):
        log = fly(load_scenario("hold"), arch=arch, actuators="instant",
                  duration_s=60.0)["log"]
        e = -(log["x"][:, 2] - log["ref"][:, 2])
        final = e[-1000:].mean()
        out = np.flatnonzero(np.abs(e - final) > 0.1 * abs(final))
        return log["t"][out[-1]]

    t_force, t_pinv = settle("thesis-force"), settle("thesis-pinv")
    assert t_pinv > 2.0 * t_force and t_force < 6.0


def test_online_redesign_during_the_descent_keeps_the_target():
    # 15 s level, then 5000 -> 2300 m in 270 s (the descent's first 2700 m; the whole
    # descent is the test above): the condition moves by 250 m eleven times; each
    # re-design runs in a worker process and takes over 0.4 s of sim time later
    m = _fly("descent-10", resolve=True, duration_s=285.0)
    assert m["online_redesigns"] >= 10
    assert m["max_alt_error_m"] < 2.0
    assert m["limit_violations"] == 0


def test_bad_turbulence_start_names_the_key(tmp_path):
    from src_common.config import ConfigError, config_dir

    text = (config_dir() / "scenarios" / "hold.yaml").read_text()
    p = tmp_path / "bad.yaml"
    p.write_text(text.replace("turbulence_start: rest", "turbulence_start: frozen"))
    with pytest.raises(ConfigError) as exc:
        load_scenario(str(p))
    assert exc.value.key == "turbulence_start" and str(p) in str(exc.value)


def test_cli_turbulence_start_flag_reaches_the_json(capsys):
    import json

    from flightsw.cli import main

    assert main(["scenario", "hold", "--turbulence", "light", "--turbulence-start",
                 "stationary", "--duration", "1", "--json"]) == 0
    m = json.loads(capsys.readouterr().out)
    assert m["turbulence_start"] == "stationary" and m["turbulence"] == "light"
