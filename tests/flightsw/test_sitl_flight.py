"""The whole flight software (executive + control chain) over SITL, end to end.

- Two processes in lockstep fly exactly what the same flight software flies
  against the simulator in its own process: the wire carries float64, so the
  flights agree bit for bit (no quantisation to allow for).
- The same seed gives the same flight twice, bit for bit.
"""

import json
import math

import numpy as np
import pytest

from flightsw.executive import Executive, load_executive_config
from flightsw.flightlog import read_log
from flightsw.hal.inproc import InprocHal
from flightsw.sitl import main, server_start_flap_deg
from flightsw.vehicle import FlightApp
from src_common.config import Section, load_yaml, resolve_config
from src_common.state import ELEVON_L, NAV_ACT, NAV_X, XN

pytestmark = pytest.mark.slow

DURATION = 12.0
FLOODED_S = 100.0  # the flooded flight: about 12 s of wall time in lockstep here
SEED = 3
#: the SITL default (`ours-gust`); `ours` (sitl-ours) departs on this seed in light
#: turbulence within 10 s, which is why it is not the default (README "Control")
TURB_CONFIG = "sitl"


def _cfg(name: str = TURB_CONFIG):
    p = resolve_config(name, "flight")
    return Section(load_yaml(p), p)


def _sitl_flight(tmp_path, name, link=("--link-port", "0"), duration=DURATION,
                 turbulence="light", config=TURB_CONFIG):
    out = tmp_path / name
    rc = main(["--config", config, "--duration", str(duration), "--turbulence",
               turbulence, "--seed", str(SEED), "--out", str(out), "--no-plots", *link])
    assert rc == 0
    return read_log(out).records, json.loads((out / "summary.json").read_text())


def _flooded_signed_flight(tmp_path):
    """A calm flight of FLOODED_S (at least 10 s of wall time in lockstep) with
    MAVLink signing on and its link flooded for the whole of it: 10 000
    hostile datagrams a second (random bytes, truncated and corrupted frames,
    spoofed system ids, unsigned and wrongly signed commands with nonsense
    fields: tests/flightsw/link/flood.py) from 100 source addresses, more than
    the per-source limiter tracks, from a child process."""
    import os
    import socket

    from tests.flightsw.link.flood import Flood

    key = tmp_path / "key.hex"
    key.write_text(os.urandom(32).hex())
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()

    with Flood(("127.0.0.1", port), rate_pps=10_000, duration_s=180.0, sources=100) as f:
        rec, summary = _sitl_flight(tmp_path, "b", ("--link-port", str(port),
                                                    "--signing-key", str(key)), FLOODED_S,
                                    "none", config="sitl")
        flooding = f.proc.poll() is None  # still flooding when the flight ended
        f.proc.kill()
    assert flooding
    assert summary["executive"]["loop_wall_s"] >= 10.0, summary["executive"]
    return rec, summary


def _inproc_flight(tmp_path):
    from sim.model import Simulator

    sim = Simulator("default", dt=0.01, turbulence="light", seed=SEED)
    hal = InprocHal(sim)
    app = FlightApp(hal, _cfg(), log_dir=tmp_path / "inproc")
    # started trimmed with the design's flap, as flightsw sitl starts its server (the
    # same degrees to radians)
    sim.set_start_flap(math.radians(server_start_flap_deg(app)))
    sim.reset()
    hal.sync()
    exe = Executive(hal, load_executive_config())
    app.bind(exe)
    assert app.engage().accepted
    exe.run(duration_s=DURATION)
    app.close()
    return read_log(tmp_path / "inproc").records


#: what the flight software saw and did each tick (the record's time stamps
#: differ: SITL's HAL time starts at the server's first state)
FIELDS = ("nav", "x_ref", "u_cmd", "u_out", "unmet", "mode")


def test_sitl_flight_repeats_bit_for_bit_and_matches_in_process(tmp_path):
    a, summary = _sitl_flight(tmp_path, "a")
    b, _ = _sitl_flight(tmp_path, "b")
    assert summary["failsafe_during_flight"] is False
    assert summary["executive"]["slips"] == 0
    assert summary["final_mode"] == "mission"
    assert a.size == round(DURATION * 100)  # every control tick of the flight is in the log
    for k in FIELDS:
        assert np.array_equal(a[k], b[k]), k
    c = _inproc_flight(tmp_path)
    assert c.size == a.size
    for k in FIELDS:
        assert np.array_equal(a[k], c[k]), k
    # and it is a flight, not a resting state (how well it flies in turbulence is
    # the scenarios' business, not this test's)
    xn = NAV_X.start + XN
    assert a["nav"][-1, xn] - a["nav"][0, xn] > 1000.0
    assert np.ptp(a["nav"][:, NAV_ACT.start + ELEVON_L]) > 0.0


def test_a_flood_of_hostile_mavlink_with_signing_on_changes_nothing_in_lockstep(tmp_path):
    """10 000 hostile datagrams a second from 100 addresses for a 100 s calm
    flight (over 10 s of wall time): no slip, no command through, the flood
    read and refused (counted), and the flight as calm flights are (the README's
    main job, the same `sitl` config: altitude within 0.16 m)."""
    r, sb = _flooded_signed_flight(tmp_path)
    assert sb["failsafe_during_flight"] is False and sb["executive"]["slips"] == 0
    assert sb["final_mode"] == "mission" and r.size == round(FLOODED_S * 100)
    assert np.all(np.diff(r["tick"]) == 1)  # every control tick ran and was logged
    lk = sb["link"]
    assert lk["rx_datagrams"] > 10_000 and lk["rx_unsigned"] > 1000
    assert lk["rx_bad_signature"] > 100 and lk["rx_frames"] > 5000
    assert lk["cmd_commands"] == 0  # no command got through
    assert sb["max_alt_error_m"] < 0.16 and sb["limit_violations"] == 0
