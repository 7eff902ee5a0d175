"""Online re-design: triggered by a change of flight condition, applied deterministically."""

import numpy as np
import pytest

from flightsw.control.resolve import OnlineResolver
from flightsw.control.schedule import design_point
from flightsw.control.weights import load_weights
from src_common.config import load_airframe


@pytest.fixture(scope="module")
def resolver():
    r = OnlineResolver("default", "lq-alloc", "ours", 0.01, latency_s=0.4, lockstep=True)
    r.start(5000.0, 0.44)
    yield r
    r.close()


def test_no_redesign_while_the_condition_holds(resolver):
    for k in range(50):
        alt, mach = 5000.0 + 100.0 * np.sin(k), 0.44 + 0.01 * np.cos(k)
        assert resolver.update(k * 0.01, alt, mach) is None
    assert resolver.designs == 0


def test_redesign_after_descent_applied_at_request_plus_latency(resolver):
    t0 = 1.0
    assert resolver.update(t0, 4600.0, 0.44) is None  # moved 400 m: job submitted
    for k in range(1, 40):  # 0.01 .. 0.39 s later: not yet due
        assert resolver.update(t0 + 0.01 * k, 4600.0, 0.44) is None
    d = resolver.update(t0 + 0.40, 4600.0, 0.44)
    assert d is not None and d.stable
    K, trim, _, _ = design_point(load_airframe("default"), "lq-alloc", load_weights("ours"),
                                 4600.0, 0.44, 0.01)
    np.testing.assert_allclose(d.K, K, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(d.u_trim, trim.u0, rtol=1e-9, atol=1e-12)
    assert resolver.designs == 1


def test_realtime_mode_never_waits_for_a_job():
    r = OnlineResolver("default", "lq-alloc", "ours", 0.01, latency_s=0.0, lockstep=False)
    r.start(5000.0, 0.44)
    try:
        r.update(0.0, 4000.0, 0.44)
        # immediately due, but a fresh process cannot have finished a design yet
        assert r.update(0.0, 4000.0, 0.44) is None
    finally:
        r.close()
