"""Per-tick cost of the control chain: guidance + controller + allocator, in-process.

Usage::

    python benchmarks/control_tick.py [--json] [--scenario descent-10] [--seconds 60]
                                      [--arch lq-alloc ...] [--repeat 2]
                                      [--turbulence moderate] [--seed N]

Inputs are realistic: a closed-loop flight of our architecture (``lq-alloc``,
realistic servos, calm air or ``--turbulence``; in moderate turbulence the
elevons' box binds and the flap joins the allocation, the allocator's most
expensive path) of the first ``--seconds`` of the scenario is
recorded (the full nav vector every tick), then each architecture's chain
(:class:`flightsw.control.chain.ControlChain`, built as the scenarios and the
SITL tasks build it) is replayed open-loop over that nav at the recorded
mission times: ``guide(t)``, ``compute(nav)``, ``allocate(dt)``, each timed
with ``perf_counter_ns``. A first replay on a throwaway chain warms up (lazy
imports, compiled-code caches, branch predictors); the timed replays start
from a fresh chain. The garbage collector stays on, as in flight.

Keys of ``--json`` per architecture: ``mean_us``, ``p50_us``, ``p99_us``,
``max_us`` (the whole tick), ``stages`` {guide, compute, allocate: {mean_us,
p50_us, p99_us, max_us}}, ``ticks``; top level also ``lq-alloc``'s figures
as ``mean_us`` ... ``max_us`` (the issue's headline numbers).
"""

from __future__ import annotations

import argparse
import json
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
        sim.step(chain.allocate(scn.dt))
        if not np.all(np.isfinite(sim.nav)):
            n = k + 1
            break
    return ts[:n], navs[:n], np.asarray(tr.u0, float)


def _stats(ns: np.ndarray) -> dict:
    us = ns * 1e-3
    return {"mean_us": float(us.mean()), "p50_us": float(np.percentile(us, 50)),
            "p99_us": float(np.percentile(us, 99)), "max_us": float(us.max())}


def replay(scn, arch: str, ts: np.ndarray, navs: np.ndarray, u0: np.ndarray,
           repeat: int = 2) -> dict:
    dt = scn.dt
    clock = time.perf_counter_ns
    # warm-up on a throwaway chain
    _, warm = _chain(scn, arch)
    warm.reset(u0)
    for k in range(min(len(ts), 2000)):
        warm.guide(ts[k])
        warm.compute(navs[k])
        warm.allocate(dt)
    n = len(ts)
    g = np.zeros(repeat * n, dtype=np.int64)
    c = np.zeros_like(g)
    a = np.zeros_like(g)
    i = 0
    for _ in range(repeat):
        _, chain = _chain(scn, arch)
        chain.reset(u0)
        guide, compute, allocate = chain.guide, chain.compute, chain.allocate
        for k in range(n):
            nav = navs[k]
            t = ts[k]
            p0 = clock()
            guide(t)
            p1 = clock()
            compute(nav)
            p2 = clock()
            allocate(dt)
            p3 = clock()
            g[i] = p1 - p0
            c[i] = p2 - p1
            a[i] = p3 - p2
            i += 1
    res = _stats(g + c + a)
    res["stages"] = {"guide": _stats(g), "compute": _stats(c), "allocate": _stats(a)}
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
                 "turbulence": a.turbulence, "archs": {}}
    for arch in a.arch:
        res["archs"][arch] = replay(scn, arch, ts, navs, u0, a.repeat)
    head = res["archs"].get("lq-alloc") or next(iter(res["archs"].values()))
    for k in ("mean_us", "p50_us", "p99_us", "max_us"):
        res[k] = head[k]
    if a.json:
        print(json.dumps(res, indent=1))
        return 0
    print(f"control tick (guide + compute + allocate), nav replayed from {res['recorded_s']:.0f} "
          f"s of {scn.name} (lq-alloc closed loop, turbulence {a.turbulence}), "
          f"{a.repeat} timed replays")
    print(f"{'arch':14s} {'stage':9s} {'mean':>8s} {'p50':>8s} {'p99':>8s} {'max':>9s}  us")
    for arch, r in res["archs"].items():
        print(f"{arch:14s} {'tick':9s} {r['mean_us']:8.1f} {r['p50_us']:8.1f} "
              f"{r['p99_us']:8.1f} {r['max_us']:9.1f}")
        for st, s in r["stages"].items():
            print(f"{'':14s} {st:9s} {s['mean_us']:8.1f} {s['p50_us']:8.1f} "
                  f"{s['p99_us']:8.1f} {s['max_us']:9.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
