"""Numerical linearisation against the thesis (Table 4-1, (5.12), (5.13)) and the model."""

from __future__ import annotations

import contextlib
import io
import json
import math

import numpy as np
import pytest
from scipy.linalg import expm

from sim.linearize import classify_modes, jacobians, linearize, main_linearize
from sim.model import Plant, Simulator
from sim.trim import trim_level
from tests.thesis_data import thesis_point

D = math.pi / 180.0
# Table 4-1, 5000 m, Mach 0.45, "close to an equilibrium point"
THESIS_EIG = np.array([-11.39, -0.3299 + 6.9879j, -0.3299 - 6.9879j, -0.31235, -0.043869,
                       -0.00017791, 0, 0, 0, 0.00017133, 0.023903, 9.6612])


@pytest.fixture(scope="module")
def plant() -> Plant:
    return Plant.from_name("thesis")


@pytest.fixture(scope="module")
def lin(plant: Plant):
    return linearize(plant, trim_level(plant, 5000.0, tas=140.0))


def _table(title: str, modes: list[dict]) -> None:
    print(f"\n{title}")
    print(f"  {'ours':>24s}   {'mode':22s} {'axis':4s}   thesis Table 4-1")
    ours = sorted(modes, key=lambda m: (m["eigenvalue"].real, m["eigenvalue"].imag))
    for m, th in zip(ours, sorted(THESIS_EIG, key=lambda z: (z.real, z.imag)), strict=True):
        lam = m["eigenvalue"]
        print(f"  {lam.real:+11.5f} {lam.imag:+10.5f}i   {m['mode']:22s} {m['axis']:4s}"
              f"   {th.real:+11.5f} {th.imag:+8.4f}i")


def _check_table_4_1(modes: list[dict]) -> None:
    eig = np.array([m["eigenvalue"] for m in modes])
    real = eig[np.abs(eig.imag) < 1e-9].real
    # the short period splits into two real roots
    sp = [m for m in modes if m["mode"] == "short period"]
    assert len(sp) == 2 and all(abs(m["eigenvalue"].imag) < 1e-9 for m in sp)
    unstable = max(real)
    stable = min(real)
    assert unstable == pytest.approx(9.6612, rel=0.25)
    assert stable == pytest.approx(-11.39, rel=0.30)
    # one lightly damped fast oscillatory pair, and it is the Dutch roll (lateral)
    osc = [m for m in modes if abs(m["eigenvalue"].imag) > 1.0]
    assert len(osc) == 2
    assert all(m["mode"] == "Dutch roll" and m["axis"] == "lat" for m in osc)
    assert osc[0]["wn_rad_s"] == pytest.approx(abs(-0.3299 + 6.9879j), rel=0.25)
    assert osc[0]["zeta"] < 0.2  # thesis 0.047
    # everything else is slow: the roll mode below 1 rad/s, the rest near zero
    rest = [m for m in modes if m not in sp and m not in osc]
    assert all(m["wn_rad_s"] < 1.0 for m in rest)
    assert sum(m["wn_rad_s"] < 0.2 for m in rest) >= 7
    assert sum(m["mode"] == "neutral" for m in rest) == 3  # Xn, Ye, psi


def test_eigenvalues_at_trim_vs_table_4_1(lin) -> None:
    _table("eigenvalues, thesis airframe, level trim 5000 m 140 m/s", lin.modes())
    _check_table_4_1(lin.modes())


def test_eigenvalues_at_thesis_point(plant: Plant) -> None:
    """The thesis' own target: (5.12), surfaces at zero, not quite an equilibrium."""
    A, _, _ = jacobians(plant, thesis_point(), np.zeros(4), 1500.0)
    eig, vec = np.linalg.eig(A)
    modes = classify_modes(eig, vec, 140.2)
    _table("eigenvalues, thesis airframe, at (5.12) with surfaces at zero", modes)
    _check_table_4_1(modes)
    # off-equilibrium, the phugoid splits into real roots as in Table 4-1
    real = np.sort(eig[np.abs(eig.imag) < 1e-9].real)
    assert np.any(np.isclose(real, -0.043869, rtol=0.25))
    assert np.any(np.isclose(real, 0.023903, rtol=0.25))


def test_a_matrix_entries_vs_5_4_1(plant: Plant) -> None:
    """Kinematic and gravity entries of A at (5.12) (printed in 5.4.1.3/5.4.1.4)."""
    A, _, _ = jacobians(plant, thesis_point(), np.zeros(4), 1500.0)
    V = math.hypot(140.0, 7.5)
    assert A[1, 8] == pytest.approx(V, rel=1e-6)  # Ye / psi: 140.2
    assert A[2, 7] == pytest.approx(-V, rel=1e-6)
    assert A[1, 6] == pytest.approx(-7.5, rel=1e-6)
    assert A[3, 7] == pytest.approx(-9.7768, rel=1e-3)  # U / theta: -g cos(theta)
    assert A[4, 6] == pytest.approx(9.7768, rel=1e-3)
    assert A[5, 7] == pytest.approx(-0.52375, rel=1e-3)
    assert A[3, 10] == pytest.approx(-7.5, rel=1e-3)  # U / Q = -W
    assert A[4, 9] == pytest.approx(7.5535, rel=1e-3)  # V / P = W (+ Y_p)
    assert A[8, 11] == pytest.approx(1.0014, rel=1e-3)  # psi / R = 1 / cos(theta)
    # speed derivatives the thesis prints: X_u, Z_u, Z_w, X_Ze, Z_Ze
    assert A[3, 3] == pytest.approx(-2.5309e-2, rel=0.1)
    assert A[5, 3] == pytest.approx(-5.7208e-2, rel=0.1)
    assert A[5, 5] == pytest.approx(-1.2426, rel=0.05)
    assert A[3, 2] == pytest.approx(-1.7249e-4, rel=0.1)
    assert A[5, 2] == pytest.approx(-9.58e-4, rel=0.1)


def test_b_forces_is_mass_and_inertia(plant: Plant, lin) -> None:
    B = lin.B_forces
    expect = np.zeros((12, 6))
    expect[3:6, 0:3] = np.eye(3) / plant.airframe.mass_kg
    expect[9:12, 3:6] = np.linalg.inv(plant.airframe.inertia_kgm2)
    assert np.allclose(B, expect, rtol=1e-7, atol=1e-12)
    assert B[3, 0] == pytest.approx(1.4286e-3, rel=1e-4)  # (5.4.2)


def test_b_actuators_vs_5_13(plant: Plant, lin) -> None:
    Bu = lin.B_actuators
    print("\nB_actuators (per deg, per unit throttle), ours vs (5.13) magnitudes:")
    thesis = np.array([[0, 7.4026, 7.4026, 4000], [166.41, 0, 0, 0], [0, 141.53, 141.53, 0],
                       [0, 71.751, 71.751, 0], [0, 114.26, 114.26, 400],
                       [178.57, 8.3345, 8.3345, 0]])
    for i, r in enumerate("XYZLMN"):
        print(f"  {r}  " + "  ".join(f"{Bu[i, j]:+10.3f} ({thesis[i, j]:7.2f})" for j in range(4)))
    # symmetry: elevons act alike on X, Z, M and oppositely on L, N
    for i in (0, 2, 4):
        assert Bu[i, 1] == pytest.approx(Bu[i, 2], rel=1e-6)
    for i in (3, 5):
        assert Bu[i, 1] == pytest.approx(-Bu[i, 2], rel=1e-6)
    # throttle: steady thrust per unit throttle along x, and its moment 0.1 m below the c.g.
    tmax = plant.max_thrust(5000.0)
    assert Bu[0, 3] == pytest.approx(tmax, rel=1e-9)
    assert Bu[4, 3] == pytest.approx(plant.airframe.engine.thrust_offset_z_m * tmax, rel=1e-9)
    # elevon lift, pitch and roll effectiveness: the big three of (5.13)
    assert abs(Bu[2, 1]) == pytest.approx(141.53, rel=0.15)
    assert abs(Bu[4, 1]) == pytest.approx(114.26, rel=0.15)
    assert abs(Bu[3, 1]) == pytest.approx(71.751, rel=0.15)
    assert Bu[2, 1] < 0 and Bu[4, 1] < 0  # trailing edge down: lift up, nose down


def test_rudder_effectiveness_vs_5_13(lin) -> None:
    Bu = lin.B_actuators
    if np.all(Bu[:, 0] == 0.0):
        pytest.skip("aero tables carry no vortex-lattice rudder data yet (sim/data/vlm_lateral)")
    assert abs(Bu[1, 0]) == pytest.approx(166.41, rel=0.3)
    assert abs(Bu[5, 0]) == pytest.approx(178.57, rel=0.3)


def test_linear_model_predicts_the_nonlinear_response(plant: Plant, lin) -> None:
    """A small perturbation flown by the nonlinear simulator follows expm(A t)."""
    sim = Simulator(plant.airframe, dt=0.005, actuator_mode="instant", aero=plant.aero)
    tr = lin.trim
    dx = np.zeros(12)
    dx[5] = 0.002  # W, m/s
    dx[4] = 0.002  # V, m/s
    dx[9] = 2e-5  # P, rad/s
    T = 0.3
    sim.reset(tr.x0, tr.u0, tr.thrust)
    ref = sim.run(tr.u0, T)[-1, 1:13]  # the trim itself, flown (Xn advances)
    sim.reset(tr.x0 + dx, tr.u0, tr.thrust)
    x_nl = sim.run(tr.u0, T)[-1, 1:13] - ref
    x_lin = expm(lin.A * T) @ dx
    # the perturbation grows tenfold (short period) and stays linear: 1 % agreement
    assert abs(x_nl[10]) > 10 * abs(dx[9])
    err = np.abs(x_nl - x_lin)
    tol = 0.01 * np.abs(x_lin) + 1e-10
    assert np.all(err < tol), (x_nl, x_lin)


def test_cli_json(capsys) -> None:
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = main_linearize(["--alt", "5000", "--tas", "140", "--airframe", "thesis", "--json"])
    assert rc == 0
    d = json.loads(buf.getvalue())
    for k in ("alpha_deg", "theta_deg", "elevon_left_deg", "elevon_right_deg", "rudder_deg",
              "thrust_N", "throttle"):
        assert k in d["trim"]
    assert np.array(d["A"]).shape == (12, 12)
    assert np.array(d["B_forces"]).shape == (12, 6)
    assert np.array(d["B_actuators"]).shape == (6, 4)
    assert np.array(d["eigenvalues"]).shape == (12, 2)
