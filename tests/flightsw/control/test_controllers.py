"""One controller class per architecture behind one interface; the tick's three steps."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from flightsw.control.chain import ControlChain
from flightsw.control.factory import make_controller
from flightsw.control.lq_alloc import LqAllocController
from flightsw.control.thesis_force import ThesisForceController
from flightsw.control.thesis_pinv import ThesisPinvController
from flightsw.guidance import load_mission
from flightsw.scenario import load_scenario, schedule_for, start_state
from src_common.config import load_airframe
from src_common.state import (
    ACT_NAMES,
    NAV_ACT,
    NAV_ALPHA,
    NAV_ALT,
    NAV_BETA,
    NAV_MACH,
    NAV_THRUST,
    NAV_VT,
    NAV_X,
)

CLASSES = {"thesis-force": ThesisForceController, "thesis-pinv": ThesisPinvController,
           "lq-alloc": LqAllocController}


@pytest.fixture(scope="module")
def hold():
    scn = load_scenario("hold")
    return scn, load_airframe(scn.airframe), load_mission(scn.mission)


def _sched(hold, arch):
    scn, af, _ = hold
    return schedule_for(af, arch, scn.weights[arch], scn.schedule_alts, scn.schedule_machs,
                        scn.dt)


def _nav(xs: np.ndarray, dz: float = 0.0, tr=None) -> np.ndarray:
    """The nav vector at ``xs`` (``dz`` m lower); with the trim ``tr`` its surfaces and
    thrust measured at the trim (the shipped designs fly measured actuator feedback)."""
    nav = np.zeros(26)
    if tr is not None:
        nav[NAV_ACT] = tr.u0
        nav[NAV_THRUST] = tr.thrust
    x = xs.copy()
    x[2] += dz
    nav[NAV_X] = x
    vt = float(np.linalg.norm(x[3:6]))
    nav[NAV_ALPHA] = math.atan2(x[5], x[3])
    nav[NAV_BETA] = math.asin(x[4] / vt)
    nav[NAV_VT] = vt
    nav[NAV_ALT] = -x[2]
    nav[NAV_MACH] = 0.45
    return nav


@pytest.mark.parametrize("arch", sorted(CLASSES))
def test_the_factory_picks_the_architectures_class(hold, arch):
    _, af, _ = hold
    ctrl = make_controller(_sched(hold, arch), af)
    assert type(ctrl) is CLASSES[arch] and ctrl.arch == arch


def test_an_unknown_architecture_is_refused(hold):
    sched = dataclasses.replace(_sched(hold, "lq-alloc"), arch="thesis-fancy")
    with pytest.raises(ValueError, match="thesis-fancy"):
        make_controller(sched, hold[1])


def test_allocation_leaves_the_states_and_advance_moves_them(hold):
    """allocate_commands changes no state of the controller; advance integrates the
    altitude error (z += -e_z dt) and steps the engine lag exactly."""
    scn, af, mission = hold
    sched = _sched(hold, "lq-alloc")
    chain = ControlChain(af, sched, mission)
    tr, xs = start_state(af, sched, mission)
    u0 = np.asarray(tr.u0, float)
    # the bookkeeping of allocate and advance, without the pitch compensator: from this
    # frozen nav the command-rate design rings for its first ticks, and the
    # compensator's lead takes that past the elevons' rate limit on the second
    chain.ctrl.compensator = None
    chain.reset(u0)
    chain.guide(0.0)
    chain.compute(_nav(xs, tr=tr))
    chain.allocate_commands(scn.dt)
    chain.advance(scn.dt)
    chain.guide(scn.dt)
    # 5 cm high: a demand the allocator meets
    chain.compute(_nav(xs, dz=-0.05, tr=tr))
    ctrl = chain.ctrl
    z0, thr0 = ctrl.z.copy(), ctrl.thr_est
    chain.allocate_commands(scn.dt)
    assert np.array_equal(ctrl.z, z0) and ctrl.thr_est == thr0
    assert not ctrl.hold_lon  # so the altitude integrator runs
    ez = float(ctrl.e[2])
    assert ez == pytest.approx(-0.05, abs=1e-9)
    chain.advance(scn.dt)
    i = sched.integrators.index("alt")
    assert ctrl.z[i] == pytest.approx(z0[i] - ez * scn.dt, rel=1e-12, abs=1e-15)
    tau = af.engine.time_constant_s
    thr = ctrl.u_cmd[ACT_NAMES.index("throttle")]
    assert ctrl.thr_est == pytest.approx(thr0 + (thr - thr0) * (1 - math.exp(-scn.dt / tau)),
                                         rel=1e-12)


def test_commands_are_in_the_actuator_order_whatever_the_allocators(hold):
    """The allocator's command of each input lands in ``u_cmd`` under its name."""
    scn, af, mission = hold
    sched = _sched(hold, "lq-alloc")
    chain = ControlChain(af, sched, mission)
    ctrl = chain.ctrl
    names = ctrl.allocator.config.inputs
    assert "flap" in names  # ours-gust: the flap-secondary allocation
    tr, xs = start_state(af, sched, mission)
    chain.reset(np.asarray(tr.u0, float))
    for k in range(5):
        chain.guide(k * scn.dt)
        chain.compute(_nav(xs, dz=-30.0))  # far off: the elevons' box binds
        u = chain.allocate_commands(scn.dt)
        chain.advance(scn.dt)
        got = ctrl.allocator.result.u
        for i, n in enumerate(names):
            assert u[ACT_NAMES.index(n)] == got[i], n
