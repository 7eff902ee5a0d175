"""Why the thesis' pseudo-inverse architecture diverges on our simulator.

The thesis' force LQ is designed as if the six body forces and moments were
independent inputs; allocated by ``pinv(B)`` of the 6x4 effectiveness matrix
(5.9) the airframe only receives their projection onto four dimensions
(5.7). The closed loop seen through that projection is analysed here, with
our effectiveness matrix and with the thesis' own (5.13).
"""

from __future__ import annotations

import numpy as np
import pytest

from flightsw.control.lq import actuator_effectiveness, pinv_closed_loop, zoh
from flightsw.control.schedule import design_point
from flightsw.control.weights import load_weights
from src_common.config import load_airframe
from tests.thesis_data import B513

DT = 0.01
ALT, MACH = 5000.0, 0.45  # the hold of Figures 6.7 and 6.8


@pytest.fixture(scope="module")
def level():
    af = load_airframe("default")
    K, _, lin, model = design_point(af, "thesis-pinv", load_weights("thesis-level"), ALT, MACH,
                                    DT, "instant")
    return af, K, lin, model


def _rates(M):
    lam = np.log(np.linalg.eigvals(M).astype(complex)) / DT
    return lam[np.argsort(-lam.real)]


def test_force_design_alone_is_stable(level):
    _, K, _, model = level
    Ad, Bd = zoh(model.A, model.B, DT)
    assert _rates(Ad - Bd @ K)[0].real < 0.0


@pytest.mark.parametrize("which", ["ours", "thesis (5.13)"])
def test_pseudo_inverse_makes_the_loop_unstable(level, which):
    _, K, lin, model = level
    B = actuator_effectiveness(lin) if which == "ours" else B513
    M = pinv_closed_loop(model, K, B, DT)
    lam = _rates(M)
    assert lam[0].real > 0.1 and abs(lam[0].imag) < 1e-9  # a slow real divergence
    if which == "ours":
        # the mode is the lateral drift: cross-track position and side velocity
        # (of the side force Y, B pinv(B) keeps 0.59)
        z, V = np.linalg.eig(M)
        v = np.abs(V[:, np.argmax(np.abs(z))])
        v /= v.max()
        big = {model.states[i] for i in np.flatnonzero(v > 0.1)}
        assert big == {"Ye", "V"}


def test_with_the_servos_a_fast_roll_oscillation_diverges(level):
    # realistic servos (40 rad/s, zeta 0.7): the thesis' weights ask for more
    # bandwidth than they have, and a pair near their frequency goes unstable
    af, K, lin, model = level
    act = af.actuators
    lam = _rates(pinv_closed_loop(model, K, actuator_effectiveness(lin), DT,
                                  (act.natural_frequency_rad_s, act.damping)))
    assert lam[0].real > 3.0 and 30.0 < abs(lam[0].imag) < 60.0


@pytest.mark.slow
def test_simulated_lateral_drift_grows_at_the_linear_rate(level, monkeypatch):
    # The calm hold is symmetric, so only round-off excites the lateral mode
    # (it departs near 90 s); here a 1 um cross-track offset 1 s into the
    # flight excites it on purpose (at the start guidance would capture it into
    # the reference), and the nonlinear simulation's drift grows at the linear
    # rate.
    import flightsw.scenario as scenario
    from sim.model import Simulator

    step = Simulator.step

    def nudged(self, u):
        nav = step(self, u)
        if abs(self.t - 1.0) < 0.5 * self.dt:
            self._x[1] += 1e-6  # east position, the first entries of either state form
        return nav

    monkeypatch.setattr(Simulator, "step", nudged)
    _, K, lin, model = level
    rate = _rates(pinv_closed_loop(model, K, actuator_effectiveness(lin), DT))[0].real
    x = scenario.fly(scenario.load_scenario("hold"), arch="thesis-pinv", actuators="instant",
                     duration_s=40.0)["log"]["x"]
    ye = np.abs(x[:, 1])
    measured = np.log(ye[3999] / ye[2499]) / 15.0
    assert measured == pytest.approx(rate, rel=0.05)
    assert ye[3999] > 100.0 * ye[2499]
