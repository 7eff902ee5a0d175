"""The control chain's engagement and mode changes: bumpless onto the path, inside a gust too."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flightsw.control.chain import ControlChain
from flightsw.guidance import load_mission
from flightsw.scenario import load_scenario, schedule_for, start_state
from src_common.config import load_airframe
from src_common.state import NAV_ALPHA, NAV_ALT, NAV_BETA, NAV_MACH, NAV_VT, NAV_X


@pytest.fixture(scope="module")
def design():
    scn = load_scenario("hold")
    af = load_airframe(scn.airframe)
    sched = schedule_for(af, "lq-alloc", scn.weights["lq-alloc"], scn.schedule_alts,
                         scn.schedule_machs, scn.dt)
    mission = load_mission(scn.mission)
    tr, xs = start_state(af, sched, mission)
    return af, sched, mission, tr, xs


def _nav(xs: np.ndarray, gust_body=(0.0, 0.0, 0.0)) -> np.ndarray:
    """The trimmed state as a nav vector, carried by an air mass moving at ``gust_body``."""
    nav = np.zeros(26)
    x = xs.copy()
    air = x[3:6].copy()  # the trim is air-relative
    x[3:6] = air + np.asarray(gust_body, float)
    nav[NAV_X] = x
    vt = float(np.linalg.norm(air))
    nav[NAV_ALPHA] = math.atan2(air[2], air[0])
    nav[NAV_BETA] = math.asin(air[1] / vt)
    nav[NAV_VT] = vt
    nav[NAV_ALT] = -x[2]
    nav[NAV_MACH] = 0.45
    return nav


def _gust_rows(sched):
    return [sched.states.index(n) for n in ("gust_u", "gust_v", "gust_w")]


def test_first_tick_inside_a_gust_sees_no_error(design):
    """Engaged while carried by a 5 m/s updraft and a 4 m/s side gust (2 sigma of
    moderate turbulence): before the capture the velocity error was the whole gust;
    now the reference moves with the air and the controller's gust state is the gust
    relative to it, so the error state is zero but for the trim mismatch."""
    af, sched, mission, tr, xs = design
    chain = ControlChain(af, sched, mission)
    gust = np.array([-1.0, 4.0, -5.0])
    nav = _nav(xs, gust)
    chain.reset(np.asarray(tr.u0, float))
    chain.guide(0.0)
    chain.compute(nav)
    ctrl = chain.ctrl
    np.testing.assert_allclose(chain.x_ref[:9], nav[NAV_X][:9], atol=1e-9)
    np.testing.assert_allclose(ctrl.gust, gust, atol=1e-9)  # what it measures ...
    np.testing.assert_allclose(ctrl.gust_ref, gust, atol=1e-9)  # ... is the air moved with
    assert np.all(np.abs(ctrl.e[:12]) < 1e-9)
    assert np.all(np.abs(ctrl.e[_gust_rows(sched)]) < 1e-9)
    # a later reset engages again from the state then
    chain.reset(np.asarray(tr.u0, float))
    chain.guide(1.0)
    chain.compute(_nav(xs))
    assert np.all(np.abs(ctrl.e[_gust_rows(sched)]) < 1e-9)
    assert np.all(np.abs(chain.ctrl.gust_ref) < 1e-12)  # no air mass moved with (rounding)


def test_mode_changes_capture_the_state_before_engagement_and_the_reference_after(design):
    af, sched, mission, tr, xs = design
    chain = ControlChain(af, sched, mission)
    chain.reset(np.asarray(tr.u0, float))
    off = xs.copy()
    off[0], off[1], off[2], off[8] = 300.0, -400.0, -5100.0, 0.5
    nav = _nav(off)
    # from standby: the hold starts at the aircraft
    chain.enter_hold(2.0, nav)
    assert chain.guidance.mode == "hold"
    np.testing.assert_allclose(chain.x_ref[:9], off[:9], atol=1e-9)
    dt = 0.01
    for k in range(1, 50):
        chain.guide(2.0 + k * dt)
        chain.compute(nav)
        chain.allocate_commands(dt)
        chain.advance(dt)
    t = 2.0 + 50 * dt
    chain.guide(t)
    before = chain.x_ref.copy()
    # flying: a mode change continues the reference, whatever the nav says
    far = _nav(xs)
    chain.start_mission(t, far)
    assert chain.guidance.mode == "mission"
    np.testing.assert_allclose(chain.x_ref[:3], before[:3], atol=1e-6)
    np.testing.assert_allclose(chain.x_ref[6:9], before[6:9], atol=1e-9)
    assert not chain.mission_done(t + mission.duration_s - 1.0)
    assert chain.mission_done(t + mission.duration_s)
