"""The whole flight software (executive + control chain) over SITL, end to end.

- Two processes in lockstep fly exactly what the same flight software flies
  against the simulator in its own process: the wire carries float64, so the
  flights agree bit for bit (no quantisation to allow for).
- The same seed gives the same flight twice, bit for bit.
"""

import json

import numpy as np
import pytest

from flightsw.executive import Executive, load_executive_config
from flightsw.hal.inproc import InprocHal
from flightsw.vehicle import FlightApp, main
from src_common.config import Section, load_yaml, resolve_config

pytestmark = pytest.mark.slow

DURATION = 12.0
SEED = 3


def _cfg():
    p = resolve_config("sitl", "flight")
    return Section(load_yaml(p), p)


def _sitl_flight(tmp_path, name):
    out = tmp_path / name
    rc = main(["--duration", str(DURATION), "--turbulence", "light", "--seed", str(SEED),
               "--out", str(out), "--no-plots"])
    assert rc == 0
    with np.load(out / "flight_log.npz") as z:
        log = {k: z[k] for k in z.files}
    return log, json.loads((out / "summary.json").read_text())


def _inproc_flight():
    from sim.model import Simulator

    sim = Simulator("default", dt=0.01, turbulence="light", seed=SEED)
    hal = InprocHal(sim)
    app = FlightApp(hal, _cfg())
    exe = Executive(hal, load_executive_config())
    app.bind(exe)
    hal.arm()
    exe.run(duration_s=DURATION)
    return app.trimmed_log()


def test_sitl_flight_repeats_bit_for_bit_and_matches_in_process(tmp_path):
    a, summary = _sitl_flight(tmp_path, "a")
    b, _ = _sitl_flight(tmp_path, "b")
    assert summary["failsafe_during_flight"] is False
    assert summary["executive"]["slips"] == 0
    assert a["t"].size > 0.9 * DURATION * 20  # telemetry at 20 Hz for the whole flight
    for k in ("x", "surfaces", "thrust", "u"):
        assert np.array_equal(a[k], b[k]), k
    c = _inproc_flight()
    n = min(a["t"].size, c["t"].size)
    assert n > 0.9 * DURATION * 20
    for k in ("x", "surfaces", "thrust", "u"):
        assert np.array_equal(a[k][:n], c[k][:n]), k
    # and it is a flight, not a resting state (how well it flies in turbulence is
    # the scenarios' business, not this test's)
    assert a["x"][n - 1, 0] - a["x"][0, 0] > 1000.0
    assert np.ptp(a["surfaces"][:, 1]) > 0.0
