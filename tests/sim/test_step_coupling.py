"""Servos and engine coupled to the rigid body within the simulator's step (issue 14).

Independent references, computed here:

- the closed-form second-order step response and the first-order lag
  ``exp(-t / tau)`` at the RK4 stage times (start, middle, end of a step);
- a fine-step (1e-5 s) integration of the continuous rate-limited servo;
- the zero-order-hold discretisation (``scipy.linalg.expm``) of the
  continuous coupled plant, rigid body + four linear servos + thrust lag,
  built here by central differences of the model's right-hand side
  (``Plant.derivatives``), against the Jacobian of one ``Simulator.step``;
- the simulator's own response at an eighth of the step, for the order of
  convergence of the coupled step.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.linalg import expm

from sim.actuators import Actuators
from sim.engine import engine_params, engine_stages, engine_step, max_thrust
from sim.model import LD_AERO, LD_ENGINE, Simulator
from src_common.atmosphere import isa
from src_common.config import load_airframe
from src_common.state import ELEVON_L, ELEVON_R, FLAP, NAV_X, RUDDER

AF = load_airframe("default")
CFG = AF.actuators
DEG = math.pi / 180.0
DT = 0.01
WN, ZETA = CFG.natural_frequency_rad_s, CFG.damping
RATE = CFG.rate_limit_rad_s


def analytic_step(t: np.ndarray, wn: float = WN, zeta: float = ZETA) -> np.ndarray:
    """Unit step response of ``x'' = wn^2 (1 - x) - 2 zeta wn x'`` from rest."""
    wd = wn * math.sqrt(1.0 - zeta**2)
    return 1.0 - np.exp(-zeta * wn * t) * (np.cos(wd * t)
                                           + zeta / math.sqrt(1.0 - zeta**2) * np.sin(wd * t))


def stage_history(act: Actuators, cmds: np.ndarray) -> np.ndarray:
    """(n, 3, 4) positions at the start, middle and end of each step."""
    return np.array([act.step_stages(c).copy() for c in cmds])


# --------------------------------------------------------------------------- servos


@pytest.mark.parametrize("bandwidth", [1.0, 0.7])  # 4 and 3 -> 4 sub-steps per step
def test_servo_within_the_step_is_the_analytic_second_order_response(bandwidth) -> None:
    act = Actuators(CFG, DT)
    act.set_factors(1.0, bandwidth)
    assert act.n_substeps % 2 == 0
    A = 1.0 * DEG  # peak rate ~ 0.55 A wn: well inside the 120 deg/s limit
    n = 40
    cmds = np.tile([A, -A, 0.5 * A, 0.5 * A], (n, 1))
    st = stage_history(act, cmds)
    t = DT * np.arange(n)
    ref = np.stack([analytic_step(t, WN * bandwidth), analytic_step(t + DT / 2, WN * bandwidth),
                    analytic_step(t + DT, WN * bandwidth)], axis=1)  # (n, 3)
    for i, a in ((RUDDER, A), (ELEVON_L, -A), (ELEVON_R, 0.5 * A), (FLAP, 0.5 * A)):
        np.testing.assert_allclose(st[:, :, i], a * ref, atol=1e-12 * A)
    # the end of a step is the start of the next, and step() returns the end
    np.testing.assert_array_equal(st[1:, 0], st[:-1, 2])
    np.testing.assert_array_equal(act.position, st[-1, 2])


def test_servo_within_the_step_keeps_rate_and_position_limits() -> None:
    act = Actuators(CFG, DT)
    n = 60
    cmds = np.tile([50 * DEG, -15 * DEG, 15 * DEG, 0.0], (n, 1))  # rudder beyond its stop
    st = stage_history(act, cmds)
    # one sequence of half-step samples: start, middle, end, middle, end, ...
    seq = np.concatenate([st[:1, 0], st[:, 1:].reshape(-1, 4)])
    step = np.abs(np.diff(seq, axis=0))
    assert step.max() <= RATE * DT / 2 * (1 + 1e-12)
    assert np.isclose(step[5:15, ELEVON_L], RATE * DT / 2, rtol=1e-12).all()  # rate-limited
    hi = CFG.rudder_limit_rad
    assert seq[:, RUDDER].max() == pytest.approx(hi, abs=0)  # reached, never passed
    assert (seq[:, RUDDER] <= hi).all()
    # against the continuous limited servo, sampled every half step (fine Euler)
    x = v = 0.0
    c = -15 * DEG
    h = 1e-5
    ref = [0.0]
    for _ in range(2 * n):
        for _ in range(round(DT / 2 / h)):
            a = WN * WN * (c - x) - 2.0 * ZETA * WN * v
            v = min(max(v + h * a, -RATE), RATE)
            x += h * v
        ref.append(x)
    np.testing.assert_allclose(seq[:, ELEVON_L], ref, atol=0.01 * 15 * DEG)


def test_stuck_surface_is_held_at_every_stage() -> None:
    act = Actuators(CFG, DT)
    for _ in range(50):  # settled at 5 deg
        act.step_stages(np.array([5 * DEG, 5 * DEG, 5 * DEG, 5 * DEG]))
    where = act.stick("elevon_right")
    st = act.step_stages(np.array([-10 * DEG, -10 * DEG, -10 * DEG, 0.0]))
    assert (st[:, ELEVON_R] == where).all() and act.rate[ELEVON_R] == 0.0
    assert st[2, ELEVON_L] < st[1, ELEVON_L] < st[0, ELEVON_L]  # the others move within it


def test_instant_servo_is_at_the_command_over_the_whole_step() -> None:
    from dataclasses import replace

    act = Actuators(replace(CFG, mode="instant"), DT)
    st = act.step_stages(np.array([3 * DEG, 40 * DEG, -2 * DEG, 0.0]))
    for row in st:
        np.testing.assert_array_equal(row, [3 * DEG, CFG.elevon_limit_rad, -2 * DEG, 0.0])


# --------------------------------------------------------------------------- engine


@pytest.mark.parametrize("dt", [0.01, 0.1])
def test_engine_within_the_step_is_the_first_order_lag(dt) -> None:
    p = engine_params(AF.engine)
    tau = AF.engine.time_constant_s
    rho = isa(5000.0)[2]
    target = 0.6 * max_thrust(rho, p)  # the steady map (tests/sim/test_engine.py)
    T = 300.0
    out = np.empty(3)
    for k in range(round(2.0 / dt)):
        end = engine_stages(T, 0.6, rho, dt, p, out)
        assert end == engine_step(T, 0.6, rho, dt, p) == out[2]  # bit for bit
        t = k * dt + np.array([0.0, dt / 2, dt])
        np.testing.assert_allclose(out, target + (300.0 - target) * np.exp(-t / tau),
                                   rtol=1e-11)
        T = end


def test_stages_see_their_own_surfaces_and_thrust() -> None:
    # stage loads: the engine's X at [t, mid, mid, end] is the lag's; stage 1's aero
    # loads are the start-of-step surfaces' at the start state
    sim = Simulator(AF, dt=DT, actuator_mode="realistic")
    sim.reset()
    tr = sim.default_trim()
    x0 = sim.x
    T0 = sim.thrust
    u = np.asarray(tr.u0, float).copy()
    u[ELEVON_L] += 2 * DEG
    u[4] = 0.9
    sim.step(u)
    tau = AF.engine.time_constant_s
    target = 0.9 * sim.plant.max_thrust(-x0[2])
    lag = target + (T0 - target) * np.exp(-np.array([0, 0.5, 0.5, 1.0]) * DT / tau)
    np.testing.assert_allclose(sim.stage_loads[:, LD_ENGINE][:, 0], lag, rtol=1e-12)
    assert sim.thrust == pytest.approx(lag[3], rel=1e-14)
    fm, _, _ = sim.plant.loads(x0, np.asarray(tr.u0[:4], float), T0)
    np.testing.assert_allclose(sim.stage_loads[0, LD_AERO], fm[:6] - sim.stage_loads[0,
                               LD_ENGINE], rtol=1e-12, atol=1e-9)
    # the elevon moved within the step: stage 4's pitching moment differs from stage 2's,
    # and stage 2's from stage 1's
    m = sim.stage_loads[:, LD_AERO][:, 4]
    assert abs(m[1] - m[0]) > 1.0 and abs(m[3] - m[1]) > 1.0


# --------------------------------------------------------------------------- linear plant


def _sim_jacobian(sim: Simulator, z0: np.ndarray, u0: np.ndarray, hz, hu):
    """Central-difference Jacobian of one Simulator.step in z = [x12, (pos, rate) x 4, T]."""
    act = sim._actuators  # the servo rates are not a reset argument

    def step(z, u):
        sim.reset(x0=z[:12], u0=np.r_[z[12:20:2], u[4]], thrust0=z[20])
        act._rate[:] = z[13:20:2]
        nav = sim.step(u)
        return np.r_[nav[NAV_X], np.c_[sim.surfaces, act.rate].ravel(), sim.thrust]

    def central(f, v0, h):
        cols = []
        for j in range(v0.size):
            vp, vm = v0.copy(), v0.copy()
            vp[j] += h[j]
            vm[j] -= h[j]
            cols.append((f(vp) - f(vm)) / (2 * h[j]))
        return np.column_stack(cols)

    Ad = central(lambda z: step(z, u0), z0, hz)
    Bd = central(lambda u: step(z0, u), u0, hu)
    return Ad, Bd


def _continuous(sim: Simulator, z0: np.ndarray, u0: np.ndarray, hz, hu):
    """Continuous coupled plant ``z' = f(z, u)`` (rigid body, linear servos, thrust lag)."""
    pl = sim.plant
    tau = AF.engine.time_constant_s

    def f(z, u):
        x, pos, vel, T = z[:12], z[12:20:2], z[13:20:2], z[20]
        xd = pl.derivatives(x, pos, T)[0]
        acc = WN * WN * (u[:4] - pos) - 2 * ZETA * WN * vel
        Td = (u[4] * pl.max_thrust(-x[2]) - T) / tau
        return np.r_[xd, np.c_[vel, acc].ravel(), Td]

    def central(g, v0, h):
        return np.column_stack([(g(v0 + e) - g(v0 - e)) / (2 * hj)
                                for e, hj in zip(np.diag(h), h, strict=True)])

    return central(lambda z: f(z, u0), z0, hz), central(lambda u: f(z0, u), u0, hu)


def _jacobian_errors(dt: float) -> dict:
    """Relative errors of the step's Jacobian against the ZOH of the continuous plant."""
    sim = Simulator(AF, dt=dt, actuator_mode="realistic")
    tr = sim.default_trim()
    x0 = np.asarray(tr.x0, float)
    s0 = np.asarray(tr.u0[:4], float)
    z0 = np.r_[x0, np.c_[s0, np.zeros(4)].ravel(), tr.thrust]
    u0 = np.asarray(tr.u0, float)
    hz = np.r_[[0.1] * 3, [1e-3] * 3, [1e-5] * 3, [1e-5] * 3, [1e-5, 1e-4] * 4, 1.0]
    hu = np.r_[[1e-5] * 4, 1e-4]
    Ad, Bd = _sim_jacobian(sim, z0, u0, hz, hu)
    Ac, Bc = _continuous(sim, z0, u0, hz, hu)
    n, m = Ac.shape[0], Bc.shape[1]
    M = np.zeros((n + m, n + m))
    M[:n, :n], M[:n, n:] = Ac, Bc
    E = expm(M * dt)
    Az, Bz = E[:n, :n], E[:n, n:]
    # the simulator's previous step: servos and engine first, their end values held
    # over an RK4 step of the rigid body (margins' "sim-step" plant): what this
    # test tells the coupled step from
    A12 = Ac[:12, :12]
    Bin = Ac[:12, 12:]
    hA = dt * A12
    Id = np.eye(12)
    Phi = Id + hA @ (Id + hA / 2 @ (Id + hA / 3 @ (Id + hA / 4)))
    Gam = dt * (Id + hA / 2 @ (Id + hA / 3 @ (Id + hA / 4)))
    Aold, Bold = Az.copy(), Bz.copy()
    Aold[:12, :12] = Phi
    Aold[:12, 12:] = Gam @ Bin @ Az[12:, 12:]
    Bold[:12] = Gam @ Bin @ Bz[12:]
    # the flap sits at its 0 deg stop in this trim: its columns and rows are not linear
    lin = [i for i in range(12, n) if i not in (18, 19)]
    keep_u = [RUDDER, ELEVON_L, ELEVON_R, 4]
    # the rigid body's response to the servo states, the thrust and the commands, per
    # column, against the column's own size in the continuous plant's ZOH
    blocks = {"servo/thrust columns": (Ad[:12][:, lin], Az[:12][:, lin], Aold[:12][:, lin]),
              "command columns": (Bd[:12][:, keep_u], Bz[:12][:, keep_u],
                                  Bold[:12][:, keep_u])}
    out = {}
    for name, (sim_b, zoh_b, old_b) in blocks.items():
        scale = np.abs(zoh_b).max(axis=0)
        out[name] = ((np.abs(sim_b - zoh_b).max(axis=0) / scale).max(),
                     (np.abs(old_b - zoh_b).max(axis=0) / scale).max())
    out["rigid body"] = np.abs(Ad[:12, :12] - Az[:12, :12]).max() / np.abs(Az[:12, :12]).max()
    sv = [i for i in range(12, 18)]
    out["servos"] = max(np.abs(Ad[sv][:, sv] - Az[sv][:, sv]).max(),
                        np.abs(Bd[sv][:, :3] - Bz[sv][:, :3]).max())
    out["engine"] = (Ad[20, 20] / Az[20, 20] - 1.0, Bd[20, 4] / Bz[20, 4] - 1.0)
    return out


def test_linearised_step_is_the_zoh_of_the_continuous_coupled_plant() -> None:
    e1 = _jacobian_errors(DT)
    e2 = _jacobian_errors(DT / 2)
    for name in ("servo/thrust columns", "command columns"):
        (err, err_old), (err2, _) = e1[name], e2[name]
        print(f"{name}: relative error {err:.2e} at dt, {err2:.2e} at dt/2 "
              f"(the end-held step: {err_old:.2e})")
        # what is left is RK4's truncation on the servos' fast motion (wn dt = 0.4)
        assert err < 1e-2 and err_old > 100 * err, name
        assert err2 < err / 3.5, name  # and it goes as dt^2 or faster: no first-order term
    assert e1["rigid body"] < 5e-5  # RK4 on the short period (dW/dQ 1.1e-5)
    assert e1["servos"] < 1e-9  # the servos' own ZOH is exact
    assert abs(e1["engine"][0]) < 1e-9 and abs(e1["engine"][1]) < 1e-6


def test_coupled_step_converges_at_fourth_order() -> None:
    # elevon step from trim (small: the servos stay linear), open loop for 0.2 s;
    # the reference is the simulator at an eighth of the step
    def fly(dt: float) -> np.ndarray:
        sim = Simulator(AF, dt=dt, actuator_mode="realistic")
        sim.reset()
        u = np.asarray(sim.default_trim().u0, float).copy()
        u[ELEVON_L] += 0.5 * DEG
        u[ELEVON_R] += 0.5 * DEG
        u[4] += 0.05
        for _ in range(round(0.2 / dt)):
            sim.step(u)
        return sim.x

    ref = fly(DT / 8)
    e1 = np.abs(fly(DT) - ref)[3:12]
    e2 = np.abs(fly(DT / 2) - ref)[3:12]
    ratio = e1.max() / e2.max()
    print(f"error at dt {e1.max():.3e}, at dt/2 {e2.max():.3e}: ratio {ratio:.1f}")
    # 4th order would be 16 (11 here: wn dt = 0.4 is not yet asymptotic); a step that
    # holds the end-of-step surfaces over the step is first order in the lag: ~2
    assert ratio > 8.0


def test_any_command_array_flies_the_same_step() -> None:
    # the one compiled step takes a C-contiguous float64 command; others are converted
    sims = [Simulator(AF, dt=DT) for _ in range(4)]
    u = np.asarray(sims[0].default_trim().u0, float) + [0.0, DEG, -DEG, 0.0, 0.1]
    wide = np.zeros((5, 2))
    wide[:, 0] = u  # a strided column
    cmds = [u, list(u), wide[:, 0], u.astype(np.float32).astype(np.float64)]
    navs = []
    for sim, c in zip(sims, cmds, strict=True):
        sim.reset()
        for _ in range(20):
            sim.step(c)
        navs.append(sim.nav.copy())
    np.testing.assert_array_equal(navs[1], navs[0])
    np.testing.assert_array_equal(navs[2], navs[0])
    sims[3].reset()
    for _ in range(20):
        sims[3].step(u.astype(np.float32))
    np.testing.assert_array_equal(sims[3].nav, navs[3])
