"""Real-time SITL: the executive at 100 Hz on a wall clock, slips and jitter.

Usage::

    python benchmarks/sitl_realtime.py [--duration 600] [--json] [--keep DIR] [--probe 5]
                                       [--rt-priority N] [--cpu-dma-latency US]

Runs ``python -m flightsw sitl --realtime`` (which starts ``python -m sim serve
--realtime`` as its own process and flies the default mission with the
executive on the SITL HAL; the mission ends at 587 s and is followed by an
open-ended hold) for ``--duration`` seconds of wall time, and reports from the
executive's statistics (``--stats-json``): ticks, slips, tick-start jitter
p50/p99/max (lateness after the absolute deadline, 20 us bins), the control
chain's tasks (mean/p99/max and overruns) and the whole chain per tick
(the executive's ``chain_us`` histogram), plus the machine's load
average before and after, and the CPU time both processes used (a shared
machine disturbs a real-time run: say under which load a figure was taken).

Keys of ``--json``: ``duration_s``, ``ticks``, ``slips``, ``jitter_us``
{p50, p99, max}, ``chain_p99_us``,
``chain_mean_us`` (the executive's ``chain_us``: the five chain tasks'
times summed per tick), ``tasks`` {name: {mean_us, p99_us, max_us, overruns}},
``overruns``, ``group_skips``, ``failsafe``, ``max_alt_error_m``,
``max_path_error_m``, ``load_before``, ``load_after``, ``cpu_s`` (children),
``cores``, ``rt_priority``, ``machine_probe`` (``--probe S``: a busy loop
run first that counts the stalls of the machine itself, gaps of more than
1 ms and 10 ms between two clock readings; on a virtual machine whose host
pauses it, no program keeps a 100 Hz deadline through a 10 ms stall).

``--rt-priority N`` runs both processes SCHED_FIFO (``flightsw sitl
--rt-priority``); ``--cpu-dma-latency US`` holds a PM QoS latency request
for the run (``flightsw sitl --cpu-dma-latency``: with 0, idle vCPUs poll
instead of halting, so timer wake-ups are not delayed by the host).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

CHAIN = ("nav_input", "commander", "guidance", "controller", "allocator", "controller_update",
         "actuator_output")


def probe_machine(seconds: float) -> dict:
    """How often this process simply does not run: a busy loop reading the clock.

    Any gap between two readings is time the process (or the whole virtual
    machine) was not scheduled. A gap of 10 ms or more is a 100 Hz tick that
    no scheduling inside the program could have kept: a floor under the slip
    count, independent of the flight software.
    """
    gaps = []
    clock = time.perf_counter
    last = clock()
    end = last + seconds
    while last < end:
        now = clock()
        if now - last > 0.0005:
            gaps.append(now - last)
        last = now
    return {"seconds": seconds, "gaps_over_0p5ms": len(gaps),
            "gaps_over_1ms": sum(g > 0.001 for g in gaps),
            "gaps_over_10ms": sum(g > 0.010 for g in gaps),
            "max_gap_ms": max(gaps) * 1e3 if gaps else 0.0}


def run(duration: float, keep: str | None = None, extra: list[str] | None = None) -> dict:
    out = Path(keep) if keep else Path(tempfile.mkdtemp(prefix="sitl_rt_"))
    out.mkdir(parents=True, exist_ok=True)
    stats_path = out / "executive_stats.json"
    cmd = [sys.executable, "-m", "flightsw", "sitl", "--realtime", "--duration", str(duration),
           "--no-plots", "--out", str(out), "--stats-json", str(stats_path),
           "--link-port", "0"] + (extra or [])
    load0 = os.getloadavg()
    ru0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    w0 = time.monotonic()
    proc = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.monotonic() - w0
    ru1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    load1 = os.getloadavg()
    if not stats_path.exists():
        raise RuntimeError(f"flightsw sitl failed ({proc.returncode}): {proc.stderr[-2000:]}")
    st = json.loads(stats_path.read_text())
    summary = json.loads((out / "summary.json").read_text())
    tasks = {k: {f: v[f] for f in ("mean_us", "p99_us", "max_us", "overruns", "runs")}
             for k, v in st["tasks"].items()}
    chain = [tasks[k] for k in CHAIN if k in tasks]
    return {
        "duration_s": st["sim_time_s"],
        "wall_s": wall,
        "ticks": st["ticks"],
        "slips": st["slips"],
        "jitter_us": st["jitter_us"],
        # the executive's histogram of the whole chain per tick; older
        # executives only had per-task figures: then the sum of their p99s
        "chain_mean_us": st["chain_us"]["mean"] if "chain_us" in st
        else sum(t["mean_us"] for t in chain),
        "chain_p99_us": st["chain_us"]["p99"] if "chain_us" in st
        else sum(t["p99_us"] for t in chain),
        "chain_p99_is_sum_of_tasks": "chain_us" not in st,
        "chain_max_task_us": max(t["max_us"] for t in chain),
        "tasks": tasks,
        "overruns": sum(t["overruns"] for t in tasks.values()),
        "group_skips": st.get("group_skips", {}),
        "failsafe": summary.get("failsafe_during_flight"),
        "exit_code": proc.returncode,
        "max_alt_error_m": summary.get("max_alt_error_m"),
        "max_path_error_m": summary.get("max_path_error_m"),
        "load_before": list(load0),
        "load_after": list(load1),
        "cpu_s": (ru1.ru_utime - ru0.ru_utime) + (ru1.ru_stime - ru0.ru_stime),
        "cores": os.cpu_count(),
        "out": str(out),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=600.0, help="s of wall (= sim) time")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--keep", metavar="DIR", default=None,
                    help="keep the log, summary and stats in DIR")
    ap.add_argument("--probe", type=float, default=5.0, metavar="S",
                    help="first spin S seconds to measure how often the machine stalls (0: no)")
    ap.add_argument("--rt-priority", type=int, default=0, metavar="N",
                    help="SCHED_FIFO priority for both processes (0: normal scheduling)")
    ap.add_argument("--cpu-dma-latency", type=int, default=-1, metavar="US",
                    help="hold /dev/cpu_dma_latency at US during the run (flightsw sitl "
                         "--cpu-dma-latency; 0: idle CPUs poll instead of halting; -1: no)")
    a = ap.parse_args(argv)
    pr = probe_machine(a.probe) if a.probe > 0 else None
    extra = ["--cpu-dma-latency", str(a.cpu_dma_latency)]
    if a.rt_priority > 0:
        extra += ["--rt-priority", str(a.rt_priority)]
    r = run(a.duration, a.keep, extra)
    r["rt_priority"] = a.rt_priority
    r["cpu_dma_latency_us"] = a.cpu_dma_latency if a.cpu_dma_latency >= 0 else None
    r["machine_probe"] = pr
    if a.json:
        print(json.dumps(r, indent=1))
        return 0
    j = r["jitter_us"]
    sched = f"SCHED_FIFO {r['rt_priority']}" if r["rt_priority"] else "normal scheduling"
    if r["cpu_dma_latency_us"] is not None:
        sched += f", cpu_dma_latency {r['cpu_dma_latency_us']} us"
    print(f"real time, 100 Hz, {sched}, {r['duration_s']:.1f} s ({r['ticks']} ticks, "
          f"{r['cores']} cores, load {r['load_before'][0]:.2f} -> {r['load_after'][0]:.2f}, "
          f"{r['cpu_s']:.1f} s CPU for both processes)")
    print(f"slips {r['slips']}, jitter p50 {j['p50']:.0f} us, p99 {j['p99']:.0f} us, "
          f"max {j['max']:.0f} us; overruns {r['overruns']}")
    how = " (sum of task p99s)" if r["chain_p99_is_sum_of_tasks"] else ""
    print(f"control chain: mean {r['chain_mean_us']:.0f} us, p99{how} "
          f"{r['chain_p99_us']:.0f} us")
    for k, t in r["tasks"].items():
        print(f"  {k:16s} mean {t['mean_us']:7.1f}  p99 {t['p99_us']:8.1f}  "
              f"max {t['max_us']:9.1f} us  overruns {t['overruns']}")
    if pr:
        print(f"machine probe ({pr['seconds']:.0f} s busy loop before the run): "
              f"{pr['gaps_over_1ms']} stalls > 1 ms, {pr['gaps_over_10ms']} > 10 ms, "
              f"longest {pr['max_gap_ms']:.1f} ms")
    print(f"flight: max alt error {r['max_alt_error_m']:.3f} m, max path error "
          f"{r['max_path_error_m']:.3f} m, failsafe {r['failsafe']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
