"""Gain schedule of our architecture: stable everywhere, smooth between points."""

import numpy as np
import pytest

from flightsw.control.lq import actuator_design_model, zoh
from flightsw.control.schedule import build_schedule, design_point
from flightsw.control.weights import load_weights
from src_common.config import load_airframe

DT = 0.01
# The jet envelope where level trim leaves elevon margin: below about Mach 0.4
# at 5000 m the trim elevon passes 15 deg, where DATCOM's elevon lift curve
# flattens (15 -> 20 deg adds almost nothing) and the LQ gains blow up.
ALTS = [1000.0, 3000.0, 5000.0]
MACHS = [0.40, 0.45, 0.50]


@pytest.fixture(scope="module")
def sched():
    af = load_airframe("default")
    return af, build_schedule(af, "lq-alloc", load_weights("ours"), ALTS, MACHS, DT)


def test_closed_loop_stable_at_every_schedule_point(sched):
    # the sampled-data loop: |z| < 1 for A_d - B_d K at each (alt, Mach)
    _, s = sched
    assert s.max_cl_real.shape == (3, 3)
    assert np.all(s.max_cl_real < 0), s.max_cl_real


def test_open_loop_is_unstable_so_the_test_means_something(sched):
    af, s = sched
    _, _, lin, _ = design_point(af, "lq-alloc", load_weights("ours"), 5000.0, 0.45, DT)
    assert np.max(lin.eigenvalues.real) > 5.0  # the short period's unstable root


def test_interpolated_gains_stabilise_between_points(sched):
    # design at off-grid conditions, fly them with the interpolated gain
    af, s = sched
    w = load_weights("ours")
    K = np.zeros_like(s.K[0, 0])
    x, u, t6, b = np.zeros(12), np.zeros(5), np.zeros(6), np.zeros((6, 4))
    for alt, mach in [(2000.0, 0.425), (4000.0, 0.475), (5000.0, 0.437)]:
        s.lookup(alt, mach, K, x, u, t6, b)
        _, _, lin, _ = design_point(af, "lq-alloc", w, alt, mach, DT)
        act = af.actuators
        m = actuator_design_model(lin, af.engine.time_constant_s, w.integrators,
                                  act.natural_frequency_rad_s, act.damping)
        Ad, Bd = zoh(m.A, m.B, DT)
        assert np.max(np.abs(np.linalg.eigvals(Ad - Bd @ K))) < 1.0, (alt, mach)


def test_gains_vary_smoothly_between_points(sched):
    _, s = sched
    # relative change of each gain row between neighbouring points stays moderate
    for i in range(len(ALTS)):
        for j in range(len(MACHS) - 1):
            a, b = s.K[i, j], s.K[i, j + 1]
            rel = np.linalg.norm(a - b) / np.linalg.norm(a)
            assert rel < 0.6, (i, j, rel)
    for i in range(len(ALTS) - 1):
        for j in range(len(MACHS)):
            a, b = s.K[i, j], s.K[i + 1, j]
            assert np.linalg.norm(a - b) / np.linalg.norm(a) < 0.6
    # the bilinear lookup is continuous: a point just either side of a node agrees
    K1 = np.zeros_like(s.K[0, 0])
    K2 = np.zeros_like(K1)
    z = (np.zeros(12), np.zeros(5), np.zeros(6), np.zeros((6, 4)))
    s.lookup(5000.0 - 1e-6, 0.45, K1, *z)
    s.lookup(5000.0 + 1e-6, 0.45, K2, *z)
    assert np.allclose(K1, K2, rtol=1e-6, atol=1e-9)


def test_thesis_weights_give_an_unrealisable_continuous_pole():
    # why the flight software designs in discrete time: the thesis' weights put a
    # roll-rate pole far beyond what a 100 Hz loop can realise (|lambda dt| > 2)
    from flightsw.control.lq import closed_loop_eigenvalues

    af = load_airframe("thesis")
    K, _, _, model = design_point(af, "thesis-force", load_weights("thesis-level"), 5000.0,
                                  0.437, None)
    lam = closed_loop_eigenvalues(model, K)
    assert np.min(lam.real) * DT < -2.0
    Kd, _, _, model = design_point(af, "thesis-force", load_weights("thesis-level"), 5000.0,
                                   0.437, DT)
    Ad, Bd = zoh(model.A, model.B, DT)
    assert np.max(np.abs(np.linalg.eigvals(Ad - Bd @ Kd))) < 1.0


# ---- the turbulence design (config/control/lq.yaml "ours-gust", docs/turbulence.md)


@pytest.fixture(scope="module")
def gust_sched():
    af = load_airframe("default")
    return af, build_schedule(af, "lq-alloc", load_weights("ours-gust"), ALTS, MACHS, DT)


def test_gust_design_stable_at_every_schedule_point(gust_sched):
    # command-rate design with the gust states: |z| < 1 for the augmented loop
    _, s = gust_sched
    assert s.states[-7:] == ("gust_u", "gust_v", "gust_w", "cmd_rudder", "cmd_elevon_left",
                             "cmd_elevon_right", "cmd_throttle")
    assert np.all(s.max_cl_real < 0), s.max_cl_real


def test_gust_design_interpolated_gains_stabilise_between_points(gust_sched):
    from flightsw.control.lq import discrete_closed_loop
    from flightsw.control.schedule import gust_model

    af, s = gust_sched
    w = load_weights("ours-gust")
    K = np.zeros_like(s.K[0, 0])
    x, u, t6, b = np.zeros(12), np.zeros(5), np.zeros(6), np.zeros((6, 4))
    for alt, mach in [(2000.0, 0.425), (4000.0, 0.475), (5000.0, 0.437)]:
        s.lookup(alt, mach, K, x, u, t6, b)
        _, trim, lin, _ = design_point(af, "lq-alloc", w, alt, mach, DT)
        act = af.actuators
        E, tau = gust_model(af, trim)
        m = actuator_design_model(lin, af.engine.time_constant_s, w.integrators,
                                  act.natural_frequency_rad_s, act.damping, E, tau)
        assert np.max(np.abs(np.linalg.eigvals(discrete_closed_loop(m, K, DT)))) < 1.0


def test_flap_trim_centres_the_elevon(gust_sched):
    # the flap carries the pitch trim: symmetric elevon at 0 deg, flap inside its range
    af, s = gust_sched
    el = 0.5 * (s.u_trim[..., 1] + s.u_trim[..., 2])
    flap = s.u_trim[..., 3]
    # where the flap is used the elevon trims at 0; where it is not, it is already nose-up of 0
    assert np.all(np.where(flap > 0, np.abs(el) < 1e-4, el <= 0.0)), (el, flap)
    assert np.all(flap >= 0) and np.all(flap <= af.actuators.flap_max_rad)
    assert np.any(flap > 0)


def test_flap_load_curve_is_datcoms_split_flap_table():
    # the flap's scheduled load curve at a design trim (4000 m, Mach 0.4: a
    # node of DATCOM's flap deck) against the deck's dCL and dCM increments;
    # lift within 1 % (body Z at 2 deg alpha), pitch within 3 % (the moment
    # is taken about the c.g., the deck's about its reference point)
    from flightsw.control.schedule import FLAP_CURVE_DEG, flap_load_curve
    from sim.aero.buildup import default_table_path
    from sim.trim import trim
    from src_common.config import load_airframe

    af = load_airframe("default")
    tr = trim(af, 4000.0, mach=0.4, flap=np.radians(5.0))
    D = flap_load_curve(af, tr)
    np.testing.assert_array_equal(D[0], 0.0)
    with np.load(default_table_path()) as d:
        names = list(d["sym_names"])
        deck = d["flap"][:, list(d["flap_alt_m"]).index(4000.0), list(d["mach"]).index(0.4)]
        defl = list(d["flap_defl_deg"])
    qs = tr.qbar * af.ref.area_m2
    for f in (2.0, 5.0, 10.0, 20.0, 40.0):
        k, j = defl.index(f), int(np.flatnonzero(FLAP_CURVE_DEG == f)[0])
        assert -D[j, 2] / qs == pytest.approx(deck[k, names.index("dCL")], rel=0.01)
        cm = D[j, 4] / (qs * af.ref.pitch_moment_length_m)
        assert cm == pytest.approx(deck[k, names.index("dCM")], rel=0.03)
