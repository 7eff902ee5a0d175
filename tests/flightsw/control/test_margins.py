"""Stability margins (flightsw.control.margins, python -m flightsw margins).

The routines against loops whose margins are known in closed form or
published, the linear reconstruction against the controller and the
simulator, and the command line.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from flightsw.control import margins as M

W = np.logspace(-3, 3, 4000)


def _routh_stable(den: np.ndarray, num: np.ndarray):
    """stable(k): every root of den + k num in the open left half-plane (numpy roots)."""

    def stable(k: float) -> bool:
        n = np.zeros_like(den)
        n[-num.size:] = num
        return bool(np.all(np.roots(den + k * n).real < 0))

    return stable


def test_integrator_lag_lag_gain_margin_closed_form():
    # L = k / (s (s + a) (s + b)): phase -180 at w = sqrt(a b), GM = a b (a + b) / k
    k, a, b = 4.0, 1.0, 5.0
    m = M.siso_margins(lambda w: k / (1j * w * (1j * w + a) * (1j * w + b)), W,
                       _routh_stable(np.array([1.0, a + b, a * b, 0.0]), np.array([k])))
    assert m.gm_up_db == pytest.approx(20 * math.log10(a * b * (a + b) / k), abs=1e-6)
    assert m.w_gm_up_rad_s == pytest.approx(math.sqrt(a * b), rel=1e-6)
    assert m.gm_down_db == math.inf  # stable down to k = 0


def test_integrator_lag_phase_and_delay_margin_closed_form():
    # L = k / (s (s + a)): |L| = 1 at wc^2 = (sqrt(a^4 + 4 k^2) - a^2) / 2, PM = atan(a / wc)
    k, a = 10.0, 2.0
    m = M.siso_margins(lambda w: k / (1j * w * (1j * w + a)), W)
    wc = math.sqrt((math.sqrt(a**4 + 4 * k * k) - a * a) / 2)
    pm = math.atan(a / wc)
    assert m.wc_rad_s == pytest.approx(wc, rel=1e-8)
    assert m.pm_deg == pytest.approx(math.degrees(pm), abs=1e-6)
    assert m.delay_margin_s == pytest.approx(pm / wc, rel=1e-8)
    assert m.gm_up_db == math.inf  # the phase never reaches -180


def test_pure_delay_loop():
    # L = k e^{-s tau} / s: wc = k, PM = 90 deg - k tau; phase -180 at w = pi / (2 tau)
    k, tau = 5.0, 0.05
    m = M.siso_margins(lambda w: k * np.exp(-1j * w * tau) / (1j * w), W)
    assert m.pm_deg == pytest.approx(90.0 - math.degrees(k * tau), abs=1e-6)
    assert m.delay_margin_s == pytest.approx((math.pi / 2 - k * tau) / k, rel=1e-8)
    assert m.gm_up_db == pytest.approx(20 * math.log10(math.pi / (2 * tau) / k), abs=1e-6)


def test_disk_margin_siso_against_python_control():
    import control

    # a sampled loop: python-control's own disk_margins (SISO: no slycot needed)
    dt = 0.01
    Ls = control.c2d(control.tf([20.0, 40.0], [1.0, 3.0, 0.0, 0.0]) * control.tf([1], [0.05, 1]),
                     dt)
    w = np.linspace(1e-3, math.pi / dt, 1500)
    dm, dgm, dpm = control.disk_margins(Ls, w, skew=0.0)
    num, den = np.ravel(Ls.num[0][0]), np.ravel(Ls.den[0][0])
    z = np.exp(1j * w * dt)
    S_w = 1.0 / (1.0 + np.polyval(num, z) / np.polyval(den, z))
    a, _, _ = M.disk_margin(None, w, S_w=S_w[:, None, None])
    g, p = M.disk_to_gain_phase(a)
    assert a == pytest.approx(dm, rel=1e-9)
    assert g == pytest.approx(dgm, rel=1e-9)
    assert p == pytest.approx(dpm, rel=1e-9)
    # alpha = 1 / max |S - T| / 2 by hand
    assert a == pytest.approx(1.0 / np.max(np.abs(S_w - 0.5)), rel=1e-12)


def test_disk_to_gain_phase_published():
    # MathWorks dm2gm(0.5): GM 1.6667, PM 28.0725 deg
    g, p = M.disk_to_gain_phase(0.5)
    assert 10 ** (g / 20) == pytest.approx(1.6667, abs=1e-4)
    assert p == pytest.approx(28.0725, abs=1e-4)


def test_multiloop_disk_margin_published_example():
    # MathWorks diskmargin, "Disk Margins of MIMO Feedback Loop": P = ss([0 10; -10 0],
    # I, [1 10; -10 1], 0), C = [1 -2; 0 1], Lo = P C: DiskMargin 0.3754 (bounds
    # 0.3754..0.3762), GainMargin [0.6839 1.4621], PhaseMargin +-21.2607, at w = 0
    A = np.array([[0.0, 10.0], [-10.0, 0.0]])
    C = np.array([[1.0, 10.0], [-10.0, 1.0]])
    K = np.array([[1.0, -2.0], [0.0, 1.0]])

    def S(x: float) -> np.ndarray:
        Lo = C @ np.linalg.solve(1j * x * np.eye(2) - A, np.eye(2)) @ K
        return np.linalg.inv(np.eye(2) + Lo)

    a, w0, a_unscaled = M.disk_margin(S, np.logspace(-3, 3, 600))
    assert 0.3754 - 5e-5 <= a <= 0.3762
    g, p = M.disk_to_gain_phase(a)
    assert 10 ** (g / 20) == pytest.approx(1.4621, abs=2e-3)
    assert p == pytest.approx(21.2607, abs=0.05)
    assert w0 < 0.01
    assert a_unscaled < a  # sigma_max alone is conservative


def test_mu_upper_triangular():
    # scalar blocks: mu of a triangular matrix is its largest diagonal entry (det(I - M D)
    # factors), far below its largest singular value
    Mx = np.array([[0.5, 10.0], [0.0, 0.2]], complex)
    mu, _ = M.mu_upper(Mx)
    assert mu == pytest.approx(0.5, abs=2e-3)
    assert np.linalg.norm(Mx, 2) > 10


# --------------------------------------------------------------------------- the loop


@pytest.fixture(scope="module")
def ours():
    from flightsw.control.design import build_schedule
    from flightsw.control.weights import load_weights
    from src_common.config import load_airframe

    return build_schedule(load_airframe("default"), "lq-alloc", load_weights("ours"),
                          [5000.0], [0.45], 0.01)


def _scalar_loop(k: float, out: int = 0) -> M.Loop:
    """x+ = x + u on the first command, read as plant output ``out``; u = -k y."""
    C = np.zeros((M.N_Y, 1))
    C[out, 0] = 1.0
    B = np.zeros((1, 5))
    B[0, 0] = 1.0
    plant = M.StateSpace(np.ones((1, 1)), B, C, np.zeros((M.N_Y, 5)), 0.01)
    D = np.zeros((5, M.N_Y))
    D[0, out] = -k
    ctrl = M.StateSpace(np.zeros((1, 1)), np.zeros((1, M.N_Y)), np.zeros((5, 1)), D, 0.01)
    return M.Loop(plant, ctrl, 0.0, 0.0, "scalar")


@pytest.mark.parametrize("k", [0.15, 0.3, 0.6, 0.9])
def test_nav_delay_ticks_against_the_characteristic_roots(k):
    # x(n+1) = x(n) - k x(n-d): z^(d+1) - z^d + k = 0; the first d with a root on or
    # outside the unit circle, from numpy's polynomial roots
    def unstable(d: int) -> bool:
        p = np.zeros(d + 2)
        p[0], p[1], p[-1] = 1.0, -1.0, p[-1] + k
        return bool(np.max(np.abs(np.roots(p))) >= 1.0)

    expect = next(d for d in range(1, 21) if unstable(d))
    assert M.nav_delay_ticks(_scalar_loop(k)) == expect  # Xn: a nav output
    # a static controller with every output late: the same as a delay at the inputs
    assert M.delay_ticks(_scalar_loop(k)) == expect
    # read from the servo feedback (current): no nav delay can destabilise it
    assert M.nav_delay_ticks(_scalar_loop(k, out=M.OUTPUTS.index("rudder_pos"))) is None


def test_linear_controller_reproduces_the_controller(ours):
    # LqAllocController + ConstrainedAllocator, 400 ticks of a small random nav walk;
    # small enough for the unsaturated region the linear loop is (the shipped `ours`
    # with measured feedback commands 2.5 deg at a 1e-4 walk, and the servo model's
    # rate limit then binds: 5e-3)
    for fb in ("model", "measured"):
        r = M.check_controller("ours", n_ticks=400, actuator_feedback=fb, sched=ours,
                               scale=1e-5)
        assert r["max_command"] > 1e-3  # it moved
        assert r["relative_error"] < 1e-6, fb


def test_measured_feedback_without_thrust_or_surface_feedback_stays_finite(ours):
    # a binding without thrust feedback (the hardware's NaN) flies the engine
    # model's state; a non-finite surface reading flies the model's servo states
    # for that tick: never a NaN into the gain
    import math

    from flightsw.control.lq_alloc import LqAllocController
    from src_common.config import load_airframe

    af = load_airframe("default")
    ctrl = LqAllocController.for_airframe(ours, af)
    ctrl.actuator_feedback = "measured"
    u0 = np.asarray(ours.u_trim[0, 0], float)
    x0 = np.asarray(ours.x_trim[0, 0], float)
    ctrl.reset(u0)
    vt = float(np.hypot(x0[3], x0[5]))
    for k in range(50):
        act = u0.copy()
        if k % 10 == 5:
            act[1] = math.nan
        ctrl.measure(act, math.nan)
        ctrl.step(x0, 5000.0, 0.45, x0, 0.0, 0.01, math.atan2(x0[5], x0[3]), 0.0, vt)
        assert np.all(np.isfinite(ctrl.u_cmd)), k
    assert ctrl.measured_ticks == 45  # the 5 ticks with a NaN surface flew the model


def test_linear_loop_reproduces_the_simulator(ours):
    # the simulator flown by the controller from a small kick, minus the unkicked flight;
    # the remainder is second order: halving the kick halves the relative error
    r1 = M.check_loop("ours", n_ticks=200, dx={"W": 0.004, "P": 4e-5}, sched=ours)
    r2 = M.check_loop("ours", n_ticks=200, dx={"W": 0.002, "P": 2e-5}, sched=ours)
    assert r1["max_relative_error"] < 3e-3
    assert r2["max_relative_error"] == pytest.approx(r1["max_relative_error"] / 2, rel=0.2)


def test_sim_check_brackets_the_pitch_gain_margin():
    # the simulator's plant: the pitch loop's downward margin, flown just inside and
    # outside (the v1 design with the model feedback; the shipped design's check is in
    # test_margins_design.py)
    from flightsw.control.design import build_schedule
    from flightsw.control.weights import load_weights
    from src_common.config import load_airframe

    v1 = build_schedule(load_airframe("default"), "lq-alloc", load_weights("ours-v1"),
                        [5000.0], [0.45], 0.01)
    loop = M.node_loop("ours-v1", 5000.0, 0.45, plant=M.SIM_PLANT, sched=v1)
    n = M.analyse(loop, output_disk=False)
    k = 10 ** (-n["inputs"]["pitch"]["gm_down_db"] / 20)
    inside = M.sim_check("ours-v1", "pitch", k * 1.04, duration_s=3.0, sched=v1)
    outside = M.sim_check("ours-v1", "pitch", k * 0.96, duration_s=3.0, sched=v1)
    assert inside["growth"] < 1.0 < outside["growth"]


def test_cli_json_reproduces_the_issue_table(capsys):
    # issue 14's figures for ours (now ours-v1) at 5000 m Mach 0.45, from an earlier, independent
    # analysis: pitch +7.6 / -3.2 dB, 24.0 deg; elevon +10.0 / -5.7 dB, 35.2 deg;
    # rudder 43.6 deg; disk +-3.2 dB / +-20.8 deg; delay 20.1 ms
    from flightsw.margins_cli import main

    rc = main(["--weights", "ours-v1", "--alt", "5000", "--mach", "0.45", "--json",
               "--no-output-disk"])
    out = json.loads(capsys.readouterr().out)
    assert rc == 1  # MIL-F-9490D not met
    (n,) = out["nodes"]
    for key in ("alt_m", "mach", "inputs", "disk_margin_db", "disk_margin_deg",
                "delay_margin_ms"):
        assert key in n
    assert set(n["inputs"]) == set(M.LOOPS)
    p = n["inputs"]["pitch"]
    assert (round(p["gm_up_db"], 1), round(p["gm_down_db"], 1), round(p["pm_deg"], 1)) == \
        (7.6, 3.2, 24.0)
    e = n["inputs"]["elevon_left"]
    assert (round(e["gm_up_db"], 1), round(e["gm_down_db"], 1), round(e["pm_deg"], 1)) == \
        (10.0, 5.7, 35.2)
    assert round(n["inputs"]["rudder"]["pm_deg"], 1) == 43.6
    assert (round(n["disk_margin_db"], 1), round(n["disk_margin_deg"], 1)) == (3.2, 20.8)
    assert round(n["delay_margin_ms"], 1) == 20.1
    assert n["inputs"]["flap"]["gm_up_db"] is None  # never moved: no loop


@pytest.mark.parametrize("argv, text", [
    (["--alt", "5000"], "--alt and --mach go together"),
    (["--schedule", "--alt", "5000", "--mach", "0.45"], "--schedule takes no --alt/--mach"),
    (["--alt", "nan", "--mach", "0.45"], "--alt: expected a finite number"),
    (["--alt", "5000", "--mach", "3"], "--mach: 3 is outside"),
    (["--weights", "nope"], "sets.nope"),
    (["--plant", "wrong"], "--plant"),
    (["--sim-check", "--feedback", "measured-rate"], "--sim-check: the controller flies"),
])
def test_cli_bad_input_is_one_line(capsys, argv, text):
    from flightsw.margins_cli import main

    assert main(argv) == 2
    err = capsys.readouterr().err
    assert text in err
    assert len(err.strip().splitlines()) == 1
    assert "Traceback" not in err


@pytest.mark.parametrize("growth, last, diverged, persists", [
    (20.0, 1.7, False, True),     # grew
    (0.5, 0.5, True, True),       # diverged
    (0.11, 0.95, False, True),    # a limit cycle at a tenth of the kick
    (9e-5, 0.22, False, False),   # decayed
    (6.6e-4, 1.13, False, False),  # decayed to noise, whatever its last ratio
    (0.3, 0.6, False, False),     # still decaying
])
def test_sim_check_verdict_counts_a_limit_cycle_as_outside(growth, last, diverged, persists):
    from flightsw.margins_cli import _persists

    assert _persists({"growth": growth, "growth_last_s": last, "diverged": diverged}) is persists
