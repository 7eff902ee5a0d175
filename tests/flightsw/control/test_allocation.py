"""Control allocation: limits never exceeded, unmet demand right, priorities, thesis (5.16)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.optimize import lsq_linear

from flightsw.control.allocation import (
    STATUS_OK,
    STATUS_REJECTED,
    STATUS_UNMET,
    ConstrainedAllocator,
    PseudoInverseAllocator,
    load_allocation_config,
)
from src_common.config import ConfigError, load_airframe
from tests.thesis_data import B513, B513_DEG

DEG = math.pi / 180.0


# (5.16) as the PDF text prints it: magnitudes only (signs lost), rows rudder,
# left, right, throttle; columns X Y Z L M N.
B516_ABS = np.array([
    [0.0, 0.0, 0.0, 9.7656e-4, 0.0, 1.5625e-2],
    [6.1035e-5, 9.7656e-4, 3.9063e-3, 7.0801e-3, 9.7656e-4, 1.4648e-3],
    [6.1035e-5, 9.7656e-4, 3.9063e-3, 7.0801e-3, 9.7656e-4, 1.4648e-3],
    [2.4414e-4, 0.0, 1.9531e-3, 0.0, 1.9531e-3, 0.0],
])


@pytest.fixture(scope="module")
def cfg():
    return load_allocation_config()


def flat(cfg):
    """The same config with every axis in one priority level (plain WLS)."""
    return dataclasses.replace(cfg, priorities=(tuple(range(cfg.n_axes)),))


def wide(cfg):
    """Limits far beyond any demand used (no constraint active)."""
    n = cfg.n_inputs
    return dataclasses.replace(cfg, pos_min=np.full(n, -1e6), pos_max=np.full(n, 1e6),
                               rate=np.full(n, 1e9))


def random_B(rng):
    B = B513 * rng.uniform(0.5, 1.5, size=B513.shape)
    return B


# --------------------------------------------------------------------------- config


def test_config_limits_match_airframe(cfg):
    """Allocator limits are never wider than the actuators of the default airframe."""
    act = load_airframe("default").actuators
    for i, name in enumerate(cfg.inputs):
        if name == "throttle":
            assert 0.0 <= cfg.pos_min[i] <= cfg.pos_max[i] <= 1.0
            continue
        lim = act.rudder_limit_rad if name == "rudder" else act.elevon_limit_rad
        assert cfg.pos_max[i] <= lim + 1e-12 and cfg.pos_min[i] >= -lim - 1e-12
        assert cfg.rate[i] <= act.rate_limit_rad_s + 1e-12


@pytest.mark.parametrize("patch, key", [
    (("limits:\n  rudder:       {min_deg: -20.0, max_deg: 20.0, rate_deg_s: 120.0}",
      "limits:\n  rudder:       {min_deg: -20.0, max_deg: 20.0, rate_deg_s: -1.0}"),
     "limits.rudder.rate_deg_s"),
    (("  - [Y]", "  - [Q]"), "priorities[2]"),
    (("  - [Y]", "  - [Y, M]"), "priorities[2]"),
    (("regularization: 1.0e-6", "regularization: 0.0"), "weights.regularization"),
    (("inputs: [rudder,", "inputs: [aileron,"), "inputs"),
])
def test_config_errors_name_the_key(tmp_path, patch, key):
    from src_common.config import config_dir
    text = (config_dir() / "control" / "allocation.yaml").read_text()
    assert patch[0] in text
    p = tmp_path / "bad.yaml"
    p.write_text(text.replace(patch[0], patch[1]))
    with pytest.raises(ConfigError) as exc:
        load_allocation_config(p)
    assert exc.value.key == key and str(p) in str(exc.value)


def test_wrong_B_shape_rejected(cfg):
    with pytest.raises(ValueError):
        ConstrainedAllocator(np.zeros((6, 5)), cfg)


# --------------------------------------------------------------------------- limits (property)


@pytest.mark.parametrize("seed", range(12))
@pytest.mark.parametrize("kind", ["wls", "pinv"])
@pytest.mark.parametrize("space", ["virtual", "actuator"])
def test_never_beyond_position_or_rate_limit(cfg, seed, kind, space):
    rng = np.random.default_rng(seed)
    cls = ConstrainedAllocator if kind == "wls" else PseudoInverseAllocator
    alloc = cls(random_B(rng), cfg, demand_space=space)
    u = np.clip(rng.normal(0, 0.2, cfg.n_inputs), cfg.pos_min, cfg.pos_max)
    bad = [np.nan, np.inf, -np.inf]
    for _ in range(150):
        dt = float(rng.choice([0.0, 1e-3, 0.01, 0.02, 0.1, 1.0]))
        size = cfg.n_axes if space == "virtual" else cfg.n_inputs
        scale = 10.0 ** rng.uniform(-2, 6) if space == "virtual" else 10.0 ** rng.uniform(-3, 1)
        d = rng.normal(0.0, scale, size)
        if rng.random() < 0.1:
            d[rng.integers(size)] = rng.choice(bad)
        if rng.random() < 0.05:
            alloc.set_effectiveness(random_B(rng))
        res = alloc.allocate(d, u, dt)
        lo = np.maximum(cfg.pos_min, u - cfg.rate * dt)
        hi = np.minimum(cfg.pos_max, u + cfg.rate * dt)
        assert np.all(res.u >= lo) and np.all(res.u <= hi), (res.u, lo, hi)
        assert np.all(res.u >= cfg.pos_min) and np.all(res.u <= cfg.pos_max)
        assert np.all(np.isfinite(res.u))
        if not np.all(np.isfinite(d)):
            assert res.rejected and res.status == STATUS_REJECTED
            np.testing.assert_array_equal(res.u, u)  # u was inside the box: held exactly
        u = res.u.copy()


def test_non_finite_u_prev_and_dt_hold_last_command(cfg):
    alloc = ConstrainedAllocator(B513, cfg)
    first = alloc.allocate(np.array([0, 0, -500.0, 100, 50, 0]), np.zeros(4), 0.02).u.copy()
    res = alloc.allocate(np.array([0, 0, -500.0, 100, 50, 0]), np.full(4, np.nan), 0.02)
    assert np.all(np.isfinite(res.u))
    assert np.all(np.abs(res.u - first) <= cfg.rate * 0.02 + 1e-15)
    res = alloc.allocate(np.zeros(6), first, float("nan"))
    assert res.rejected
    np.testing.assert_array_equal(res.u, first)


# --------------------------------------------------------------------------- known answers


def test_feasible_demand_zero_unmet(cfg):
    alloc = ConstrainedAllocator(B513, cfg)
    u_true = np.array([3.0 * DEG, 5.0 * DEG, -2.0 * DEG, 0.4])
    tau = B513 @ u_true  # in the range of B, inside the limits
    res = alloc.allocate(tau, u_true, 1.0)
    np.testing.assert_allclose(res.unmet, 0.0, atol=1e-4 * np.abs(tau).max())
    np.testing.assert_allclose(res.u, u_true, atol=1e-6)
    assert res.status == STATUS_OK and not res.saturated.any()


def test_beyond_roll_authority_gives_analytic_remainder(cfg):
    """Roll demand past full differential elevon: worked out by hand from (5.13).

    Level 1 (M, L): elevons at +-20 deg (no net M), L = 2 * 71.751 * 20.
    Level 2 (X, Z, N): the elevons' adverse yaw -2 * 8.3345 * 20 is cancelled
    by the rudder, dr = -333.38 / 178.57 deg. Level 3 (Y): nothing left; the
    rudder's side force 166.41 dr is unmet.
    """
    alloc = ConstrainedAllocator(B513, cfg)
    L_demand = 4000.0
    res = alloc.allocate(np.array([0, 0, 0, L_demand, 0, 0]), np.zeros(4), 1.0)
    L_max = 2 * 71.751 * 20.0
    dr_deg = -(2 * 8.3345 * 20.0) / 178.57
    expected = np.array([0.0, -166.41 * dr_deg, 0.0, L_demand - L_max, 0.0, 0.0])
    np.testing.assert_allclose(res.unmet, expected, atol=2e-2)
    np.testing.assert_allclose(res.u[:3] / DEG, [dr_deg, 20.0, -20.0], atol=1e-5)
    assert res.status == STATUS_UNMET
    assert list(res.saturated) == [False, True, True, False]
    assert not res.rate_limited.any()
    # the same demand in one small tick: rate limits bind instead
    alloc2 = ConstrainedAllocator(B513, cfg)
    res = alloc2.allocate(np.array([0, 0, 0, L_demand, 0, 0]), np.zeros(4), 0.01)
    np.testing.assert_allclose(res.u[1:3] / DEG, [1.2, -1.2], atol=1e-12)
    assert res.rate_limited[1] and res.rate_limited[2]


def test_unconstrained_equals_weighted_pseudo_inverse(cfg):
    c = wide(flat(cfg))
    alloc = ConstrainedAllocator(B513, c)
    rng = np.random.default_rng(1)
    W = np.diag(c.axis_weight)
    Wu2 = np.diag(c.input_weight**2)
    for _ in range(20):
        tau = rng.normal(0, 1000, 6)
        res = alloc.allocate(tau, np.zeros(4), 1.0)
        # closed form of the regularised problem
        H = B513.T @ W @ W @ B513 + c.regularization * Wu2
        u_exact = np.linalg.solve(H, B513.T @ W @ W @ tau)
        np.testing.assert_allclose(res.u, u_exact, rtol=1e-9, atol=1e-12)
        # and, eps -> 0, the weighted pseudo-inverse
        u_wpinv = np.linalg.pinv(W @ B513) @ W @ tau
        np.testing.assert_allclose(res.u, u_wpinv, rtol=1e-4, atol=1e-6 * np.abs(u_wpinv).max())
        assert res.iterations == 1 and not res.saturated.any()


@pytest.mark.parametrize("seed", range(10))
def test_matches_lsq_linear_with_active_constraints(cfg, seed):
    """Single level: box-constrained WLS equals scipy's bounded least squares."""
    c = flat(cfg)
    rng = np.random.default_rng(100 + seed)
    B = random_B(rng)
    alloc = ConstrainedAllocator(B, c)
    W = c.axis_weight
    se = math.sqrt(c.regularization)
    A = np.vstack([W[:, None] * B, se * np.diag(c.input_weight)])
    u = np.zeros(4)
    for _ in range(10):
        tau = rng.normal(0, 10.0 ** rng.uniform(2, 4.5), 6)
        dt = float(rng.choice([0.02, 0.1, 1.0]))
        res = alloc.allocate(tau, u, dt)
        b = np.concatenate([W * tau, se * c.input_weight * c.u_pref])
        ref = lsq_linear(A, b, bounds=(res.lo, res.hi + 1e-300), method="bvls", tol=1e-14)
        cost = np.sum((A @ res.u - b) ** 2)
        cost_ref = np.sum((A @ ref.x - b) ** 2)
        assert cost <= cost_ref * (1 + 1e-9) + 1e-15
        np.testing.assert_allclose(res.u, ref.x, atol=1e-6 * (res.hi - res.lo).max() + 1e-12)
        u = res.u.copy()


@pytest.mark.parametrize("seed", range(10))
def test_priority_order_respected_when_saturating(cfg, seed):
    """Level 1 (M, L) gets the best it can have, whatever levels 2 and 3 want."""
    rng = np.random.default_rng(200 + seed)
    B = random_B(rng)
    alloc = ConstrainedAllocator(B, cfg)
    flat_alloc = ConstrainedAllocator(B, flat(cfg))
    lvl1 = list(cfg.priorities[0])
    W1 = cfg.axis_weight[lvl1]
    for _ in range(5):
        tau = rng.normal(0, 6000, 6)  # well past authority on most axes
        res = alloc.allocate(tau, np.zeros(4), 1.0)
        # best achievable on level 1 alone, by an independent solver
        ref = lsq_linear(W1[:, None] * B[lvl1], W1 * tau[lvl1], bounds=(res.lo, res.hi),
                         method="bvls", tol=1e-14)
        best = np.linalg.norm(W1 * (B[lvl1] @ ref.x - tau[lvl1]))
        got = np.linalg.norm(W1 * res.unmet[lvl1])
        assert got <= best + 1e-3 * (1 + best), (got, best)
        # the flat WLS trades level 1 away for the rest; priority never does worse
        fl = flat_alloc.allocate(tau, np.zeros(4), 1.0)
        assert got <= np.linalg.norm(W1 * fl.unmet[lvl1]) + 1e-3


def test_actuator_space_passes_feasible_du_and_limits_the_rest(cfg):
    alloc = ConstrainedAllocator(B513, cfg, demand_space="actuator")
    u0 = np.array([0.0, -1.0 * DEG, -1.0 * DEG, 0.45])
    alloc.set_operating_point(u0)
    du = np.array([1.0 * DEG, 2.0 * DEG, -1.0 * DEG, 0.05])
    res = alloc.allocate(du, u0, 1.0)
    np.testing.assert_allclose(res.u, u0 + du, atol=1e-9)
    np.testing.assert_allclose(res.unmet, 0.0, atol=1e-6)
    np.testing.assert_allclose(res.tau, B513 @ du)
    # a du past the elevon limit: the pitch moment it asked for is kept by
    # re-distributing onto the throttle (priority M first), not simply clipped
    du = np.array([0.0, -25.0 * DEG, -25.0 * DEG, 0.0])
    res = alloc.allocate(du, u0, 1.0)
    clip = PseudoInverseAllocator(B513, cfg, demand_space="actuator")
    clip.set_operating_point(u0)
    rc = clip.allocate(du, u0, 1.0)
    M = cfg.axes.index("M")
    assert abs(res.unmet[M]) < abs(rc.unmet[M])
    assert res.saturated[1] and res.saturated[2]


# --------------------------------------------------------------------------- thesis (5.16)


def test_pinv_of_513_against_516():
    """Our pinv of the transcribed (5.13) against the thesis' printed (5.16).

    The dominant entries agree within 3 %: the elevons' roll column
    (7.0801e-3 printed, 6.925e-3 ours) and the throttle's X entry (2.4414e-4
    printed, 2.491e-4 ours). The thesis' other entries are exact powers of two
    or small multiples of 2^-12 (9.7656e-4 = 2^-10, 1.5625e-2 = 2^-6, ...): a
    rounded or badly conditioned computation, not reproducible from (5.13) as
    printed (e.g. its rudder row has no Y entry although only the rudder
    makes side force). Reported, not asserted.
    """
    P = np.linalg.pinv(B513_DEG)
    assert np.linalg.matrix_rank(B513_DEG) == 4  # (5.7): rank 4, six demands
    np.testing.assert_allclose(P @ B513_DEG, np.eye(4), atol=1e-12)
    L, X = 3, 0
    for row in (1, 2):
        assert abs(abs(P[row, L]) - B516_ABS[row, L]) / B516_ABS[row, L] < 0.03
    assert abs(abs(P[3, X]) - B516_ABS[3, X]) / B516_ABS[3, X] < 0.03
    # the left and right elevon rows have the same magnitudes, as printed
    np.testing.assert_allclose(np.abs(P[1]), np.abs(P[2]), rtol=1e-9, atol=1e-18)


def test_pseudo_inverse_allocator_is_thesis_pinv_then_clip(cfg):
    alloc = PseudoInverseAllocator(B513, wide(cfg))
    tau = np.array([500.0, 100, -1000, 300, 200, -50])
    res = alloc.allocate(tau, np.zeros(4), 1.0)
    np.testing.assert_allclose(res.u, np.linalg.pinv(B513) @ tau, rtol=1e-12)
    np.testing.assert_allclose(res.unmet, tau - B513 @ res.u, atol=1e-9)
    # with the real limits: clipped, and what clipping loses is reported
    alloc = PseudoInverseAllocator(B513, cfg)
    big = np.array([0, 0, 0, 4000.0, 0, 0])
    res = alloc.allocate(big, np.zeros(4), 1.0)
    raw = np.linalg.pinv(B513) @ big
    np.testing.assert_allclose(res.u, np.clip(raw, cfg.pos_min, cfg.pos_max))
    np.testing.assert_allclose(res.unmet, big - B513 @ res.u, atol=1e-9)
    assert res.saturated[1] and res.saturated[2] and res.status == STATUS_UNMET



# --------------------------------------------------------------------------- flap as secondary


@pytest.fixture(scope="module")
def cfg5():
    return load_allocation_config(variant="flap-secondary")


def test_flap_variant_config_is_the_elevons_effective_range(cfg5):
    from sim.aero.buildup import default_table_path

    act = load_airframe("default").actuators
    # the actuator order of every interface (src_common.state.ACT_NAMES)
    assert cfg5.inputs == ("rudder", "elevon_left", "elevon_right", "flap", "throttle")
    f = cfg5.inputs.index("flap")
    assert cfg5.pos_min[f] == pytest.approx(act.flap_min_rad)
    assert cfg5.pos_max[f] == pytest.approx(act.flap_max_rad)
    assert cfg5.rate[f] <= act.rate_limit_rad_s + 1e-12
    assert cfg5.priorities[0] == (cfg5.axes.index("M"),)  # pitch strictly first
    # the elevons stop where DATCOM's symmetric-elevon moment does: its deck
    # ends at -15 deg nose-up, and 15 -> 20 deg adds under 3 % nose-down
    with np.load(default_table_path()) as z:
        grid = z["sym_defl_deg"]
        dcm = z["sym_elevon"][:, :, :, list(z["sym_names"]).index("dCM")]
    e = cfg5.inputs.index("elevon_left")
    assert cfg5.pos_min[e] / DEG == pytest.approx(grid.min())
    i15 = int(np.flatnonzero(np.isclose(grid, cfg5.pos_max[e] / DEG))[0])
    assert np.all(np.abs(dcm[-1] - dcm[i15]) < 0.03 * np.abs(dcm[i15]))


def test_unknown_variant_names_the_key():
    with pytest.raises(ConfigError) as exc:
        load_allocation_config(variant="no-such")
    assert exc.value.key == "variants.no-such"


# a flap column, per degree: 1.6 times the symmetric elevon's pitch moment for
# half its lift per moment (the real split flap gives about a third) and some drag
FLAP_DEG = np.array([-10.0, 0.0, -226.4, 0.0, -1.6 * 2 * 114.26, 0.0])


#: the five inputs' positions in the allocator's vectors, by name
RUD, EL, ER, FLAP, THR = 0, 1, 2, 3, 4
#: per-degree surfaces, per-unit throttle (to write vectors in degrees)
PER_DEG = np.array([DEG, DEG, DEG, DEG, 1.0])


def _v5(rudder=0.0, elevon_left=0.0, elevon_right=0.0, flap=0.0, throttle=0.0):
    return np.array([rudder, elevon_left, elevon_right, flap, throttle])


def test_flap_test_vectors_are_in_the_configs_order(cfg5):
    assert [cfg5.inputs.index(n) for n in ("rudder", "elevon_left", "elevon_right", "flap",
                                           "throttle")] == [RUD, EL, ER, FLAP, THR]


def test_inputs_out_of_the_actuator_order_name_the_key(tmp_path):
    from src_common.config import config_dir
    text = (config_dir() / "control" / "allocation.yaml").read_text()
    old = "inputs: [rudder, elevon_left, elevon_right, flap, throttle]"
    assert old in text
    p = tmp_path / "bad.yaml"
    p.write_text(text.replace(old, "inputs: [rudder, elevon_left, elevon_right, throttle, flap]"))
    with pytest.raises(ConfigError) as exc:
        load_allocation_config(p, variant="flap-secondary")
    assert exc.value.key == "variants.flap-secondary.inputs" and str(p) in str(exc.value)
    assert "rudder, elevon_left, elevon_right, flap, throttle" in str(exc.value)


def _flap_alloc(cfg5):
    """(5.13) with the flap column above; the throttle's pitch moment set to zero
    so that the axial force is the throttle's alone (hand-solvable answers)."""
    B5 = np.zeros((6, 5))
    B5[:, [RUD, EL, ER, THR]] = B513  # (5.13)'s columns: rudder, eL, eR, throttle
    B5[:, FLAP] = FLAP_DEG / DEG
    B5[4, THR] = 0.0
    alloc = ConstrainedAllocator(B5, cfg5, demand_space="actuator")
    u0 = _v5(throttle=0.45, flap=5.0 * DEG)  # flap trimmed at 5 deg
    alloc.set_operating_point(u0)
    return alloc, B5, u0


def test_flap_stays_at_trim_while_the_elevons_suffice(cfg5):
    alloc, B5, u0 = _flap_alloc(cfg5)
    du = _v5(1.0 * DEG, -8.0 * DEG, -6.0 * DEG, throttle=0.02)
    res = alloc.allocate(du, u0, 1.0)
    np.testing.assert_allclose(res.u, u0 + du, atol=1e-9)
    np.testing.assert_allclose(res.unmet, 0.0, atol=1e-6)
    assert res.status == STATUS_OK


def _beyond(virtual_deg, elevon_deg, up=None, dt=1.0):
    """Hand solution when the elevons stop at ``elevon_deg``: the flap gives the
    rest of the pitch moment, the throttle the rest of the axial force, and the
    lift the flap cannot match is unmet (elevons can only move inward, which
    needs more flap and loses more lift: they stay at their stop)."""
    dM = 2 * 114.26 * (virtual_deg - elevon_deg)  # per deg of the LQ's elevon, N m
    df = dM / (1.6 * 2 * 114.26)  # flap deg from trim
    dX = -2 * 7.4026 * (virtual_deg - elevon_deg) + 10.0 * df
    dZ = -2 * 141.53 * (virtual_deg - elevon_deg) + 226.4 * df
    return df, dX / 4000.0, dZ


def test_flap_delivers_the_pitch_beyond_the_elevons_exactly(cfg5):
    # virtual symmetric elevon -21 deg: elevons at their -15 deg end, the flap
    # gives the other -6 deg of elevon: df = -6 / 1.6 = -3.75 deg (5 -> 1.25)
    alloc, B5, u0 = _flap_alloc(cfg5)
    du = _v5(elevon_left=-21.0 * DEG, elevon_right=-21.0 * DEG)
    res = alloc.allocate(du, u0, 1.0)
    df, dthr, z_unmet = _beyond(-21.0, -15.0)
    assert df == pytest.approx(-3.75)
    np.testing.assert_allclose(res.u / PER_DEG, _v5(0.0, -15.0, -15.0, flap=5.0 + df,
                                                    throttle=0.45 + dthr), atol=1e-5)
    ax = cfg5.axes
    expected = np.zeros(6)
    expected[ax.index("Z")] = z_unmet
    np.testing.assert_allclose(res.unmet, expected, atol=1e-2)
    # the same from elevons at -10 deg in one 10 ms tick: they are rate-limited
    # to -11.2 deg and the flap (also 1.2 deg per tick) takes the -1.8 deg left
    alloc, B5, u0 = _flap_alloc(cfg5)
    up = u0.copy()
    up[[EL, ER]] = -10.0 * DEG
    du = _v5(elevon_left=-13.0 * DEG, elevon_right=-13.0 * DEG)
    res = alloc.allocate(du, up, 0.01)
    df, dthr, z_unmet = _beyond(-13.0, -11.2)
    np.testing.assert_allclose(res.u[[EL, ER]] / DEG, [-11.2, -11.2], atol=1e-9)
    np.testing.assert_allclose(res.u[FLAP] / DEG, 5.0 + df, atol=1e-5)
    np.testing.assert_allclose(res.unmet[ax.index("M")], 0.0, atol=1e-2)
    assert res.rate_limited[EL] and res.rate_limited[ER] and not res.saturated[FLAP]


def test_beyond_elevons_and_flap_the_unmet_pitch_is_the_remainder(cfg5):
    # virtual -25 deg: elevons -15, flap to its 0 deg stop (-5 deg, worth -8 deg
    # of elevon): 2 deg of symmetric elevon's pitch moment is unmet
    alloc, B5, u0 = _flap_alloc(cfg5)
    du = _v5(elevon_left=-25.0 * DEG, elevon_right=-25.0 * DEG)
    res = alloc.allocate(du, u0, 1.0)
    np.testing.assert_allclose(res.u[[EL, ER, FLAP]] / DEG, [-15.0, -15.0, 0.0], atol=1e-6)
    M = cfg5.axes.index("M")
    assert res.unmet[M] == pytest.approx(2 * 114.26 * 2.0, abs=1e-3)
    assert res.status == STATUS_UNMET and res.saturated[FLAP]


def test_allocate_effect_is_the_actuator_solve_with_its_parts_given(cfg5):
    # allocate(du) prefers u0 + du and allocates B du; given those two
    # explicitly, allocate_effect must return the same command, limits and all
    a1, B5, u0 = _flap_alloc(cfg5)
    a2, _, _ = _flap_alloc(cfg5)
    for du_deg in (_v5(1.0, -8.0, -6.0, throttle=0.02), _v5(0.0, -21.0, -21.0),
                   _v5(5.0, 30.0, -30.0, throttle=0.6)):
        du = du_deg * PER_DEG
        r1 = a1.allocate(du, u0, 0.05)
        r2 = a2.allocate_effect(B5 @ du, u0 + du, u0, 0.05)
        np.testing.assert_allclose(r2.u, r1.u, atol=1e-12)
        np.testing.assert_allclose(r2.unmet, r1.unmet, atol=1e-9)
    r = a2.allocate_effect(B5 @ du, np.full(5, np.nan), u0, 0.05)
    assert r.status == STATUS_REJECTED
