"""The full simulator: trim hold, uncontrolled responses (thesis 4.3.3), attitude
forms, force input, wind, turbulence, the scenario runner."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.model import NAV_NAMES, Plant, Simulator, main_run, run_scenario
from sim.trim import trim_level
from src_common import state as S
from tests.thesis_data import thesis_point

D = math.pi / 180.0
SCENARIO = "open_loop_elevon_step"


@pytest.fixture(scope="module")
def plant() -> Plant:
    return Plant.from_name("thesis")


@pytest.fixture(scope="module")
def tr(plant: Plant):
    return trim_level(plant, 5000.0, tas=140.0)


def _sim(plant: Plant, **kw) -> Simulator:
    kw.setdefault("actuator_mode", "instant")
    return Simulator(plant.airframe, aero=plant.aero, **kw)


def test_holds_trim(plant: Plant, tr) -> None:
    sim = _sim(plant)
    sim.reset(tr.x0, tr.u0, tr.thrust)
    hist = sim.run(tr.u0, 1.0)
    x = hist[-1, S.NAV_X]
    assert x[S.XN] == pytest.approx(140.0 * math.cos(0.0) * 1.0, rel=1e-9)
    assert np.abs(x[3:12] - tr.x0[3:12]).max() < 1e-6  # unstable: round-off grows e^(11 t)
    assert abs(x[S.ZE] - tr.x0[S.ZE]) < 1e-5
    assert hist[-1, S.NAV_VT] == pytest.approx(140.0, abs=1e-6)
    assert hist[-1, S.NAV_ALPHA] == pytest.approx(tr.alpha, abs=1e-8)
    assert hist[-1, S.NAV_THRUST] == pytest.approx(tr.thrust, rel=1e-9)
    assert hist[-1, S.NAV_T] == pytest.approx(1.0)
    assert hist[-1, S.NAV_CLAMP] == 0


def test_default_reset_is_the_level_trim(plant: Plant, tr) -> None:
    sim = _sim(plant)
    assert np.allclose(sim.x, tr.x0)
    assert np.allclose(sim.surfaces, tr.u0[:4])
    assert sim.thrust == pytest.approx(tr.thrust)
    assert sim.t == 0.0 and sim.nav.shape == (S.N_NAV,) and len(NAV_NAMES) == S.N_NAV


def test_start_flap_trims_with_the_flap_deployed(plant: Plant, tr) -> None:
    """`sim serve --start-flap-deg`: the default start is trimmed with the flap held
    there (the elevons take up its pitch moment) and is a trim: it holds."""
    sim = _sim(plant)
    sim.set_start_flap(5.5 * D)
    sim.reset()
    assert sim.surfaces[3] == 5.5 * D
    # the flap's pitch moment takes over part of the elevons' trim deflection
    assert sim.surfaces[1] < tr.u0[1] and sim.surfaces[1] == sim.surfaces[2]
    x0 = sim.x.copy()
    hist = sim.run(sim.nav[S.NAV_ACT].copy(), 1.0)
    assert np.abs(hist[-1, S.NAV_X][3:12] - x0[3:12]).max() < 1e-6
    for bad in (-1 * D, 41 * D, math.nan):
        with pytest.raises(ValueError, match="start flap must be within the flap's travel"):
            sim.set_start_flap(bad)


def test_sim_serve_refuses_a_bad_start_flap_in_one_line(capsys) -> None:
    from sim.serve import main

    assert main(["--start-flap-deg", "45", "--port", "0", "--airframe", "thesis"]) == 2
    err = capsys.readouterr().err.strip()
    assert "--start-flap-deg" in err and "0..40 deg" in err and len(err.splitlines()) == 1


def _pitch_response(plant: Plant, elevon_deg: float, T: float = 0.4) -> np.ndarray:
    """Thesis 4.3.3: from (5.12), elevons held, no control."""
    sim = _sim(plant)
    u = np.array([0.0, elevon_deg * D, elevon_deg * D, 0.0, 0.585])
    sim.reset(thesis_point(), u, 1434.0)
    return sim.run(u, T)


def test_uncontrolled_low_elevon_pitches_up(plant: Plant) -> None:
    """Figure 4.9: elevons at 10 deg, nose up, doubling in about 0.1 s."""
    h = _pitch_response(plant, 10.0)
    t = h[:, S.NAV_T]
    q = h[:, 1 + S.Q] / D
    alpha = h[:, S.NAV_ALPHA] / D
    # doubling time of the pitch rate while the motion is still small (alpha < 10 deg)
    i1 = np.searchsorted(q, 10.0)
    i2 = np.searchsorted(q, 40.0)
    t_double = (t[i2] - t[i1]) / math.log2(q[i2] / q[i1])
    print(f"\nFigure 4.9 (elevons 10 deg): q doubles in {t_double:.3f} s (thesis: about 0.1 s); "
          f"alpha {alpha[0]:.2f} -> {alpha[-1]:.1f} deg and q {q[-1]:.0f} deg/s at 0.4 s "
          "(thesis: about 25 deg and 250 deg/s)")
    # alpha dips for one step while the pitch rate builds up, then rises
    assert np.all(np.diff(q) > 0) and np.all(np.diff(alpha[1:]) > 0)
    assert 0.05 < t_double < 0.15
    assert 15.0 < alpha[-1] < 35.0  # Figure 4.9: about 25 deg at 0.4 s
    assert 150.0 < q[-1] < 350.0  # Figure 4.9: about 250 deg/s at 0.4 s


def test_uncontrolled_high_elevon_pitches_down(plant: Plant) -> None:
    """Figure 4.10: elevons at 14 deg, nose down."""
    h = _pitch_response(plant, 14.0, 0.35)
    q = h[:, 1 + S.Q] / D
    alpha = h[:, S.NAV_ALPHA] / D
    print(f"\nFigure 4.10 (elevons 14 deg): alpha {alpha[0]:.2f} -> {alpha[-1]:.1f} deg, "
          f"q {q[-1]:.0f} deg/s at 0.35 s (thesis: about -6 deg, -120 deg/s)")
    assert np.all(np.diff(q) < 0) and np.all(np.diff(alpha[1:]) < 0)
    assert alpha[-1] < 0.0 and q[-1] < -50.0


def test_quaternion_agrees_with_euler(plant: Plant) -> None:
    hs = []
    for att in ("euler", "quaternion"):
        sim = _sim(plant, attitude=att)
        u = np.array([2 * D, 11 * D, 9 * D, 0.0, 0.6])
        sim.reset(thesis_point(), u, 1434.0)
        hs.append(sim.run(u, 0.4))
    assert np.abs(hs[0][-1, 7:10]).max() > 0.05  # roll and pitch moved
    # the two forms integrate different variables: they agree to RK4 truncation
    # (measured 8e-7 m on Xn at dt = 0.01 s, falling 16x per halving of dt)
    diff = np.abs(hs[0][:, 1:13] - hs[1][:, 1:13])
    assert diff[:, 0:3].max() < 5e-6  # m
    assert diff[:, 3:6].max() < 1e-6  # m/s
    assert diff[:, 6:12].max() < 1e-7  # rad, rad/s
    assert np.allclose(hs[0][:, 13:], hs[1][:, 13:], rtol=1e-8, atol=1e-7)  # air data etc.


def test_quaternion_loops_through_vertical(plant: Plant) -> None:
    """Elevons at zero (far below trim): the nose goes over the top.

    In the quaternion form theta passes 90 deg and the Euler read-out flips
    (phi, psi -> 180 deg). This symmetric pull has no roll or yaw, so even the
    Euler form survives it (the tan(theta) terms multiply zero): both must
    describe the same attitude.
    """
    from sim import eom

    out = []
    for att in ("quaternion", "euler"):
        sim = _sim(plant, attitude=att)
        u = np.array([0.0, 0.0, 0.0, 0.0, 1.0])
        sim.reset(thesis_point(), u, 2400.0)
        h = sim.run(u, 0.6)
        assert np.all(np.isfinite(h))
        out.append((h, sim))
    hq, sq = out[0]
    he, _ = out[1]
    assert hq[:, 1 + S.THETA].max() > 85 * D
    assert abs(hq[-1, 1 + S.PHI]) == pytest.approx(math.pi, abs=1e-6)  # over the top
    assert he[-1, 1 + S.THETA] > math.pi  # the same pitch, past 180 deg, in Euler angles
    Cq = np.empty((3, 3))
    Ce = np.empty((3, 3))
    eom.dcm_from_euler(*hq[-1, 1 + S.PHI:1 + S.PSI + 1], Cq)
    eom.dcm_from_euler(*he[-1, 1 + S.PHI:1 + S.PSI + 1], Ce)
    assert np.allclose(Cq, Ce, atol=1e-6)
    assert np.allclose(hq[:, 1:7], he[:, 1:7], atol=1e-4)  # same flight path
    q4 = sq.x_internal[6:10]
    assert abs(np.linalg.norm(q4) - 1.0) < 1e-12


def test_force_input_holds_with_equilibrium_forces(plant: Plant, tr) -> None:
    sim = _sim(plant, force_input=True)
    sim.reset(tr.x0)
    f = sim.equilibrium_forces()
    # the forces that replace the trimmed controls: thrust and the elevons' lift/moment
    assert f[0] > 1000.0 and abs(f[1]) < 1e-6
    hist = sim.run(f, 0.5)
    assert np.abs(hist[-1, 1 + 3:1 + 12] - tr.x0[3:12]).max() < 1e-6
    assert sim.thrust == 0.0 and np.all(sim.surfaces == 0.0)
    # a pure pitching moment gives Q_dot = (J^-1 M)_Q at once
    sim.reset(tr.x0)
    dM = np.zeros(6)
    dM[4] = 1000.0
    sim.step(f + dM)
    assert sim.x[S.Q] == pytest.approx(0.01 * 1000.0 / 323.13, rel=0.02)


def test_steady_wind_is_carried(plant: Plant, tr) -> None:
    wind = np.array([10.0, -5.0, 0.0])
    sim = _sim(plant, wind_ned=wind)
    hist = sim.run(tr.u0, 0.5)  # the default reset trims in the air mass
    assert hist[-1, S.NAV_VT] == pytest.approx(140.0, abs=1e-5)
    assert hist[-1, S.NAV_ALPHA] == pytest.approx(tr.alpha, abs=1e-7)
    # ground track: air-relative velocity plus the wind
    assert hist[-1, 1 + S.XN] == pytest.approx((140.0 + 10.0) * 0.5, rel=1e-6)
    assert hist[-1, 1 + S.YE] == pytest.approx(-5.0 * 0.5, abs=1e-5)


def test_turbulence_is_seeded_and_changes_air_data(plant: Plant, tr) -> None:
    runs = []
    for seed in (1, 1, 2):
        sim = _sim(plant, turbulence="moderate", seed=seed)
        runs.append(sim.run(tr.u0, 0.2))
    assert np.array_equal(runs[0], runs[1])
    assert not np.allclose(runs[0], runs[2])
    calm = _sim(plant).run(tr.u0, 0.2)
    assert np.abs(runs[0][1:, S.NAV_ALPHA] - calm[1:, S.NAV_ALPHA]).max() > 1e-4


def test_realistic_actuators_lag(plant: Plant, tr) -> None:
    sim = _sim(plant, actuator_mode="realistic")
    u = tr.u0.copy()
    u[1] = u[2] = tr.u0[1] + 2 * D
    sim.step(u)
    moved = sim.surfaces[1] - tr.u0[1]
    assert 0.0 < moved < 2 * D  # on its way, not there
    for _ in range(30):
        sim.step(u)
    assert sim.surfaces[1] == pytest.approx(u[1], abs=0.05 * D)


def test_scenario_runner(tmp_path) -> None:
    hist, info = run_scenario(SCENARIO)
    assert hist.shape == (51, S.N_NAV)
    el = hist[:, S.NAV_ACT][:, 1]
    assert el[5] == pytest.approx(info["trim"].elevon_left) and el[-1] == pytest.approx(8 * D)
    assert hist[-1, 1 + S.Q] > 0.1  # below trim elevon: nose up
    out = tmp_path / "h.csv"
    assert main_run([SCENARIO, "--out", str(out)]) == 0
    data = np.genfromtxt(out, delimiter=",", names=True)
    assert data.shape == (51,) and "alpha" in data.dtype.names
    npz = tmp_path / "h.npz"
    assert main_run([SCENARIO, "--out", str(npz)]) == 0
    assert np.load(npz)["theta"].shape == (51,)


def test_turbulent_start_is_in_equilibrium_with_the_local_air():
    # the first gust is in the first nav sample, and the air-relative state is the
    # trim's: no step gust at t = 0 (a real atmosphere has none)
    from sim.model import Simulator
    from src_common.state import NAV_ALPHA, NAV_VT

    calm = Simulator("default", dt=0.01)
    calm.reset()
    rough = Simulator("default", dt=0.01, turbulence="moderate", seed=4)
    rough.reset()
    assert rough.nav[NAV_ALPHA] == pytest.approx(calm.nav[NAV_ALPHA], abs=1e-12)
    assert rough.nav[NAV_VT] == pytest.approx(calm.nav[NAV_VT], abs=1e-9)
    assert not np.allclose(rough.x[3:6], calm.x[3:6])  # the gust is in the inertial velocity
    # one step later the air-relative angle has moved by a small amount, not a jump
    a0 = rough.nav[NAV_ALPHA]
    rough.step(np.asarray(rough.default_trim().u0, float))
    assert abs(rough.nav[NAV_ALPHA] - a0) < np.radians(0.2)


def test_turbulence_from_rest_starts_calm_and_builds_up():
    # Simulink's Dryden blocks (the thesis' 4.2.2) start with their filters at rest
    from sim.model import Simulator

    calm = Simulator("default", dt=0.01)
    calm.reset()
    rest = Simulator("default", dt=0.01, turbulence="moderate", seed=4, turbulence_start="rest")
    rest.reset()
    np.testing.assert_array_equal(rest.x, calm.x)  # no gust at t = 0: exactly the trim
    u = np.asarray(rest.default_trim().u0, float)
    g = []
    for _ in range(1000):
        rest.step(u)
        g.append(rest._gust.copy())
    g = np.abs(np.array(g))
    # one step from rest: a gust of order sigma sqrt(2 dt V / L) (0.2 m/s), not sigma
    assert g[0].max() < 0.5
    assert g[-200:].max() > 0.5
    with pytest.raises(ValueError, match="turbulence_start"):
        Simulator("default", turbulence="moderate", turbulence_start="cold")
