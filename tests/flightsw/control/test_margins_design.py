"""Issue 14's margins of the shipped design, through ``flightsw margins`` (docs/margins.md).

The worst schedule nodes of each weight set the controller flies (4000 m Mach
0.5, where the airframe diverges fastest in pitch, +18.9 rad/s, and 6000 m
Mach 0.4, where `ours`' disk margin is least): every loop
at a time at least 6 dB both ways and 45 deg, the input disk margin at least
6 dB / 36 deg, and the delay margin of 30 ms (each set with its pitch
compensator). A nonlinear check at the default point (5000 m Mach 0.45) flies
the pitch gain just inside and outside the linear downward margin, and the
whole ticks of delay either side of the linear answer, at the inputs and on
the nav input.
"""

from __future__ import annotations

import contextlib
import functools
import io
import json

import pytest

from flightsw.control import margins as M

#: the worst nodes of the schedule: 4000 m Mach 0.5 for the delay margin (and
#: every margin of ours-gust), 6000 m Mach 0.4 for ours' disk margin
WORST = [(4000.0, 0.5), (6000.0, 0.4)]
FB = {"actuator_feedback": "measured"}


@functools.cache
def _worst_node(weights: str, node: tuple[float, float]) -> tuple[int, dict]:
    """``flightsw margins --json`` at one node (once per weight set and node: both
    tests read the same run)."""
    from flightsw.margins_cli import main

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = main(["--weights", weights, "--alt", str(node[0]), "--mach", str(node[1]),
                   "--json", "--no-output-disk"])
    out = json.loads(buf.getvalue())
    assert out["actuator_feedback"] == "measured"
    (n,) = out["nodes"]
    return rc, n


@pytest.mark.parametrize("node", WORST)
@pytest.mark.parametrize("weights", ["ours", "ours-gust"])
def test_worst_node_meets_gain_phase_and_disk_margins(weights, node):
    rc, n = _worst_node(weights, node)
    assert n["stable"]
    for name, m in n["inputs"].items():
        if name == "flap":  # never moved: no loop
            assert m["gm_up_db"] is None
            continue
        for key in ("gm_up_db", "gm_down_db"):
            assert m[key] is None or m[key] >= 6.0, (name, key, m[key])
        assert m["pm_deg"] is None or m["pm_deg"] >= 45.0, (name, m["pm_deg"])
    assert n["disk_margin_db"] >= 6.0 and n["disk_margin_deg"] >= 36.0
    # the command's verdict agrees: whatever fails is the delay margin alone
    assert (rc == 0) == (not n["criteria_failed"])
    assert all("delay" in c for c in n["criteria_failed"])


@pytest.mark.parametrize("node", WORST)
@pytest.mark.parametrize("weights", ["ours", "ours-gust"])
def test_worst_node_delay_margin_at_least_30_ms(weights, node):
    rc, n = _worst_node(weights, node)
    assert n["delay_margin_ms"] >= 30.0 and rc == 0


@pytest.fixture(scope="module")
def gust():
    from flightsw.control.design import build_schedule
    from flightsw.control.weights import load_weights
    from src_common.config import load_airframe

    return build_schedule(load_airframe("default"), "lq-alloc", load_weights("ours-gust"),
                          [5000.0], [0.45], 0.01)


def test_nonlinear_check_at_the_default_point(gust):
    # the simulator's plant (what the nonlinear simulator flies), ours-gust at 5000 m M0.45
    loop = M.node_loop("ours-gust", 5000.0, 0.45, plant=M.SIM_PLANT,
                       actuator_feedback="measured", sched=gust)
    n = M.analyse(loop, output_disk=False)
    assert n["inputs"]["pitch"]["gm_down_db"] >= 6.0
    k = 10 ** (-n["inputs"]["pitch"]["gm_down_db"] / 20)
    inside = M.sim_check("ours-gust", "pitch", k * 1.05, duration_s=3.0, sched=gust, **FB)
    outside = M.sim_check("ours-gust", "pitch", k * 0.95, duration_s=3.0, sched=gust, **FB)
    assert inside["growth"] < 1.0 < outside["growth"]
    d = n["delay_ticks_all_inputs"]
    assert d >= 2
    short = M.sim_check("ours-gust", "pitch", 1.0, delay_ticks=d - 1, duration_s=3.0,
                        sched=gust, **FB)
    long = M.sim_check("ours-gust", "pitch", 1.0, delay_ticks=d, duration_s=3.0, sched=gust,
                       **FB)
    assert short["growth"] < 1.0 < long["growth"]
    # a late nav input (state, air data and thrust; the surfaces' feedback current)
    d = n["nav_delay_ticks"]
    assert d >= 2
    short = M.sim_check("ours-gust", "pitch", 1.0, duration_s=3.0, sched=gust,
                        nav_delay_ticks=d - 1, **FB)
    long = M.sim_check("ours-gust", "pitch", 1.0, duration_s=3.0, sched=gust,
                       nav_delay_ticks=d, **FB)
    assert short["growth"] < 1.0 < long["growth"]


def test_gust_filter_is_a_first_order_lag_on_the_gust_states(gust):
    import math

    import numpy as np

    from flightsw.control.lq_alloc import LqAllocController
    from flightsw.control.weights import load_weights
    from src_common.config import load_airframe

    tau = load_weights("ours-gust").gust_filter_s
    assert tau > 0
    ctrl = LqAllocController.for_airframe(gust, load_airframe("default"))
    assert ctrl.gust_filter_s == tau
    u0 = np.asarray(gust.u_trim[0, 0], float)
    x0 = np.asarray(gust.x_trim[0, 0], float)
    ctrl.reset(u0)
    alpha, vt = math.atan2(x0[5], x0[3]), float(np.hypot(x0[3], x0[5]))
    k = list(gust.states).index("gust_w")
    ctrl.step(x0, 5000.0, 0.45, x0, 0.0, 0.01, alpha, 0.0, vt)
    assert abs(ctrl.e[k]) < 1e-9  # engaged in still air
    x1 = x0.copy()
    x1[5] += 1.0  # a 1 m/s step of the air mass's w (inertial minus air data)
    a = math.exp(-0.01 / tau)
    for n in range(1, 11):
        ctrl.step(x1, 5000.0, 0.45, x0, 0.0, 0.01, alpha, 0.0, vt)
        assert ctrl.e[k] == pytest.approx(1.0 - a ** n, rel=1e-9), n


@pytest.mark.parametrize("body, text", [
    ("    gust_filter_s: 0.05\n", "needs a disturbance model"),
    ("    disturbance: dryden\n    gust_filter_s: -1\n", ">= 0"),
])
def test_gust_filter_bad_config_names_file_and_key(tmp_path, body, text):
    from flightsw.control.weights import load_weights
    from src_common.config import ConfigError

    p = tmp_path / "lq.yaml"
    p.write_text("sets:\n  w:\n    model: actuator\n    max_position_m: [3, 0.5, 0.3]\n"
                 "    max_velocity_mps: [1, 1, 1]\n    max_euler_deg: [2, 2, 2]\n"
                 "    max_rates_deg_s: [5, 5, 5]\n    max_thrust_state: 0.2\n"
                 "    max_inputs: {rudder_deg: 10, elevon_deg: 5, throttle: 0.3}\n" + body)
    with pytest.raises(ConfigError) as exc:
        load_weights("w", p)
    msg = str(exc.value)
    assert str(p) in msg and "sets.w.gust_filter_s" in msg and text in msg
