"""The series pitch compensator: its discretisation, its step, its config and its place.

Independent numbers: scipy.signal's bilinear transform of the polynomials and
its lfilter, the bilinear map's pre-warping in closed form.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import signal

from flightsw.control.compensator import CompensatorSpec, SymmetricCompensator, discretise
from flightsw.control.weights import load_weights
from src_common.config import ConfigError, config_dir

SPEC = CompensatorSpec(1.044, (53.05, 25.07), (273.5, 16.29))
DT = 0.01


def _poly(corners):
    p = np.array([1.0])
    for c in corners:
        p = np.polymul(p, [1.0 / c, 1.0])
    return p


def test_discrete_response_is_the_continuous_one_at_the_prewarped_frequency():
    A, B, C, D = discretise(SPEC, DT)
    for w in (0.0, 1.0, 10.0, 16.29, 53.0, 150.0, 300.0):
        z = np.exp(1j * w * DT)
        h = C @ np.linalg.solve(z * np.eye(A.shape[0]) - A, B) + D
        wa = 2.0 / DT * math.tan(w * DT / 2.0)  # the bilinear map of z = exp(jwT)
        s = 1j * wa
        ref = SPEC.gain * np.prod([1 + s / c for c in SPEC.zeros_rad_s]) / np.prod(
            [1 + s / c for c in SPEC.poles_rad_s])
        assert abs(h - ref) < 1e-12 * max(1.0, abs(ref)), w
    # DC gain exactly the configured gain
    assert C @ np.linalg.solve(np.eye(A.shape[0]) - A, B) + D == pytest.approx(SPEC.gain,
                                                                               rel=1e-12)


def test_step_is_scipys_filter_of_the_bilinear_transfer_function():
    b, a = signal.bilinear(SPEC.gain * _poly(SPEC.zeros_rad_s), _poly(SPEC.poles_rad_s),
                           fs=1.0 / DT)
    rng = np.random.default_rng(3)
    u = rng.standard_normal(300)
    u[0] = 0.0  # from rest: lfilter's zero initial state
    ref = signal.lfilter(b, a, u)
    comp = SymmetricCompensator(SPEC, DT)
    y = np.array([comp.step(float(v)) for v in u])
    assert np.max(np.abs(y - ref)) < 1e-12 * np.max(np.abs(ref))


def test_reset_to_a_command_holds_it_at_the_dc_gain():
    # engaged with a command already off trim: the output is the DC gain times it
    # from the first tick, not the lead's step response (3x here)
    comp = SymmetricCompensator(SPEC, DT)
    comp.step(0.3)
    comp.reset(0.02)
    for _ in range(50):
        assert comp.step(0.02) == pytest.approx(SPEC.gain * 0.02, rel=1e-12)
    comp.reset()
    assert comp.step(0.0) == 0.0


@pytest.mark.parametrize("bad, key", [
    ("{gain: 1.0, zeros_rad_s: [10.0], poles_rad_s: [20.0, 30.0]}", "poles_rad_s"),
    ("{gain: 1.0, zeros_rad_s: [-10.0], poles_rad_s: [20.0]}", "zeros_rad_s"),
    ("{gain: 1.0, zeros_rad_s: [.nan], poles_rad_s: [20.0]}", "zeros_rad_s"),
    ("{gain: 0.0, zeros_rad_s: [10.0], poles_rad_s: [20.0]}", "gain"),
    ("{gain: 1.0, zeros_rad_s: [10.0], poles_rad_s: [20.0], lead: 2}", "lead"),
])
def test_a_bad_compensator_names_its_key(tmp_path, bad, key):
    text = (config_dir() / "control" / "lq.yaml").read_text()
    start = text.index("    pitch_compensator:", text.index("  ours-gust:"))
    end = text.index("\n", start)
    p = tmp_path / "lq.yaml"
    p.write_text(text[:start] + "    pitch_compensator: " + bad + text[end:])
    with pytest.raises(ConfigError) as exc:
        load_weights("ours-gust", p)
    assert exc.value.key == f"sets.ours-gust.pitch_compensator.{key}", str(exc.value)
    assert str(p) in str(exc.value)


def test_the_flown_sets_fly_a_compensator_and_the_designs_before_it_none():
    for name in ("ours", "ours-gust"):
        assert load_weights(name).pitch_compensator is not None, name
    for name in ("ours-v2", "ours-gust-v2", "ours-v1", "ours-gust-v1"):
        assert load_weights(name).pitch_compensator is None, name
    # the compensator is all that differs from the design before it
    for name, before in (("ours", "ours-v2"), ("ours-gust", "ours-gust-v2")):
        a, b = load_weights(name), load_weights(before)
        assert np.array_equal(a.state_max, b.state_max)
        assert np.array_equal(a.input_max, b.input_max)
        assert a.allocation_variant == b.allocation_variant


def test_the_controller_filters_the_symmetric_elevon_command_only():
    # the linear controller (its compensator states included) is LqAllocController +
    # its allocator, and its antisymmetric (roll) and rudder rows are those without
    # the compensator
    from flightsw.control import margins as M
    from flightsw.control.design import build_schedule
    from src_common.config import load_airframe

    af = load_airframe("default")
    sched = build_schedule(af, "lq-alloc", load_weights("ours-gust"), [5000.0], [0.45], DT)
    r = M.check_controller("ours-gust", actuator_feedback="measured", sched=sched, scale=1e-5)
    assert r["max_command"] > 1e-3 and r["relative_error"] < 1e-5
    C = M.controller_model(sched, (0, 0), af, DT, "measured")
    assert [n for n in C.names if n.startswith("comp_")] == ["comp_0", "comp_1"]
    w = 60.0  # where the lead acts
    z = np.exp(1j * w * DT)
    H = C.C @ np.linalg.solve(z * np.eye(C.A.shape[0]) - C.A, C.B) + C.D
    anti = (H[1] - H[2]) / 2.0
    sym = (H[1] + H[2]) / 2.0
    plain = load_weights("ours-gust-v2")
    sched2 = build_schedule(af, "lq-alloc", plain, [5000.0], [0.45], DT)
    C2 = M.controller_model(sched2, (0, 0), af, DT, "measured")
    H2 = C2.C @ np.linalg.solve(z * np.eye(C2.A.shape[0]) - C2.A, C2.B) + C2.D
    assert np.allclose(anti, (H2[1] - H2[2]) / 2.0, rtol=1e-9, atol=1e-12)
    assert np.allclose(H[0], H2[0], rtol=1e-9, atol=1e-12)
    # and the symmetric row is the plain one times the compensator (in series: the
    # command-rate states are the LQ's own command)
    A, B, Cf, D = discretise(load_weights("ours-gust").pitch_compensator, DT)
    F = Cf @ np.linalg.solve(z * np.eye(A.shape[0]) - A, B) + D
    assert abs(F - 1.0) > 0.05
    assert np.allclose(sym, F * (H2[1] + H2[2]) / 2.0, rtol=1e-9, atol=1e-12)
