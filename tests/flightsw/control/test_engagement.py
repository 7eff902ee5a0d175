"""Engaging inside the gust: the hold from the stationary turbulence start (issue 9).

The Dryden filters start in their stationary state and the aircraft in
equilibrium with the local air, so at the first tick it moves with a gust of up
to 2 sigma. These seeds all missed the hold target (max altitude error < 2 m)
before the engagement capture (docs/turbulence.md 5): 69 departed at 10.9 s,
8 and 17 peaked at 2.5-2.7 m within 3 s; 47 and 26 are the worst of the 100
seeds since. The full 100 seeds are in the README (benchmarks/scenarios.py --seeds).
"""

import numpy as np
import pytest

from flightsw.scenario import fly, load_scenario

pytestmark = pytest.mark.slow


@pytest.mark.parametrize("seed", [69, 8, 17, 47, 26])
def test_hold_engaged_inside_the_gust_meets_the_target(seed):
    r = fly(load_scenario("hold"), arch="lq-alloc", actuators="realistic",
            turbulence="moderate", seed=seed, turbulence_start="stationary")
    m, log = r["metrics"], r["log"]
    assert m["duration_s"] == pytest.approx(60.0)  # flown to the end: no departure
    assert m["max_alt_error_m"] < 2.0
    assert m["limit_violations"] == 0
    # the capture is a blend onto the mission, not a new mission: after it the
    # reference is the hold's 5000 m again, and the aircraft near it
    t, ref, x = log["t"], log["ref"], log["x"]
    late = t > 25.0
    np.testing.assert_allclose(-ref[late, 2], 5000.0, atol=1e-6)
    assert np.max(np.abs(-x[late, 2] - 5000.0)) < 2.0
