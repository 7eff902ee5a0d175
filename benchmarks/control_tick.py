"""Per-tick cost of the vehicle's control chain, in-process (commander, record and log included).

Usage::

    python benchmarks/control_tick.py [--json] [--scenario descent-10] [--seconds 60]
                                      [--arch lq-alloc ...] [--repeat 2]
                                      [--turbulence moderate] [--seed N]

Inputs are realistic: a closed-loop flight of our architecture (``lq-alloc``,
realistic servos, calm air or ``--turbulence``; in moderate turbulence the
elevons' box binds and the flap joins the allocation, the allocator's most
expensive path) of the first ``--seconds`` of the scenario is
recorded (the full nav vector every tick), then each architecture's vehicle
(:class:`flightsw.vehicle.FlightApp`, the application SITL and the hardware
fly, armed through its commander, writing its flight log to a temporary
folder) is replayed open-loop over that nav on a replay HAL: the control
chain's six tasks in the executive's order (nav input, commander, guidance,
controller, allocator, actuator output with the record's publication), each
timed with ``perf_counter_ns``, and the flight-log drain every tenth tick as
the executive runs it. A first replay on a throwaway vehicle warms up (lazy
imports, compiled-code caches, branch predictors); the timed replays start
from a fresh one. The garbage collector stays on, as in flight.

Keys of ``--json`` per architecture: ``mean_us``, ``p50_us``, ``p99_us``,
``max_us`` (the whole chain per tick), ``stages`` {task: {mean_us, p50_us,
p99_us, max_us}}, ``flight_log_drain`` (per drain, every tenth tick),
``ticks``; top level also ``lq-alloc``'s figures as ``mean_us`` ... ``max_us``
(the issue's headline numbers) and the load average.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

ARCH_ACTUATORS = {"lq-alloc": "realistic", "thesis-force": "instant", "thesis-pinv": "instant"}


def _chain(scn, arch: str):
    from flightsw.control.chain import ControlChain, trim_feedforward_for
    from flightsw.guidance import load_mission
    from flightsw.scenario import schedule_for
    from src_common.config import load_airframe

    af = load_airframe(scn.airframe)
    sched = schedule_for(af, arch, scn.weights[arch], scn.schedule_alts, scn.schedule_machs,
                         scn.dt, ARCH_ACTUATORS[arch])
    return af, ControlChain(af, sched, load_mission(scn.mission), trim_feedforward_for(arch))


def record_nav(scn, seconds: float, turbulence: str = "none",
               seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Fly ``lq-alloc`` closed loop (as flightsw.scenario.fly does); nav per tick."""
    from flightsw.scenario import start_state
    from sim.model import Simulator

    af, chain = _chain(scn, "lq-alloc")
    mission = chain.mission
    sim = Simulator(af, dt=scn.dt, turbulence=turbulence, seed=seed, wind_ned=scn.wind_ned,
                    actuator_mode="realistic", turbulence_start=scn.turbulence_start)
    tr, xs = start_state(af, chain.sched, mission)  # as fly() starts
    sim.reset(x0=xs, u0=tr.u0, thrust0=tr.thrust)
    chain.reset(np.asarray(tr.u0, float))
    n = int(round(seconds / scn.dt))
    ts = np.zeros(n)
    navs = np.zeros((n, sim.nav.shape[0]))
    for k in range(n):
        ts[k] = sim.t
        navs[k] = sim.nav
        chain.guide(sim.t)
        chain.compute(sim.nav)
        u = chain.allocate_commands(scn.dt)
        chain.advance(scn.dt)
        sim.step(u)
        if not np.all(np.isfinite(sim.nav)):
            n = k + 1
            break
    return ts[:n], navs[:n], np.asarray(tr.u0, float)


def _stats(ns: np.ndarray) -> dict:
    us = ns * 1e-3
    return {"mean_us": float(us.mean()), "p50_us": float(np.percentile(us, 50)),
            "p99_us": float(np.percentile(us, 99)), "max_us": float(us.max())}


class ReplayHal:
    """A HAL that hands the vehicle a recorded nav vector per tick (outputs discarded)."""

    def __new__(cls, ts, navs):
        from flightsw.hal.base import Hal

        class _Replay(Hal):
            def __init__(self):
                super().__init__(lockstep=True)
                self.k = 0

            def time_s(self):
                return float(ts[self.k])

            def sleep_until(self, t):
                pass

            def perf_counter(self):
                return time.perf_counter()

            def _poll_nav(self):
                np.copyto(self._nav, navs[self.k])
                self._set_nav_valid(float(ts[self.k]))

            def _emit(self, u5):
                pass

        return _Replay()


#: the vehicle's control chain, in the executive's order (config/executive.yaml)
CHAIN_TASKS = ("nav_input", "commander", "guidance", "controller", "allocator",
               "controller_update", "actuator_output")


def _vehicle(scn, arch: str, ts, navs, log_dir):
    from flightsw.vehicle import FlightApp, VehicleSpec

    spec = VehicleSpec(airframe=scn.airframe, arch=arch, weights=scn.weights[arch],
                       actuators=ARCH_ACTUATORS[arch], schedule_alts=tuple(scn.schedule_alts),
                       schedule_machs=tuple(scn.schedule_machs), mission=scn.mission)
    hal = ReplayHal(ts, navs)
    app = FlightApp(hal, spec, log_dir=log_dir)
    app.force_output = False  # the replay HAL takes any output: time the chain, not a sim
    if arch == "thesis-force":
        hal.write_forces = lambda tau: None
        app.force_output = True
    res = app.engage()
    if not res.accepted:
        raise SystemExit(f"control_tick: arming refused: {res.reason}")
    fns = {"nav_input": app.nav_input, "commander": app.commander_task,
           "guidance": app.guidance_task, "controller": app.controller,
           "allocator": app.allocator, "controller_update": app.controller_update,
           "actuator_output": app.actuator_output}
    return app, hal, [fns[n] for n in CHAIN_TASKS]


def replay(scn, arch: str, ts: np.ndarray, navs: np.ndarray, u0: np.ndarray,
           repeat: int = 2, log_dir: str | None = None) -> dict:
    """Time the vehicle's control chain over the recorded nav (and the log drain)."""
    import tempfile

    clock = time.perf_counter_ns
    n = len(ts)
    log_every = 10  # the flight_log group's divisor at 100 Hz (config/executive.yaml)
    with tempfile.TemporaryDirectory() as tmp:
        # warm-up on a throwaway vehicle
        app, hal, tasks = _vehicle(scn, arch, ts, navs, None)
        for k in range(min(n, 2000)):
            hal.k = k
            for fn in tasks:
                fn(ts[k])
        app.close()
        stage = np.zeros((len(CHAIN_TASKS), repeat * n), dtype=np.int64)
        drain = []
        i = 0
        for r in range(repeat):
            app, hal, tasks = _vehicle(scn, arch, ts, navs,
                                       log_dir or f"{tmp}/log{r}")
            for k in range(n):
                hal.k = k
                t = ts[k]
                for j, fn in enumerate(tasks):
                    p0 = clock()
                    fn(t)
                    stage[j, i] = clock() - p0
                if k % log_every == log_every - 1:
                    p0 = clock()
                    app.flight_log(t)
                    drain.append(clock() - p0)
                i += 1
            app.close()
    res = _stats(stage.sum(axis=0))
    res["stages"] = {name: _stats(stage[j]) for j, name in enumerate(CHAIN_TASKS)}
    res["flight_log_drain"] = _stats(np.asarray(drain, dtype=np.int64))
    res["ticks"] = int(i)
    res["actuators"] = ARCH_ACTUATORS[arch]
    return res


def main(argv: list[str] | None = None) -> int:
    from flightsw.scenario import load_scenario

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--scenario", default="descent-10",
                    help="scenario whose first --seconds are recorded (default descent-10: "
                         "15 s level, then the 10 m/s descent with its blend)")
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--arch", nargs="+", default=["lq-alloc", "thesis-force", "thesis-pinv"])
    ap.add_argument("--repeat", type=int, default=2, help="timed replays per architecture")
    ap.add_argument("--turbulence", default="none", choices=("none", "light", "moderate",
                                                             "severe"))
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)
    scn = load_scenario(a.scenario)
    ts, navs, u0 = record_nav(scn, a.seconds, a.turbulence, a.seed)
    res: dict = {"scenario": scn.name, "recorded_s": float(len(ts) * scn.dt),
                 "turbulence": a.turbulence, "archs": {},
                 "loadavg_before": list(os.getloadavg())}
    for arch in a.arch:
        res["archs"][arch] = replay(scn, arch, ts, navs, u0, a.repeat)
    res["loadavg_after"] = list(os.getloadavg())
    head = res["archs"].get("lq-alloc") or next(iter(res["archs"].values()))
    for k in ("mean_us", "p50_us", "p99_us", "max_us"):
        res[k] = head[k]
    if a.json:
        print(json.dumps(res, indent=1))
        return 0
    print(f"vehicle control tick (the chain's six tasks), nav replayed from "
          f"{res['recorded_s']:.0f} s of {scn.name} (lq-alloc closed loop, turbulence "
          f"{a.turbulence}), {a.repeat} timed replays; load average "
          f"{res['loadavg_before'][0]:.2f} before, {res['loadavg_after'][0]:.2f} after")
    print(f"{'arch':14s} {'stage':15s} {'mean':>8s} {'p50':>8s} {'p99':>8s} {'max':>9s}  us")
    for arch, r in res["archs"].items():
        print(f"{arch:14s} {'chain':15s} {r['mean_us']:8.1f} {r['p50_us']:8.1f} "
              f"{r['p99_us']:8.1f} {r['max_us']:9.1f}")
        for st, s in list(r["stages"].items()) + [("log drain", r["flight_log_drain"])]:
            print(f"{'':14s} {st[:15]:15s} {s['mean_us']:8.1f} {s['p50_us']:8.1f} "
                  f"{s['p99_us']:8.1f} {s['max_us']:9.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
