"""A nav dropout on the vehicle: the designed response, end to end.

- The hardware binding (fake I2C bus, fake PWM tree, fake INS stream) flies
  the real vehicle against the simulator, the INS frames built from its nav;
  then the INS falls silent. Before the nav gate existed the chain drove the
  elevons to their 20 deg limit within 20 ticks; now the last commands are
  held through the coast and the configured action follows the timeout.
- SITL with the simulator's nav frozen mid-flight (``--freeze-nav-at``): the
  frozen time stamp is a dropout, and the flight log shows the same sequence.
"""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from flightsw.commander import Mode
from flightsw.executive import load_executive_config, parse_executive_config
from flightsw.flightlog import read_log
from flightsw.hal.config import load_hardware_config
from flightsw.hal.hardware import NAV_STATUS_ALL, HardwareHal, encode_nav_frame
from flightsw.navgate import NavGate, NavStatus, load_navgate_config
from flightsw.scenario import load_scenario, schedule_for, start_state
from flightsw.vehicle import FlightApp, VehicleSpec
from sim.model import Simulator
from src_common.config import load_airframe, load_yaml
from src_common.state import NAV_ALPHA, NAV_X

pytestmark = pytest.mark.slow

DEG = math.pi / 180
DT = 0.01
SILENT_AT = 3.0


class FakeBus:
    def write_byte_data(self, addr, reg, value):
        pass

    def write_i2c_block_data(self, addr, reg, data):
        pass


class FakePwm:
    """A PWM sysfs tree for the throttle channel (pwmchip0/pwm0)."""

    def __init__(self, root):
        d = root / "pwmchip0"
        (d / "pwm0").mkdir(parents=True)
        (d / "export").write_text("")
        for f in ("period", "duty_cycle", "enable"):
            (d / "pwm0" / f).write_text("0\n")
        self.root = root


class World:
    """The simulated aircraft behind the hardware binding: its clock, its INS.

    ``sleep`` (the HAL's injected sleep) advances the clock; at every control
    period boundary the simulator steps with what the HAL last put on its
    outputs and, unless the INS is silent, one SRC-NAV frame of its nav is
    queued on the fake serial line.
    """

    def __init__(self, sim: Simulator):
        self.sim = sim
        self.t = 0.0
        self.next_step = DT
        self.chunks: list[bytes] = []
        self.silent_at = math.inf
        self.hal: HardwareHal | None = None

    def clock(self) -> float:
        return self.t

    def read_available(self) -> bytes:
        return self.chunks.pop(0) if self.chunks else b""

    def frame(self) -> None:
        nav = self.sim.nav
        self.chunks.append(encode_nav_frame(self.sim.t, nav[NAV_X],
                                            nav[NAV_ALPHA:NAV_ALPHA + 6], NAV_STATUS_ALL))

    def sleep(self, s: float) -> None:
        end = self.t + s
        while self.next_step <= end + 1e-9:
            self.t = self.next_step
            self.sim.step(np.array(self.hal.outputs))
            if self.t < self.silent_at - 1e-9:
                self.frame()
            self.next_step += DT
        self.t = end


def _inline_executive():
    """The flight executive, every group inline (deterministic on a fake clock)."""
    cfg = load_executive_config()
    data = load_yaml(cfg.source)
    for g in data["groups"].values():
        if not g.get("chain"):
            g["mode"] = "inline"
    data["inline_admission"] = {"enabled": False}
    return parse_executive_config(data, cfg.source)


def _fly_hardware(tmp_path, action: str):
    from flightsw.executive import Executive

    scn = load_scenario("hold")
    af = load_airframe(scn.airframe)
    sched = schedule_for(af, "lq-alloc", scn.weights["lq-alloc"], scn.schedule_alts,
                         scn.schedule_machs, scn.dt, "realistic")
    sim = Simulator(af, dt=DT)
    spec = VehicleSpec(airframe=scn.airframe, weights=scn.weights["lq-alloc"],
                       schedule_alts=tuple(scn.schedule_alts),
                       schedule_machs=tuple(scn.schedule_machs), mission=scn.mission)
    world = World(sim)
    hal = HardwareHal(load_hardware_config(), bus=FakeBus(), nav_source=world,
                      pwm_root=FakePwm(tmp_path / "pwm").root, clock=world.clock,
                      sleep=world.sleep)
    world.hal = hal
    app = FlightApp(hal, spec, schedule=sched)
    app.gate = NavGate(dataclasses.replace(load_navgate_config(), action=action))
    tr, xs = start_state(af, sched, app.mission)
    sim.reset(x0=xs, u0=tr.u0, thrust0=tr.thrust)
    world.frame()
    exe = Executive(hal, _inline_executive())
    app.bind(exe)
    assert app.engage().accepted, app.prearm().summary
    world.silent_at = SILENT_AT
    outs, modes, status = [], [], []
    exe.start()
    while hal.time_s() < SILENT_AT + 2.0:
        exe.tick()
        outs.append(np.array(hal.outputs))
        modes.append(app.mode)
        status.append(app.gate.status)
    app.close()
    t = np.arange(len(outs)) * DT
    return app, hal, t, np.array(outs), np.array(modes), np.array(status)


@pytest.mark.parametrize("action", ["terminate", "hold_trim"])
def test_silent_ins_on_the_hardware_binding(tmp_path, action):
    app, hal, t, out, mode, status = _fly_hardware(tmp_path, action)
    # the INS echoes the commands as surface positions: no stuck-surface detector
    assert not hal.surface_feedback and app.chain.detector is None
    assert app.chain.stuck_mask == 0
    cfg = app.gate.cfg
    lim = 20 * DEG
    before = t < SILENT_AT - 1e-9
    # flying on good data: armed in mission, surfaces inside their limits
    assert np.all(mode[before] == Mode.MISSION) and np.all(status[before] == NavStatus.OK)
    assert np.all(np.abs(out[before, :3]) < lim - 1 * DEG)
    # the first tick without a new frame: its sample goes stale after stale_s
    drop = np.nonzero(status != NavStatus.OK)[0][0]
    assert t[drop] == pytest.approx(SILENT_AT + cfg.stale_s, abs=DT + 1e-9)
    assert status[drop] == NavStatus.STALE
    # the action is due timeout_s after the last frame (2.99 s); the commander
    # task, which runs right after nav input, applies it in the same tick
    t_last_frame = SILENT_AT - DT
    t_action = t_last_frame + cfg.timeout_s
    changed = np.nonzero(mode != Mode.MISSION)[0][0]
    assert t[changed] == pytest.approx(t_action, abs=1e-9)
    # coast: the last good commands held, no surface anywhere near a limit
    coast = slice(drop, changed)
    assert changed - drop >= 15
    assert np.all(out[coast] == out[drop - 1])
    assert np.all(np.abs(out[coast, :3]) < lim - 1 * DEG)
    after = t >= t_action - 1e-9
    if action == "terminate":
        want = np.clip(app.commander.termination_outputs, hal.limits.lo, hal.limits.hi)
        assert np.all(mode[after] == Mode.TERMINATE)
        assert np.all(out[after] == want)
    else:
        # the scheduled trim on the outputs, hold mode for when nav returns
        assert np.all(mode[after] == Mode.HOLD)
        assert np.all(np.abs(out[after, :3]) < lim - 1 * DEG)
        assert np.allclose(out[after][-1], np.clip(app.chain.ctrl.u_trim, hal.limits.lo,
                                                   hal.limits.hi))


def test_nav_frozen_mid_flight_in_sitl(tmp_path):
    from flightsw.sitl import main

    out = tmp_path / "sitl"
    freeze = 4.0
    rc = main(["--duration", "6", "--freeze-nav-at", str(freeze), "--out", str(out),
               "--no-plots", "--link-port", "0"])
    summary = json.loads((out / "summary.json").read_text())
    r = read_log(out).records
    cfg = load_navgate_config()
    t = r["t"] - r["t"][0]
    stamp = r["nav"][:, 0]
    ok = r["nav_status"] == NavStatus.OK
    # good data until the freeze; the frozen time stamp is a dropout after stale_s
    first_bad = np.nonzero(~ok)[0][0]
    assert stamp[first_bad - 1] == pytest.approx(freeze, abs=DT + 1e-9)
    assert r["nav_status"][first_bad] == NavStatus.STALE
    assert t[first_bad] == pytest.approx(freeze + cfg.stale_s, abs=2 * DT + 1e-9)
    # held commands through the coast, then the configured action (terminate)
    assert cfg.action == "terminate"
    term = np.nonzero(r["mode"] == Mode.TERMINATE)[0]
    assert term.size and t[term[0]] == pytest.approx(t[first_bad - 1] + cfg.timeout_s,
                                                     abs=2 * DT + 1e-9)
    held = slice(first_bad, term[0] - 1)
    assert np.all(r["u_out"][held] == r["u_out"][first_bad - 1])
    assert summary["final_mode"] == "terminate"
    # reported as a failsafe during the flight: exit status 1 (docs/launchers.md)
    assert summary["failsafe_during_flight"] is True and rc == 1
    assert summary["failsafe_reason"] == (
        f"terminate: nav_lost: no good nav for {cfg.timeout_s:.2f} s")
    assert summary["vehicle"]["failsafe"]["in_force"] == ["nav_lost"]
    assert summary["vehicle"]["nav_gate"]["timeouts"] == 1
