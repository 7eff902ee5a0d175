"""Failure injection in the simulator: a surface stuck where it is from time T."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.actuators import Actuators, parse_stick
from sim.model import Simulator
from src_common.config import load_airframe

DEG = math.pi / 180.0
DT = 0.01


def _cmds(n):
    t = np.arange(n) * DT
    c = np.zeros((n, 5))
    c[:, 0] = 5 * DEG * np.sin(2.0 * t)
    c[:, 1] = 8 * DEG * np.sin(3.0 * t)
    c[:, 2] = -6 * DEG * np.sin(1.5 * t)
    c[:, 3] = 10 * DEG + 5 * DEG * np.sin(t)
    return c


def test_stuck_surface_holds_whatever_commanded_others_bit_identical():
    af = load_airframe("default")
    a, b = Actuators(af.actuators, DT), Actuators(af.actuators, DT)
    a.reset(np.zeros(4))
    b.reset(np.zeros(4))
    cmds = _cmds(300)
    held = None
    for k, c in enumerate(cmds):
        if k == 100:
            held = a.stick("elevon_left")
            assert held == b.position[1]  # where it was at that instant
        a.step(c)
        b.step(c)
        if k >= 100:
            assert a.position[1] == held and a.rate[1] == 0.0
            for i in (0, 2, 3):  # the others exactly as without the fault
                assert a.position[i] == b.position[i] and a.rate[i] == b.rate[i]
    assert abs(b.position[1] - held) > 1 * DEG  # the healthy one did move
    a.unstick(1)
    a.step(cmds[0] * 0 + 10 * DEG)
    assert a.position[1] != held
    a.stick(3)
    a.reset()
    assert not a.stuck.any()


def test_simulator_sticks_at_time_t_and_again_after_a_reset():
    sim = Simulator("default", dt=DT)
    u = sim.default_trim().u0.copy()
    cmds = _cmds(200) + np.r_[u[:4], u[4]]
    sim.stick_surface("rudder", 0.5)

    def run():
        sim.reset()
        pos_at = None
        out = []
        for c in cmds:
            if abs(sim.t - 0.5) < 0.5 * DT:
                pos_at = sim.surfaces[0]  # the position when the step at 0.5 s starts
            sim.step(c)
            out.append(sim.surfaces[0])
        return pos_at, np.array(out)

    p1, r1 = run()
    assert sim.stuck[0] and sim.stuck_position[0] == p1
    assert np.all(r1[50:] == p1) and np.ptp(r1[:50]) > 0.5 * DEG
    p2, r2 = run()  # re-armed by the reset: the same flight again
    assert p2 == p1 and np.array_equal(r1, r2)
    sim.unstick_surface("rudder")
    sim.reset()
    for c in cmds[:80]:
        sim.step(c)
    assert not sim.stuck.any()


def test_bad_surface_or_time_is_refused():
    sim = Simulator("default", dt=DT)
    with pytest.raises(ValueError, match="unknown surface"):
        sim.stick_surface("throttle")
    with pytest.raises(ValueError, match="stick time"):
        sim.stick_surface("flap", -1.0)
    assert parse_stick("flap@2.5") == ("flap", 2.5)
    for bad in ("flap@", "fin", "rudder@inf"):
        with pytest.raises(ValueError):
            parse_stick(bad)


def test_sim_serve_refuses_a_bad_stuck_argument_in_one_line(capsys):
    from sim.serve import main

    with pytest.raises(SystemExit) as e:
        main(["--stuck", "aileron@3", "--port", "0"])
    assert e.value.code == 2
    err = capsys.readouterr().err.strip()
    assert "--stuck" in err and "aileron" in err and len(err.splitlines()) == 1
